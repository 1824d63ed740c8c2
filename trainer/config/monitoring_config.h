#pragma once
// Monitoring settings (`monitoring.*`).
// Each struct lists its fields once in `visit` (YAML read/write, overrides and
// key listing all reuse it) and checks itself in `validate`; cross-area checks
// live in Config::validate (config.cpp).
#include <cstdint>
#include <string>
#include <vector>

#include "monitoring/monitor_options.h"
#include "trainer/config/validator.h"

namespace chimera::config {

struct MonitoringConfig {
  bool enabled = true;
  std::string bind = "127.0.0.1";
  int64_t port = 9400; // + local rank
  bool next_free_port = false;
  std::string advertise_host = "";
  std::string sd_file = "";
  std::string pushgateway = "";
  double push_every_s = 0;
  double push_timeout_s = 10;
  std::string job = "chimera";
  double peak_flops = 0;  // FLOP/s that MFU is measured against; 0 = the GPU's known bf16 peak

  template <class V> void visit(V &v) {
    v.field("enabled", enabled, "serve /metrics");
    v.field("bind", bind, "exporter bind address");
    v.field("port", port, "base port (each rank adds its local rank)");
    v.field("next_free_port", next_free_port,
            "take the next free port instead of failing");
    v.field("advertise_host", advertise_host,
            "host written to sd_file ('' = bind address, or the host name when "
            "bound to 0.0.0.0)");
    v.field("sd_file", sd_file, "Prometheus file-SD JSON written by rank 0");
    v.field("pushgateway", pushgateway, "Pushgateway host:port (empty = off)");
    v.field("push_every_s", push_every_s, "push period (0 = only at the end)");
    v.field("push_timeout_s", push_timeout_s,
            "how long the end of a run waits for the last push");
    v.field("job", job, "value of the job label");
    v.field("peak_flops", peak_flops,
            "peak FLOP/s for chimera_mfu_ratio (0 = the GPU's dense bf16 peak when known; none on CPU)");
  }
  void validate(const Validator &c) const {
    c.in_range<int64_t>("port", port, 1, 65535);
    c.require(!bind.empty(), "bind", "must not be empty");
    c.require(peak_flops >= 0, "peak_flops", "must be >= 0 (0 = the GPU's known peak)", peak_flops);
    c.require(!job.empty(), "job", "must not be empty");
    c.non_negative("push_every_s", push_every_s);
    c.positive("push_timeout_s", push_timeout_s);
    if (!pushgateway.empty()) {
      const auto colon = pushgateway.rfind(':');
      const bool ok = colon != std::string::npos &&
                      colon + 1 < pushgateway.size() &&
                      pushgateway.find_first_not_of("0123456789", colon + 1) ==
                          std::string::npos;
      c.require(ok, "pushgateway", "must be host:port",
                "'" + pushgateway + "'");
    }
  }

  // The plain values monitoring::Monitor takes (monitoring/ cannot see this
  // config).
  monitoring::MonitorOptions options(int64_t checkpoint_every_steps = 0) const {
    monitoring::MonitorOptions o;
    o.enabled = enabled;
    o.bind = bind;
    o.port = static_cast<int>(port);
    o.next_free_port = next_free_port;
    o.advertise_host = advertise_host;
    o.sd_file = sd_file;
    o.pushgateway = pushgateway;
    o.push_every_s = push_every_s;
    o.push_timeout_s = push_timeout_s;
    o.job = job;
    o.checkpoint_every_steps = checkpoint_every_steps;
    return o;
  }
};

} // namespace chimera::config
