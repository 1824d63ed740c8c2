#include "monitoring/monitor.h"

#include <prometheus/registry.h>

#include <iostream>

#include "monitoring/file_sd.h"
#include "monitoring/metrics_exporter.h"
#include "monitoring/process_metrics.h"
#include "monitoring/pushgateway_pusher.h"

namespace chimera::monitoring {

Monitor::Monitor(const MonitorOptions &options, const RankInfo &rank,
                 Stage stage, Logger log)
    : options_(options), rank_(rank), stage_(stage), log_(std::move(log)) {
  if (!log_)
    log_ = [](const std::string &line) { std::cerr << line << std::endl; };
  if (rank_.host.empty())
    rank_.host = local_host_name();
  registry_ = std::make_shared<prometheus::Registry>();
  MetricLabels labels{options_.job, stage_name(stage_), rank_.rank, rank_.host};
  metrics_ = std::make_unique<TrainingMetrics>(registry_, labels,
                                               options_.checkpoint_every_steps);
  process_ = std::make_unique<ProcessMetrics>(*registry_, labels.as_map());
  ProcessMetrics *process = process_.get(); // outlives exporter and pusher
  if (options_.enabled) {
    exporter_ = std::make_unique<MetricsExporter>(
        registry_, options_.bind, options_.port + rank_.local_rank,
        options_.next_free_port, 2.0, [process] { process->refresh(); });
  }
  if (!options_.pushgateway.empty()) {
    PushgatewayPusher::Options push;
    push.address = options_.pushgateway;
    push.job = options_.job;
    push.grouping = {{"stage", labels.stage},
                     {"rank", std::to_string(rank_.rank)}};
    push.every_s = options_.push_every_s;
    push.final_timeout_s = options_.push_timeout_s;
    push.before_push = [process] { process->refresh(); };
    TrainingMetrics *m =
        metrics_.get(); // outlives the pusher: reset first in finish()
    pusher_ = std::make_unique<PushgatewayPusher>(
        registry_, push, [m] { m->on_push_failure(); }, log_);
  }
}

Monitor::~Monitor() { finish(); }

int Monitor::port() const { return exporter_ ? exporter_->port() : 0; }

std::string Monitor::endpoint() const {
  if (!exporter_)
    return "";
  std::string host = options_.advertise_host;
  if (host.empty()) {
    const std::string &b = options_.bind;
    host = (b.empty() || b == "0.0.0.0" || b == "::" || b == "[::]")
               ? rank_.host
               : b;
  }
  if (host.find(':') != std::string::npos && host.front() != '[')
    host = "[" + host + "]";
  return host + ":" + std::to_string(exporter_->port());
}

void Monitor::publish_targets(const std::vector<std::string> &endpoints) const {
  if (rank_.rank != 0 || options_.sd_file.empty())
    return;
  write_file_sd(options_.sd_file, endpoints, options_.job, stage_name(stage_));
}

void Monitor::end_run(RunEnd end) {
  metrics_->on_run_end(end);
  if (rank_.rank == 0 && !options_.sd_file.empty()) {
    try {
      remove_file_sd(options_.sd_file);
    } catch (const std::exception &e) {
      log_(std::string("monitoring: ") + e.what());
    }
  }
  finish();
}

void Monitor::finish() {
  if (!pusher_)
    return;
  try {
    pusher_->finish();
  } catch (const std::exception &e) { // monitoring must never end a run
    log_(std::string("monitoring: final push failed: ") + e.what());
  }
  pusher_.reset();
}

} // namespace chimera::monitoring
