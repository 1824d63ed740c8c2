#include "monitoring/process_metrics.h"

#include <prometheus/counter.h>
#include <prometheus/gauge.h>
#include <prometheus/registry.h>

#include <sys/resource.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

namespace chimera::monitoring {
namespace {

struct ProcStat {
  bool ok = false;
  double cpu_s = 0, start_ticks = 0, vsize = 0, rss_pages = 0, threads = 0;
};

// /proc/self/stat: fields after the command name's closing ')' (which may hold spaces).
ProcStat read_stat() {
  ProcStat s;
  std::ifstream in("/proc/self/stat");
  std::string line;
  if (!std::getline(in, line))
    return s;
  const auto close = line.rfind(')');
  if (close == std::string::npos)
    return s;
  std::istringstream fields(line.substr(close + 2));
  std::vector<std::string> f;
  for (std::string v; fields >> v;)
    f.push_back(v);
  // f[0] is field 3 (state): utime 14, stime 15, num_threads 20, starttime 22, vsize 23, rss 24
  if (f.size() < 22)
    return s;
  const double ticks = static_cast<double>(sysconf(_SC_CLK_TCK));
  s.cpu_s = (std::stod(f[11]) + std::stod(f[12])) / ticks;
  s.threads = std::stod(f[17]);
  s.start_ticks = std::stod(f[19]);
  s.vsize = std::stod(f[20]);
  s.rss_pages = std::stod(f[21]);
  s.ok = true;
  return s;
}

double boot_time_s() { // /proc/stat's btime
  std::ifstream in("/proc/stat");
  for (std::string key; in >> key;) {
    if (key == "btime") {
      double v = 0;
      in >> v;
      return v;
    }
    in.ignore(1 << 20, '\n');
  }
  return 0;
}

double count_open_fds() {
  std::error_code ec;
  double n = 0;
  for (std::filesystem::directory_iterator it("/proc/self/fd", ec), end; !ec && it != end;
       it.increment(ec))
    ++n;
  return ec ? 0 : n - 1; // the iterator's own descriptor
}

} // namespace

ProcessMetrics::ProcessMetrics(prometheus::Registry &registry,
                               const std::map<std::string, std::string> &labels) {
  auto gauge = [&](const char *name, const char *help) {
    return &prometheus::BuildGauge().Name(name).Help(help).Labels(labels).Register(registry).Add({});
  };
  cpu_ = &prometheus::BuildCounter()
              .Name("process_cpu_seconds_total")
              .Help("Total user and system CPU time spent in seconds")
              .Labels(labels)
              .Register(registry)
              .Add({});
  resident_ = gauge("process_resident_memory_bytes", "Resident memory size in bytes");
  virtual_ = gauge("process_virtual_memory_bytes", "Virtual memory size in bytes");
  start_ = gauge("process_start_time_seconds", "Start time of the process since unix epoch in seconds");
  open_fds_ = gauge("process_open_fds", "Number of open file descriptors");
  max_fds_ = gauge("process_max_fds", "Maximum number of open file descriptors");
  threads_ = gauge("process_threads", "Number of OS threads in the process");
  const ProcStat s = read_stat();  // the start time does not change: read it once
  if (s.ok)
    start_->Set(boot_time_s() + s.start_ticks / static_cast<double>(sysconf(_SC_CLK_TCK)));
  refresh();
}

void ProcessMetrics::refresh() {
  const ProcStat s = read_stat();
  std::lock_guard<std::mutex> lock(mu_);
  if (!s.ok)
    return;
  if (s.cpu_s > cpu_seen_) {
    cpu_->Increment(s.cpu_s - cpu_seen_);
    cpu_seen_ = s.cpu_s;
  }
  resident_->Set(s.rss_pages * static_cast<double>(sysconf(_SC_PAGESIZE)));
  virtual_->Set(s.vsize);
  threads_->Set(s.threads);
  open_fds_->Set(count_open_fds());
  rlimit limit{};
  if (getrlimit(RLIMIT_NOFILE, &limit) == 0)
    max_fds_->Set(static_cast<double>(limit.rlim_cur));
}

double ProcessMetrics::cpu_seconds() const {
  std::lock_guard<std::mutex> lock(mu_);
  return cpu_->Value();
}
double ProcessMetrics::resident_bytes() const {
  std::lock_guard<std::mutex> lock(mu_);
  return resident_->Value();
}
double ProcessMetrics::open_fds() const {
  std::lock_guard<std::mutex> lock(mu_);
  return open_fds_->Value();
}

} // namespace chimera::monitoring
