#pragma once
// The typed facade training loops report through: one object per process,
// every metric carrying the labels job, stage, rank and host. Loops never see
// prometheus-cpp types. All methods are thread-safe and cheap (atomics, plus a
// mutex for the lazily created label children).
#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "monitoring/monitor_options.h"
#include "monitoring/step_stats.h"

namespace prometheus {
class Counter;
class Gauge;
class Histogram;
class Registry;
template <typename T> class Family;
} // namespace prometheus

namespace chimera::monitoring {

// The constant labels of every series of one process.
struct MetricLabels {
  std::string job = "chimera";
  std::string stage = "teacher"; // teacher|distill|cache|eval
  int rank = 0;
  std::string host;

  // {job, stage, rank, host} as Prometheus label pairs.
  std::map<std::string, std::string> as_map() const {
    return {{"job", job}, {"stage", stage}, {"rank", std::to_string(rank)}, {"host", host}};
  }
};

class TrainingMetrics {
public:
  // Registers every family in `registry`. `checkpoint_every_steps` (0 = none)
  // turns the mean step time into chimera_checkpoint_expected_interval_seconds,
  // which the stale-checkpoint alert compares the checkpoint age against.
  TrainingMetrics(std::shared_ptr<prometheus::Registry> registry,
                  MetricLabels labels, int64_t checkpoint_every_steps = 0);

  // One optimizer step. A skipped step, or one with a non-finite loss or
  // gradient norm, counts in chimera_bad_steps_total instead of steps/samples;
  // every step refreshes chimera_last_progress_timestamp_seconds.
  void on_step(const StepStats &stats);
  // Liveness for loops without optimizer steps (eval, long cache builds).
  void heartbeat();
  void on_checkpoint(double seconds); // a checkpoint was saved successfully
  void on_checkpoint_failed();
  void set_gpu_memory(double allocated_bytes, double reserved_bytes);
  // Student steps: targets found in / missing from the teacher-target cache.
  void on_cache_lookup(int64_t hits, int64_t misses);
  // build-cache: targets written.
  void on_cache_build(int64_t targets);
  // The run's optimizer step (resumed steps included) and the step it ends
  // at: with the step rate they give the dashboard's ETA.
  void set_run_steps(int64_t step, int64_t planned);
  // One evaluated model (its display name). threshold: 1m_10deg | 1m_90deg |
  // 2m_90deg (anything else throws std::invalid_argument: labels must stay
  // low-cardinality). accuracy: a fraction in [0, 1].
  void set_eval_accuracy(const std::string &model, const std::string &threshold,
                         int64_t seq_len, double accuracy);
  // A validation during training (trainer/eval/validation_curve.h) at optimizer step
  // `step`: rpe_loss, and accuracy by threshold (as set_eval_accuracy, 0..1).
  void set_validation(int64_t step, double rpe_loss,
                      const std::map<std::string, double> &accuracy);
  // The process ended cleanly: chimera_run_finished_timestamp_seconds{outcome}
  // appears, and the alert rules leave this rank's series alone.
  void on_run_end(RunEnd end);
  // Counted by PushgatewayPusher.
  void on_push_failure();

  const MetricLabels &labels() const { return labels_; }
  const std::shared_ptr<prometheus::Registry> &registry() const {
    return registry_;
  }

  // Bucket upper bounds of chimera_step_duration_seconds (10 ms .. ~2 min).
  static std::vector<double> step_duration_buckets();

private:
  prometheus::Gauge &loss_gauge(const char *component);
  void touch_progress();

  std::shared_ptr<prometheus::Registry> registry_;
  MetricLabels labels_;
  int64_t checkpoint_every_steps_;

  prometheus::Counter *steps_ = nullptr;
  prometheus::Counter *samples_ = nullptr;
  prometheus::Counter *frames_ = nullptr;
  prometheus::Counter *bad_steps_ = nullptr;
  prometheus::Family<prometheus::Gauge> *loss_family_ = nullptr;
  std::map<std::string, prometheus::Gauge *>
      loss_; // by component, created on first use
  prometheus::Gauge *learning_rate_ = nullptr;
  prometheus::Gauge *grad_norm_ = nullptr;
  prometheus::Histogram *step_duration_ = nullptr;
  prometheus::Counter *data_wait_ = nullptr;
  prometheus::Counter *allreduce_exposed_ = nullptr;
  prometheus::Gauge *throughput_ = nullptr;
  prometheus::Family<prometheus::Gauge> *mfu_family_ = nullptr;
  prometheus::Family<prometheus::Gauge> *gpu_family_ = nullptr;
  prometheus::Counter *cache_hits_ = nullptr;
  prometheus::Counter *cache_misses_ = nullptr;
  prometheus::Counter *cache_built_ = nullptr;
  prometheus::Gauge *checkpoint_duration_ = nullptr;
  prometheus::Family<prometheus::Gauge> *checkpoint_last_family_ = nullptr;
  prometheus::Gauge *checkpoint_last_ = nullptr; // created at the first success
  prometheus::Gauge *checkpoint_interval_ = nullptr;
  prometheus::Counter *checkpoint_failures_ = nullptr;
  prometheus::Gauge *last_progress_ = nullptr;
  prometheus::Gauge *start_time_ = nullptr;
  prometheus::Family<prometheus::Gauge> *eval_family_ = nullptr;
  prometheus::Family<prometheus::Gauge> *validation_accuracy_family_ = nullptr;
  prometheus::Gauge *validation_loss_ = nullptr;
  prometheus::Gauge *validation_step_ = nullptr;
  prometheus::Counter *push_failures_ = nullptr;
  prometheus::Gauge *run_step_ = nullptr;
  prometheus::Gauge *run_steps_planned_ = nullptr;
  prometheus::Family<prometheus::Gauge> *run_finished_family_ = nullptr;

  std::mutex mutex_; // guards the lazily created children and the mean
  double mean_step_seconds_ = 0; // exponential moving average of step time
};

} // namespace chimera::monitoring
