#pragma once
// Reads the next batch's targets on a background thread while the current step
// runs, so the distiller (almost) never waits for the cache:
//
//   prefetcher.request(next.episodes, next_ends);   // returns at once
//   ... step on the current batch ...
//   auto t = prefetcher.take(next.episodes, next_ends);  // ready, or read now
//
// take() with keys other than the pending request reads synchronously (and the
// pending result is dropped). Errors of the background read (a missing target)
// are rethrown by take().
#include <torch/types.h>

#include <condition_variable>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

#include "trainer/cache/target_cache.h"

namespace chimera::trainer::cache {

class TargetPrefetcher {
 public:
  // pin: every read lands in page-locked memory (TargetCache::read), for a CUDA distiller.
  explicit TargetPrefetcher(TargetCache& cache, bool pin = false);
  ~TargetPrefetcher();
  TargetPrefetcher(const TargetPrefetcher&) = delete;
  TargetPrefetcher& operator=(const TargetPrefetcher&) = delete;

  void request(const std::vector<int64_t>& episodes, const std::vector<int64_t>& ends);
  torch::Tensor take(const std::vector<int64_t>& episodes, const std::vector<int64_t>& ends);
  // Seconds take() spent blocked on a background read (total).
  double wait_seconds() const;
  int64_t prefetched() const;  // takes served by a background read

 private:
  void work();

  TargetCache& cache_;
  const bool pin_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  bool stop_ = false;
  bool pending_ = false, busy_ = false, ready_ = false;
  std::vector<int64_t> episodes_, ends_;
  torch::Tensor result_;
  std::exception_ptr failure_;
  double wait_s_ = 0;
  int64_t prefetched_ = 0;
  std::thread thread_;
};

}  // namespace chimera::trainer::cache
