#pragma once
// "These files were checked as they are now": STAMP lists each file's size and modification time
// (nanoseconds) at a successful full check (a sha256, a cache verification), so the next run
// skips the check while none of them changed and repeats it once one did. A changed file that kept
// its size and mtime (bit rot) is not caught: that is `simulate --verify` and `cache verify`'s job.
#include <filesystem>
#include <vector>

namespace chimera::data {

bool stamp_matches(const std::filesystem::path& stamp, const std::vector<std::filesystem::path>& files);
// Best effort (a read-only folder only means the check runs again next time).
void write_stamp(const std::filesystem::path& stamp, const std::vector<std::filesystem::path>& files);

// Checks an episode file against the file_sha256 its sidecar (FILE.manifest.json, episode_writer.h)
// recorded, once per content (FILE.verified, above; `force` checks regardless). Throws DataError
// naming the file when they differ; a file without a sidecar has nothing to be checked against.
void verify_against_manifest(const std::filesystem::path& file, bool force = false);

}  // namespace chimera::data
