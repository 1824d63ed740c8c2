#include "monitoring/pushgateway_pusher.h"

#include <prometheus/gateway.h>
#include <prometheus/registry.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <stdexcept>
#include <thread>

namespace chimera::monitoring {

struct PushgatewayPusher::State {
  std::shared_ptr<prometheus::Registry> registry;
  std::unique_ptr<prometheus::Gateway> gateway;
  std::string address;
  double every_s = 0;
  std::function<void()> on_failure;
  std::function<void()> before_push;
  Logger log;

  std::mutex mutex;
  std::condition_variable wake;
  bool stop = false;      // finish() asked for the last push
  bool done = false;      // the thread made its last push
  bool abandoned = false; // finish() gave up waiting: no more callbacks
  bool final_ok = false;
  bool logged = false;
  std::atomic<long> ok{0};
  std::atomic<long> failed{0};

  // One push; reports a failure through the callbacks unless abandoned.
  bool push_once() {
    if (before_push)
      before_push();
    const int code = gateway->Push(); // blocking curl call, no lock held
    const bool success = code >= 200 && code < 300;
    (success ? ok : failed)++;
    if (!success) {
      std::lock_guard<std::mutex> lock(mutex);
      if (!abandoned) {
        if (on_failure)
          on_failure();
        if (!logged && log) {
          log("monitoring: push to Pushgateway " + address + " failed (" +
              (code < 0 ? "curl error " + std::to_string(-code)
                        : "HTTP " + std::to_string(code)) +
              "); training goes on, later failures are only counted in "
              "chimera_pushgateway_failures_total");
        }
        logged = true;
      }
    }
    return success;
  }

  void run() {
    std::unique_lock<std::mutex> lock(mutex);
    while (!stop) {
      if (every_s > 0) {
        wake.wait_for(lock, std::chrono::duration<double>(every_s),
                      [&] { return stop; });
      } else {
        wake.wait(lock, [&] { return stop; });
      }
      if (stop)
        break;
      lock.unlock();
      push_once();
      lock.lock();
    }
    lock.unlock();
    const bool success = push_once();
    lock.lock();
    final_ok = success;
    done = true;
    wake.notify_all();
  }
};

PushgatewayPusher::PushgatewayPusher(
    std::shared_ptr<prometheus::Registry> registry, Options options,
    std::function<void()> on_failure, Logger log)
    : state_(std::make_shared<State>()) {
  std::string address = options.address;
  const std::string scheme = address.rfind("http://", 0) == 0 ? "http://" : "";
  const std::string rest = address.substr(scheme.size());
  const auto colon = rest.rfind(':');
  if (rest.empty() || colon == std::string::npos || colon + 1 == rest.size())
    throw std::invalid_argument(
        "monitoring.pushgateway: expected host:port (got '" + address + "')");
  prometheus::Labels grouping(options.grouping.begin(), options.grouping.end());
  state_->gateway = std::make_unique<prometheus::Gateway>(
      scheme + rest.substr(0, colon), rest.substr(colon + 1), options.job,
      grouping);
  state_->gateway->RegisterCollectable(registry);
  state_->registry = std::move(registry);
  state_->address = address;
  state_->every_s = options.every_s;
  state_->on_failure = std::move(on_failure);
  state_->before_push = options.before_push;
  state_->log = std::move(log);
  final_timeout_s_ = options.final_timeout_s;
  std::thread([state = state_] {
    state->run();
  }).detach(); // joined through `done` in finish()
}

PushgatewayPusher::~PushgatewayPusher() { finish(); }

bool PushgatewayPusher::finish() {
  if (finished_)
    return final_ok_;
  finished_ = true;
  std::unique_lock<std::mutex> lock(state_->mutex);
  state_->stop = true;
  state_->wake.notify_all();
  // An unreachable-but-silent gateway can hold curl for minutes: don't hold the
  // job's exit.
  const bool in_time = state_->wake.wait_for(
      lock, std::chrono::duration<double>(final_timeout_s_),
      [&] { return state_->done; });
  if (!in_time) {
    state_->abandoned = true;
    if (state_->log)
      state_->log("monitoring: last push to Pushgateway " + state_->address +
                  " timed out");
  }
  final_ok_ = in_time && state_->final_ok;
  state_->abandoned = true; // no callbacks after finish() returns
  return final_ok_;
}

long PushgatewayPusher::pushes_ok() const { return state_->ok.load(); }
long PushgatewayPusher::pushes_failed() const { return state_->failed.load(); }

} // namespace chimera::monitoring
