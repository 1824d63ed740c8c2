#pragma once
// Crash-safe file primitives for the atomic save: every write is fsynced, and a
// file is "replaced" by writing a sibling temp file and renaming it over the
// target (rename(2) is atomic on POSIX file systems), then fsyncing the folder
// so the new directory entry itself survives a power loss.
#include <filesystem>
#include <string>

namespace chimera::checkpoints::durable {

// Creates/truncates `path`, writes `bytes`, fsyncs the file. Throws std::runtime_error naming it.
void write_file(const std::filesystem::path& path, const std::string& bytes);

// Writes `bytes` to `path` atomically: temp sibling + fsync + rename + fsync(parent).
void replace_file(const std::filesystem::path& path, const std::string& bytes);

// fsyncs a directory (its entries: created, renamed, removed files).
void sync_dir(const std::filesystem::path& dir);

// Renames `from` to `to` (both directories on one file system). When `to` exists
// it is swapped in atomically (renameat2 RENAME_EXCHANGE) and the old one removed,
// so at every instant `to` is either the old or the new complete directory.
void rename_dir(const std::filesystem::path& from, const std::filesystem::path& to);

// Removes a file or a directory tree; a missing path is fine. Returns false (and
// sets `ec`) on failure. Use this instead of std::filesystem::remove_all: the
// LibTorch wheel exports its own, ABI-incompatible copy of remove_all (built
// against an older libstdc++), which the dynamic linker picks and which crashes.
bool remove_tree(const std::filesystem::path& path, std::error_code& ec);
void remove_tree(const std::filesystem::path& path);  // throws std::runtime_error

// Whole file as bytes; throws std::runtime_error naming it.
std::string read_file(const std::filesystem::path& path);

}  // namespace chimera::checkpoints::durable
