#pragma once
// The save side: atomic, collective, optionally asynchronous checkpoints with retention.
//
// Layout: <run_dir>/checkpoints/step-000123/ (see FORMAT.md), plus `latest`
// (a text file naming the newest published checkpoint) and, while a save is in
// flight, .tmp-step-000123/.
//
// Protocol (every rank calls save() with the same step; `Collective::agree` is the barrier):
//   1. rank 0 removes stale .tmp-* folders and creates .tmp-step-N/      agree
//   2. every rank serializes its share to memory (synchronously: the state is
//      captured at the call), then writes and fsyncs its files into the temp
//      folder -- rank r writes rank-<r>.pt (RNG + rank tensors/blobs); rank 0 also
//      writes model-*.pt, optim-*.pt, extra.pt. With `async`, this write runs in
//      a background thread and save() returns.                            agree
//   3. rank 0 hashes the rank files, writes manifest.yaml + manifest.sha256,
//      fsyncs the folder, renames it to step-N/, fsyncs checkpoints/, replaces
//      `latest` (temp + rename), then deletes all but the newest `keep`.  agree
// Step 3 of an async save runs at the next save(), wait() or a poll() that finds
// every rank's write finished -- always on the caller's thread, so collectives
// never run concurrently with the training loop's own.
// All ranks must see the same file system at <run_dir> (a shared mount on multi-node).
// A failure on any rank makes save()/wait() throw std::runtime_error on every rank.
#include <atomic>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "checkpoints/collective.h"
#include "checkpoints/manifest.h"
#include "checkpoints/save_request.h"

namespace chimera::checkpoints {

struct CheckpointerOptions {
  std::filesystem::path run_dir;  // checkpoints live in <run_dir>/checkpoints/
  int64_t keep = 3;               // complete checkpoints kept (>= 1)
  bool async = false;             // write in a background thread
  // Test hook, called on the rank that reaches each point: "staged", "written",
  // "manifest" (before the rename), "renamed" (before `latest`), "published".
  std::function<void(const std::string& stage)> on_stage;
};

class Checkpointer {
 public:
  explicit Checkpointer(CheckpointerOptions options, Collective collective = {});
  // Joins a background write; an async save not yet published by wait() stays unpublished.
  ~Checkpointer();
  Checkpointer(const Checkpointer&) = delete;
  Checkpointer& operator=(const Checkpointer&) = delete;

  // Collective. Finishes any previous async save first.
  void save(const SaveRequest& request);
  // Collective. Finishes (publishes) the in-flight async save, if any. Call before exit.
  void wait();
  // Collective (one tiny agree): publishes the in-flight async save if every rank
  // has finished writing, without blocking on the disk otherwise. Returns true
  // when nothing is left in flight. Cheap enough to call at every step boundary.
  bool poll();

  bool in_flight() const { return pending_ != nullptr; }
  // The newest checkpoint this object published.
  const std::optional<std::filesystem::path>& last_published() const { return last_published_; }
  const std::filesystem::path& dir() const { return dir_; }

  static std::string step_name(int64_t step);  // "step-000123"

  struct Pending;  // one save between save() and its publication (checkpointer.cpp)

 private:
  void finish_pending();
  void publish(Pending& pending);
  void apply_retention(const std::filesystem::path& keep_dir);
  void agree_or_throw(bool ok, const std::string& error, const std::string& phase, int64_t step);
  void stage(const std::string& name) const;

  CheckpointerOptions options_;
  Collective collective_;
  std::filesystem::path dir_;
  std::unique_ptr<Pending> pending_;
  std::optional<std::filesystem::path> last_published_;
};

}  // namespace chimera::checkpoints
