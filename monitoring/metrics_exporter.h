#pragma once
// Serves one registry on http://<bind>:<port>/metrics in the Prometheus text
// format. A port in use is an error naming it, or, with `next_free_port`, the
// next free one is taken.
//
// Why not prometheus::Exposer: its civetweb creates threads with a fixed
// 100 KiB stack, and in a process that loads LibTorch + CUDA (static TLS of
// ~130 KiB) pthread_create fails, so the exposer cannot start inside
// `chimera`. This is a small single-threaded HTTP/1.0 loop on a std::thread
// (default stack); the registry and text serialization are prometheus-cpp's.
#include <atomic>
#include <memory>
#include <string>
#include <thread>

namespace prometheus {
class Registry;
} // namespace prometheus

namespace chimera::monitoring {

class MetricsExporter {
public:
  // How many ports from `port` on next_free_port tries before giving up.
  static constexpr int kPortSearch = 64;

  // Throws std::runtime_error("monitoring: cannot serve /metrics on
  // <bind>:<port>: ...") when the port is taken (and next_free_port is off, or
  // nothing free was found) or the address does not resolve.
  MetricsExporter(std::shared_ptr<prometheus::Registry> registry,
                  const std::string &bind, int port, bool next_free_port);
  ~MetricsExporter(); // stops serving and closes the port
  MetricsExporter(const MetricsExporter &) = delete;
  MetricsExporter &operator=(const MetricsExporter &) = delete;

  int port() const { return port_; } // the port actually bound
  const std::string &bind() const { return bind_; }
  long scrapes() const { return scrapes_.load(); } // /metrics responses sent

private:
  void serve();
  void handle(int client);

  std::shared_ptr<prometheus::Registry> registry_;
  std::string bind_;
  int port_ = 0;
  int listen_fd_ = -1;
  int wake_fd_[2] = {-1, -1}; // a byte on [1] ends serve()
  std::atomic<long> scrapes_{0};
  std::thread thread_;
};

} // namespace chimera::monitoring
