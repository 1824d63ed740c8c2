#include "trainer/cache/target_prefetcher.h"

#include <torch/torch.h>

#include <chrono>

namespace chimera::trainer::cache {

TargetPrefetcher::TargetPrefetcher(TargetCache& cache, bool pin)
    : cache_(cache), pin_(pin), thread_([this] { work(); }) {}

TargetPrefetcher::~TargetPrefetcher() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void TargetPrefetcher::request(const std::vector<int64_t>& episodes, const std::vector<int64_t>& ends) {
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait(lock, [&] { return !busy_; });  // at most one read in flight
  episodes_ = episodes;
  ends_ = ends;
  pending_ = true;
  ready_ = false;
  result_ = torch::Tensor();
  failure_ = nullptr;
  cv_.notify_all();
}

torch::Tensor TargetPrefetcher::take(const std::vector<int64_t>& episodes, const std::vector<int64_t>& ends) {
  std::unique_lock<std::mutex> lock(mutex_);
  const bool mine = (pending_ || busy_ || ready_) && episodes == episodes_ && ends == ends_;
  if (!mine) {
    cv_.wait(lock, [&] { return !busy_; });
    pending_ = ready_ = false;
    result_ = torch::Tensor();
    failure_ = nullptr;
    lock.unlock();
    return cache_.read(episodes, ends, pin_);
  }
  const auto start = std::chrono::steady_clock::now();
  cv_.wait(lock, [&] { return ready_; });
  wait_s_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ready_ = false;
  ++prefetched_;
  if (failure_) {
    auto failure = failure_;
    failure_ = nullptr;
    std::rethrow_exception(failure);
  }
  return std::move(result_);
}

void TargetPrefetcher::work() {
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    cv_.wait(lock, [&] { return stop_ || pending_; });
    if (stop_) return;
    pending_ = false;
    busy_ = true;
    const auto episodes = episodes_;
    const auto ends = ends_;
    lock.unlock();
    torch::Tensor result;
    std::exception_ptr failure;
    try {
      result = cache_.read(episodes, ends, pin_);
    } catch (...) {
      failure = std::current_exception();
    }
    lock.lock();
    busy_ = false;
    result_ = std::move(result);
    failure_ = failure;
    ready_ = true;
    cv_.notify_all();
  }
}

double TargetPrefetcher::wait_seconds() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return wait_s_;
}

int64_t TargetPrefetcher::prefetched() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return prefetched_;
}

}  // namespace chimera::trainer::cache
