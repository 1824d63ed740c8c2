#pragma once
// Serves one registry on http://<bind>:<port>/metrics in the Prometheus text
// format. A port in use is an error naming it, or, with `next_free_port`, the
// next free one is taken.
//
// Why not prometheus::Exposer: its civetweb creates threads with a fixed
// 100 KiB stack, and in a process that loads LibTorch + CUDA (static TLS of
// ~130 KiB) pthread_create fails, so the exposer cannot start inside
// `chimera`. This is a small HTTP/1.0 server on std::threads (default stack):
// an accept loop and one short-lived thread per connection (at most
// kMaxClients at once; more are closed at once), each bounded by
// `client_timeout_s`, so idle or slow clients never delay a scrape. The
// registry and text serialization are prometheus-cpp's (thread-safe).
#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

namespace prometheus {
class Registry;
} // namespace prometheus

namespace chimera::monitoring {

class MetricsExporter {
public:
  // How many ports from `port` on next_free_port tries before giving up.
  static constexpr int kPortSearch = 64;
  // Connections served at the same time.
  static constexpr int kMaxClients = 16;

  // Throws std::runtime_error("monitoring: cannot serve /metrics on
  // <bind>:<port>: ...") when the port is taken (and next_free_port is off, or
  // nothing free was found) or the address does not resolve.
  // A client that sends its request or takes the response slower than
  // `client_timeout_s` is dropped.
  // `before_collect` (optional) runs before each /metrics response is
  // serialized (ProcessMetrics::refresh), on the connection's thread.
  MetricsExporter(std::shared_ptr<prometheus::Registry> registry,
                  const std::string &bind, int port, bool next_free_port,
                  double client_timeout_s = 2.0,
                  std::function<void()> before_collect = {});
  ~MetricsExporter(); // stops serving and closes the port
  MetricsExporter(const MetricsExporter &) = delete;
  MetricsExporter &operator=(const MetricsExporter &) = delete;

  int port() const { return port_; } // the port actually bound
  const std::string &bind() const { return bind_; }
  long scrapes() const { return scrapes_.load(); } // /metrics responses sent

private:
  struct Client; // a connection's thread and whether it is done
  void serve();
  void handle(int client);

  std::shared_ptr<prometheus::Registry> registry_;
  std::function<void()> before_collect_;
  std::string bind_;
  int port_ = 0;
  int listen_fd_ = -1;
  int wake_fd_[2] = {-1, -1}; // a byte on [1] ends serve()
  double client_timeout_s_;
  std::atomic<long> scrapes_{0};
  std::thread thread_;
};

} // namespace chimera::monitoring
