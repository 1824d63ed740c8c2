#pragma once
// Monitoring settings (`monitoring.*`).
// Each struct lists its fields once in `visit` (YAML read/write, overrides and
// key listing all reuse it) and checks itself in `validate`; cross-area checks
// live in Config::validate (config.cpp).
#include <cstdint>
#include <string>
#include <vector>

#include "trainer/config/validator.h"

namespace chimera::config {

struct MonitoringConfig {
  bool enabled = true;
  std::string bind = "127.0.0.1";
  int64_t port = 9400;  // + local rank
  bool next_free_port = false;
  std::string sd_file = "";
  std::string pushgateway = "";
  double push_every_s = 0;
  std::string job = "chimera";

  template <class V>
  void visit(V& v) {
    v.field("enabled", enabled, "serve /metrics");
    v.field("bind", bind, "exporter bind address");
    v.field("port", port, "base port (each rank adds its local rank)");
    v.field("next_free_port", next_free_port, "take the next free port instead of failing");
    v.field("sd_file", sd_file, "Prometheus file-SD JSON written by rank 0");
    v.field("pushgateway", pushgateway, "Pushgateway host:port (empty = off)");
    v.field("push_every_s", push_every_s, "push period (0 = only at the end)");
    v.field("job", job, "value of the job label");
  }
  void validate(const Validator& c) const {
    c.in_range<int64_t>("port", port, 1, 65535);
    c.non_negative("push_every_s", push_every_s);
  }
};

}  // namespace chimera::config
