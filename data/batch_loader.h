#pragma once
// Background prefetching over an EpisodeSampler + BatchBuilder.
//
// `threads` workers build the batches ahead (at most `prefetch` ready or in
// flight); next() returns them in sampler order whatever the threads, so the
// stream is deterministic: batch k uses the sampler's batch at
// advance(start, k) and the seed mix_seed(seed, epoch, step) (the same on every rank).
// state() is the position of the batch the next next() call returns: store it
// in checkpoints and pass it back as `start` to resume exactly.
// "Data wait": the time next() spent blocked because no batch was ready.
#include <condition_variable>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "data/batch_builder.h"
#include "data/episode_sampler.h"

namespace chimera::data {

struct LoaderOptions {
  int64_t threads = 2;
  int64_t prefetch = 4;
  uint64_t seed = 0;  // batch randomness (T, windows, queries)
  // Copy every batch tensor into page-locked (pinned) host memory in the worker threads, so
  // the training loop's `.to(cuda, non_blocking=true)` copies are asynchronous. Needs CUDA.
  bool pin_memory = false;
};

// The batch with every tensor in pinned host memory (the loader's workers call it).
Batch pin_batch(Batch batch);

class BatchLoader {
 public:
  BatchLoader(std::shared_ptr<EpisodeDataset> dataset, SamplerOptions sampler, BatchOptions batch,
              LoaderOptions loader, SamplerState start = {});
  ~BatchLoader();
  BatchLoader(const BatchLoader&) = delete;
  BatchLoader& operator=(const BatchLoader&) = delete;

  Batch next();  // rethrows a worker's exception (e.g. DataError)
  SamplerState state() const;
  const EpisodeSampler& sampler() const { return sampler_; }
  int64_t steps_per_epoch() const { return sampler_.steps_per_epoch(); }
  double data_wait_seconds() const;       // total
  double last_data_wait_seconds() const;  // of the last next()

 private:
  void work();

  EpisodeSampler sampler_;
  BatchBuilder builder_;
  LoaderOptions options_;
  SamplerState start_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::map<int64_t, Batch> ready_;
  int64_t claimed_ = 0, consumed_ = 0;
  bool stop_ = false;
  std::exception_ptr failure_;
  double wait_total_ = 0, wait_last_ = 0;
  std::vector<std::thread> workers_;
};

}  // namespace chimera::data
