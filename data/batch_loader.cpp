#include "data/batch_loader.h"

#include <ATen/Parallel.h>

#include <chrono>

#include "data/rng.h"

namespace chimera::data {

Batch pin_batch(Batch b) {
  auto pin = [](torch::Tensor& t) {
    if (t.defined() && !t.is_pinned()) t = t.pin_memory();
  };
  pin(b.rgb);
  pin(b.odometry);
  pin(b.poses);
  for (auto& q : b.queries) {
    pin(q.images);
    pin(q.translation);
    pin(q.rotation);
    pin(q.is_alt);
    pin(q.valid);
    pin(q.frame_index);
  }
  return b;
}

namespace {
BatchOptions pinned_if(BatchOptions batch, bool pin_memory) {
  batch.pinned = batch.pinned || pin_memory;
  return batch;
}
}  // namespace

BatchLoader::BatchLoader(std::shared_ptr<EpisodeDataset> dataset, SamplerOptions sampler, BatchOptions batch,
                         LoaderOptions loader, SamplerState start)
    : sampler_(sampler),
      builder_(std::move(dataset), pinned_if(batch, loader.pin_memory)),
      options_(loader),
      start_(start) {
  TORCH_CHECK(options_.threads >= 1 && options_.prefetch >= 1, "BatchLoader: threads and prefetch must be >= 1");
  TORCH_CHECK(!options_.pin_memory || torch::cuda::is_available(), "BatchLoader: pin_memory needs a CUDA device");
  sampler_.batch(start_);  // validates the start state
  // Settle the caller's intra-op thread count before a worker lowers the process default (work()).
  at::get_num_threads();
  for (int64_t t = 0; t < options_.threads; ++t) workers_.emplace_back([this] { work(); });
}

BatchLoader::~BatchLoader() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  cv_.notify_all();
  for (auto& w : workers_) w.join();
}

void BatchLoader::work() {
  // The workers are the loader's parallelism. Their own torch ops (copies, stacking, pinning)
  // stay on the worker: otherwise each one forks an OpenMP team of every core, `threads` teams
  // oversubscribe the machine, spin, and hold the HDF5 lock while descheduled. (This also
  // becomes the default of threads started later; the trainer's thread has settled its own.)
  at::set_num_threads(1);
  for (;;) {
    int64_t k;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait(lock, [&] { return stop_ || failure_ || claimed_ - consumed_ < options_.prefetch; });
      if (stop_ || failure_) return;
      k = claimed_++;
    }
    try {
      const SamplerState s = sampler_.advance(start_, k);
      // Not rank-dependent: see BatchBuilder (one rank or many draw the same global batch).
      const uint64_t seed = mix_seed(options_.seed, static_cast<uint64_t>(s.epoch), static_cast<uint64_t>(s.step));
      Batch b = builder_.build(sampler_.batch(s), seed, s.epoch * sampler_.steps_per_epoch() + s.step);
      if (options_.pin_memory) b = pin_batch(std::move(b));  // the small tensors: images are pinned already
      std::lock_guard<std::mutex> lock(mutex_);
      ready_.emplace(k, std::move(b));
    } catch (...) {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!failure_) failure_ = std::current_exception();
    }
    cv_.notify_all();
  }
}

Batch BatchLoader::next() {
  const auto t0 = std::chrono::steady_clock::now();
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait(lock, [&] { return failure_ || ready_.count(consumed_); });
  wait_last_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  wait_total_ += wait_last_;
  if (!ready_.count(consumed_) && failure_) std::rethrow_exception(failure_);
  Batch b = std::move(ready_[consumed_]);
  ready_.erase(consumed_);
  ++consumed_;
  lock.unlock();
  cv_.notify_all();
  return b;
}

SamplerState BatchLoader::state() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return sampler_.advance(start_, consumed_);
}

double BatchLoader::data_wait_seconds() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return wait_total_;
}
double BatchLoader::last_data_wait_seconds() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return wait_last_;
}

}  // namespace chimera::data
