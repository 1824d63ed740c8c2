#pragma once
// The standard process_* metrics (as the Prometheus client libraries export them) for this
// process, read from /proc/self on Linux when refresh() is called: the exporter refreshes
// before every /metrics response, the Pushgateway pusher before every push. Elsewhere refresh()
// leaves every value at 0.
//   process_cpu_seconds_total       user + system CPU time (counter)
//   process_resident_memory_bytes   RSS
//   process_virtual_memory_bytes    virtual size
//   process_start_time_seconds      start time, seconds since the Unix epoch
//   process_open_fds / process_max_fds
//   process_threads                 OS threads of the process
// Every series carries the run's constant labels (job, stage, rank, host), like chimera_*.
#include <map>
#include <memory>
#include <mutex>
#include <string>

namespace prometheus {
class Counter;
class Gauge;
class Registry;
} // namespace prometheus

namespace chimera::monitoring {

class ProcessMetrics {
public:
  ProcessMetrics(prometheus::Registry &registry,
                 const std::map<std::string, std::string> &labels);
  void refresh(); // thread-safe
  // What the last refresh read (for tests).
  double cpu_seconds() const;
  double resident_bytes() const;
  double open_fds() const;

private:
  mutable std::mutex mu_;
  prometheus::Counter *cpu_ = nullptr;
  prometheus::Gauge *resident_ = nullptr, *virtual_ = nullptr, *start_ = nullptr,
                    *open_fds_ = nullptr, *max_fds_ = nullptr, *threads_ = nullptr;
  double cpu_seen_ = 0; // the counter's value: it only moves forward
};

} // namespace chimera::monitoring
