#pragma once
// Finding checkpoints in a run directory: listing, the `latest` pointer, and
// the `--resume` rule (checkpoint.resume = "" | auto | PATH).
//
//   auto ckpt = CheckpointStore::resume(cfg.train.out, cfg.checkpoint.resume);
//   if (ckpt) { ... ckpt->load_module(...); start_step = ckpt->step(); }
//
// `auto`: the checkpoint `latest` names, if it verifies; else every other
// complete step-* folder, newest first, the first that verifies. Each one
// skipped is reported through `warn` with the reason. No checkpoint at all ->
// std::nullopt (fresh start); checkpoints that all fail -> std::invalid_argument
// (never silently restart a long run from scratch).
// An explicit PATH must itself verify (no fallback).
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "checkpoints/checkpoint.h"

namespace chimera::checkpoints {

using WarnFn = std::function<void(const std::string&)>;

class CheckpointStore {
 public:
  static constexpr const char* kLatestFile = "latest";

  struct Entry {
    int64_t step = 0;
    std::filesystem::path dir;
  };

  static std::filesystem::path checkpoints_dir(const std::filesystem::path& run_dir) { return run_dir / "checkpoints"; }
  // step-* folders that hold a manifest (published), oldest step first.
  static std::vector<Entry> list(const std::filesystem::path& checkpoints_dir);
  // The folder `latest` names, if the pointer exists.
  static std::optional<std::filesystem::path> latest(const std::filesystem::path& checkpoints_dir);
  // `auto` over a checkpoints folder (see above). `warn` defaults to stderr.
  static std::optional<Checkpoint> latest_valid(const std::filesystem::path& checkpoints_dir, const WarnFn& warn = {});
  // checkpoint.resume semantics over <run_dir>/checkpoints.
  static std::optional<Checkpoint> resume(const std::filesystem::path& run_dir, const std::string& spec,
                                          const WarnFn& warn = {});
  // For the CLI: a checkpoint folder as is; a run folder or checkpoints folder
  // -> its `auto` choice. Throws std::invalid_argument if there is none.
  static std::filesystem::path resolve(const std::filesystem::path& path, const WarnFn& warn = {});
};

}  // namespace chimera::checkpoints
