#pragma once
// Pushes one registry to a Pushgateway from a background thread: every
// `every_s` seconds (0 = never periodically) and once more at finish(). A
// push never blocks or fails the training loop: a failure is logged once
// (later ones only counted through `on_failure`), and finish() waits at most
// `final_timeout_s` for the last push before leaving it behind.
#include <functional>
#include <map>
#include <memory>
#include <string>

namespace prometheus {
class Registry;
} // namespace prometheus

namespace chimera::monitoring {

class PushgatewayPusher {
public:
  using Logger = std::function<void(const std::string &)>;

  struct Options {
    std::string address; // host:port or http://host:port
    std::string job;
    std::map<std::string, std::string>
        grouping; // e.g. stage, rank: one group per rank
    double every_s = 0;
    double final_timeout_s = 10;
    std::function<void()> before_push; // optional: runs before every push
  };

  // Throws std::invalid_argument for an address without a port.
  // `on_failure` and `log` are called from the pusher thread, never after
  // finish().
  PushgatewayPusher(std::shared_ptr<prometheus::Registry> registry,
                    Options options, std::function<void()> on_failure,
                    Logger log);
  ~PushgatewayPusher(); // finish()
  PushgatewayPusher(const PushgatewayPusher &) = delete;
  PushgatewayPusher &operator=(const PushgatewayPusher &) = delete;

  // The final push; idempotent. Returns whether it succeeded in time.
  bool finish();

  long pushes_ok() const;
  long pushes_failed() const;

private:
  struct State; // shared with the thread, so an abandoned push stays
                // memory-safe
  std::shared_ptr<State> state_;
  double final_timeout_s_ = 10;
  bool finished_ = false;
  bool final_ok_ = false;
};

} // namespace chimera::monitoring
