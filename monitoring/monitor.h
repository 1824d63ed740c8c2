#pragma once
// Everything monitoring for one process, built from `monitoring.*` values and
// the rank info: the metrics facade, the /metrics exporter (unless disabled),
// the optional Pushgateway pusher, and rank 0's file-SD JSON.
//
//   Monitor monitor(options, rank_info, Stage::kTeacher);
//   auto endpoints = all_gather(monitor.endpoint());  // the caller's collective
//   monitor.publish_targets(endpoints);               // rank 0 writes sd_file
//   monitor.metrics().on_step({...});                 // every step
//   monitor.end_run(RunEnd::kComplete);               // clean end: last push,
//                                                     // targets removed
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "monitoring/monitor_options.h"
#include "monitoring/training_metrics.h"

namespace prometheus {
class Registry;
} // namespace prometheus

namespace chimera::monitoring {

class MetricsExporter;
class ProcessMetrics;
class PushgatewayPusher;

class Monitor {
public:
  using Logger = std::function<void(const std::string &)>;

  // Throws std::runtime_error when the exporter's port is taken (see
  // MetricsExporter) and std::invalid_argument for a malformed pushgateway.
  // `log` receives the rare warnings (default: one line on stderr).
  Monitor(const MonitorOptions &options, const RankInfo &rank, Stage stage,
          Logger log = {});
  ~Monitor();
  Monitor(const Monitor &) = delete;
  Monitor &operator=(const Monitor &) = delete;

  TrainingMetrics &metrics() { return *metrics_; }

  bool serving() const { return exporter_ != nullptr; }
  int port() const; // the bound port; 0 when disabled
  // "host:port" Prometheus should scrape, "" when disabled. Host:
  // advertise_host, else the bind address, else (wildcard bind) this machine's
  // host name.
  std::string endpoint() const;

  // Rank 0 with a non-empty sd_file writes every rank's endpoint there
  // (endpoints[r] = rank r's endpoint()); other ranks do nothing.
  void publish_targets(const std::vector<std::string> &endpoints) const;

  // The clean end of this process (exit 0, or 75 to be requeued): marks the
  // metrics finished (chimera_run_finished_timestamp_seconds), rank 0 removes
  // the sd_file it wrote, then finish() pushes the mark. Never throws. A crash
  // never gets here, so its targets stay listed and alert.
  void end_run(RunEnd end);

  // Final Pushgateway push (bounded by push_timeout_s); idempotent, never
  // throws.
  void finish();

private:
  MonitorOptions options_;
  RankInfo rank_;
  Stage stage_;
  Logger log_;
  std::shared_ptr<prometheus::Registry> registry_;
  std::unique_ptr<TrainingMetrics> metrics_;
  std::unique_ptr<ProcessMetrics> process_; // before exporter_ and pusher_: outlives both
  std::unique_ptr<MetricsExporter> exporter_;
  std::unique_ptr<PushgatewayPusher> pusher_;
};

} // namespace chimera::monitoring
