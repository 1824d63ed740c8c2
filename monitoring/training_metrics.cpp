#include "monitoring/training_metrics.h"

#include <prometheus/counter.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

#include <cmath>
#include <stdexcept>

namespace chimera::monitoring {
namespace {

#ifdef CHIMERA_VERSION
constexpr const char *kVersion = CHIMERA_VERSION;
#else
constexpr const char *kVersion = "unknown";
#endif
#ifdef CHIMERA_HAS_CUDA
constexpr const char *kCuda = "yes";
#else
constexpr const char *kCuda = "no";
#endif

double now_seconds() {
  using namespace std::chrono;
  return duration<double>(system_clock::now().time_since_epoch()).count();
}

template <class T>
prometheus::Family<T> &family(prometheus::detail::Builder<T> builder,
                              const std::string &name, const std::string &help,
                              const prometheus::Labels &labels,
                              prometheus::Registry &registry) {
  return builder.Name(name).Help(help).Labels(labels).Register(registry);
}

} // namespace

std::vector<double> TrainingMetrics::step_duration_buckets() {
  // Powers of two from 10 ms: covers tiny CPU configs and paper-size GPU steps.
  std::vector<double> b;
  for (double v = 0.01; v < 200; v *= 2)
    b.push_back(v);
  return b;
}

TrainingMetrics::TrainingMetrics(std::shared_ptr<prometheus::Registry> registry,
                                 MetricLabels labels,
                                 int64_t checkpoint_every_steps)
    : registry_(std::move(registry)), labels_(std::move(labels)),
      checkpoint_every_steps_(checkpoint_every_steps) {
  if (!registry_)
    throw std::invalid_argument("TrainingMetrics: null registry");
  if (labels_.stage != "teacher" && labels_.stage != "distill" && labels_.stage != "pretrain" &&
      labels_.stage != "cache" && labels_.stage != "eval")
    throw std::invalid_argument(
        "TrainingMetrics: stage must be teacher|distill|pretrain|cache|eval (got '" +
        labels_.stage + "')");
  const prometheus::Labels constant = labels_.as_map();
  auto &r = *registry_;
  using prometheus::BuildCounter;
  using prometheus::BuildGauge;
  using prometheus::BuildHistogram;

  steps_ = &family(BuildCounter(), "chimera_steps_total",
                   "Optimizer steps completed", constant, r)
                .Add({});
  samples_ = &family(BuildCounter(), "chimera_samples_total",
                     "Episodes consumed by completed steps", constant, r)
                  .Add({});
  frames_ = &family(BuildCounter(), "chimera_frames_total",
                    "Frames processed by completed steps", constant, r)
                 .Add({});
  bad_steps_ =
      &family(BuildCounter(), "chimera_bad_steps_total",
              "Steps skipped or with a non-finite loss or gradient norm",
              constant, r)
           .Add({});
  loss_family_ = &family(
      BuildGauge(), "chimera_loss",
      "Loss of the last step by component (total|rpe|mim|dist)", constant, r);
  loss_gauge("total");
  learning_rate_ = &family(BuildGauge(), "chimera_learning_rate",
                           "Learning rate of the last step", constant, r)
                        .Add({});
  grad_norm_ = &family(BuildGauge(), "chimera_grad_norm",
                       "Global gradient norm before clipping", constant, r)
                    .Add({});
  step_duration_ = &family(BuildHistogram(), "chimera_step_duration_seconds",
                           "Wall time of one step", constant, r)
                        .Add({}, step_duration_buckets());
  data_wait_ = &family(BuildCounter(), "chimera_data_wait_seconds_total",
                       "Time spent waiting for batches", constant, r)
                    .Add({});
  allreduce_exposed_ =
      &family(BuildCounter(), "chimera_allreduce_exposed_seconds_total",
              "Gradient all-reduce time not overlapped with backward", constant,
              r)
           .Add({});
  throughput_ = &family(BuildGauge(), "chimera_throughput_frames_per_second",
                        "Frames per second of the last step", constant, r)
                     .Add({});
  // MFU and GPU memory appear once reported: a CPU run or a loop that cannot
  // count its FLOPs exports no 0 that reads as a measurement.
  mfu_family_ =
      &family(BuildGauge(), "chimera_mfu_ratio",
              "Model FLOP utilization of the last step (0..1)", constant, r);
  gpu_family_ =
      &family(BuildGauge(), "chimera_gpu_memory_bytes",
              "GPU memory held by the caching allocator (allocated|reserved)",
              constant, r);
  auto &cache = family(BuildCounter(), "chimera_cache_targets_total",
                       "Teacher-target cache lookups (hit|miss)", constant, r);
  cache_hits_ = &cache.Add({{"result", "hit"}});
  cache_misses_ = &cache.Add({{"result", "miss"}});
  cache_built_ = &family(BuildCounter(), "chimera_cache_build_targets_total",
                         "Teacher targets written by build-cache", constant, r)
                      .Add({});
  checkpoint_duration_ =
      &family(BuildGauge(), "chimera_checkpoint_duration_seconds",
              "Wall time of the last successful checkpoint save", constant, r)
           .Add({});
  // Created at the first success: a 0 would read as a 50-year-old checkpoint.
  checkpoint_last_family_ =
      &family(BuildGauge(), "chimera_checkpoint_last_success_timestamp_seconds",
              "Unix time of the last successful checkpoint", constant, r);
  checkpoint_failures_ =
      &family(BuildCounter(), "chimera_checkpoint_failures_total",
              "Failed checkpoint saves", constant, r)
           .Add({});
  if (checkpoint_every_steps_ > 0)
    checkpoint_interval_ =
        &family(BuildGauge(), "chimera_checkpoint_expected_interval_seconds",
                "checkpoint.every_steps times the mean step time", constant, r)
             .Add({});
  last_progress_ =
      &family(BuildGauge(), "chimera_last_progress_timestamp_seconds",
              "Unix time of the last step or heartbeat", constant, r)
           .Add({});
  start_time_ = &family(BuildGauge(), "chimera_start_timestamp_seconds",
                        "Unix time the metrics were created", constant, r)
                     .Add({});
  eval_family_ = &family(BuildGauge(), "chimera_eval_accuracy",
                         "Mem-RPE accuracy (0..1) by model, threshold "
                         "(1m_10deg|1m_90deg|2m_90deg) and sequence length",
                         constant, r);
  validation_accuracy_family_ =
      &family(BuildGauge(), "chimera_validation_accuracy",
              "Held-out accuracy (0..1) of the model being trained, by "
              "threshold, at the last validation",
              constant, r);
  validation_loss_ =
      &family(BuildGauge(), "chimera_validation_rpe_loss",
              "Held-out L_RPE of the model being trained at the last validation",
              constant, r)
           .Add({});
  validation_step_ =
      &family(BuildGauge(), "chimera_validation_step",
              "Optimizer step of the last validation", constant, r)
           .Add({});
  push_failures_ = &family(BuildCounter(), "chimera_pushgateway_failures_total",
                           "Failed Pushgateway pushes", constant, r)
                        .Add({});

  run_step_ = &family(BuildGauge(), "chimera_run_step",
                      "Optimizer step of the run, resumed steps included",
                      constant, r)
                   .Add({});
  run_steps_planned_ =
      &family(BuildGauge(), "chimera_run_steps_planned",
              "Optimizer step the run ends at (train.steps or epochs)",
              constant, r)
           .Add({});
  // Created at a clean end only: its absence is what a crash looks like.
  run_finished_family_ =
      &family(BuildGauge(), "chimera_run_finished_timestamp_seconds",
              "Unix time the process ended cleanly, by outcome "
              "(complete: exit 0, requeue: exit 75)",
              constant, r);
  family(BuildGauge(), "chimera_build_info",
         "Always 1; the labels name the build", constant, r)
      .Add({{"version", kVersion}, {"cuda", kCuda}})
      .Set(1);

  const double now = now_seconds();
  start_time_->Set(now);
  last_progress_->Set(
      now); // the hang alert counts from the start, not from 1970
}

prometheus::Gauge &TrainingMetrics::loss_gauge(const char *component) {
  // Caller holds mutex_ (or is the constructor).
  auto it = loss_.find(component);
  if (it != loss_.end())
    return *it->second;
  auto *g = &loss_family_->Add({{"component", component}});
  loss_.emplace(component, g);
  return *g;
}

void TrainingMetrics::touch_progress() { last_progress_->Set(now_seconds()); }

void TrainingMetrics::on_step(const StepStats &s) {
  bool finite = std::isfinite(s.loss_total) && std::isfinite(s.grad_norm);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    loss_gauge("total").Set(s.loss_total);
    const std::pair<const char *, const std::optional<double> *> parts[] = {
        {"rpe", &s.loss_rpe}, {"mim", &s.loss_mim}, {"dist", &s.loss_dist}};
    for (const auto &[name, value] : parts) {
      if (!value->has_value())
        continue;
      loss_gauge(name).Set(**value);
      finite = finite && std::isfinite(**value);
    }
    if (s.step_seconds > 0) {
      // EMA: the expected checkpoint interval follows slow drifts, not single
      // slow steps.
      mean_step_seconds_ = mean_step_seconds_ == 0 ? s.step_seconds
                                                   : 0.9 * mean_step_seconds_ +
                                                         0.1 * s.step_seconds;
      if (checkpoint_interval_)
        checkpoint_interval_->Set(mean_step_seconds_ * checkpoint_every_steps_);
    }
  }
  grad_norm_->Set(s.grad_norm);
  learning_rate_->Set(s.learning_rate);
  if (s.step_seconds >= 0)
    step_duration_->Observe(s.step_seconds);
  if (s.data_wait_seconds > 0)
    data_wait_->Increment(s.data_wait_seconds);
  if (s.allreduce_exposed_seconds > 0)
    allreduce_exposed_->Increment(s.allreduce_exposed_seconds);
  if (s.skipped || !finite) {
    bad_steps_->Increment();
  } else {
    steps_->Increment();
    if (s.samples > 0)
      samples_->Increment(static_cast<double>(s.samples));
    if (s.frames > 0)
      frames_->Increment(static_cast<double>(s.frames));
    if (s.step_seconds > 0)
      throughput_->Set(static_cast<double>(s.frames) / s.step_seconds);
    if (s.mfu)
      mfu_family_->Add({}).Set(*s.mfu); // Add returns the existing child
  }
  touch_progress();
}

void TrainingMetrics::heartbeat() { touch_progress(); }

void TrainingMetrics::on_checkpoint(double seconds) {
  checkpoint_duration_->Set(seconds);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!checkpoint_last_)
      checkpoint_last_ = &checkpoint_last_family_->Add({});
  }
  checkpoint_last_->Set(now_seconds());
  touch_progress();
}

void TrainingMetrics::on_checkpoint_failed() {
  checkpoint_failures_->Increment();
}

void TrainingMetrics::set_gpu_memory(double allocated_bytes,
                                     double reserved_bytes) {
  gpu_family_->Add({{"kind", "allocated"}}).Set(allocated_bytes);
  gpu_family_->Add({{"kind", "reserved"}}).Set(reserved_bytes);
}

void TrainingMetrics::on_cache_lookup(int64_t hits, int64_t misses) {
  if (hits > 0)
    cache_hits_->Increment(static_cast<double>(hits));
  if (misses > 0)
    cache_misses_->Increment(static_cast<double>(misses));
}

void TrainingMetrics::on_cache_build(int64_t targets) {
  if (targets > 0)
    cache_built_->Increment(static_cast<double>(targets));
  touch_progress();
}

void TrainingMetrics::set_run_steps(int64_t step, int64_t planned) {
  run_step_->Set(static_cast<double>(step));
  run_steps_planned_->Set(static_cast<double>(planned));
}

void TrainingMetrics::on_run_end(RunEnd end) {
  std::lock_guard<std::mutex> lock(mutex_);
  run_finished_family_->Add({{"outcome", run_end_name(end)}}).Set(now_seconds());
}

void TrainingMetrics::set_eval_accuracy(const std::string &model,
                                        const std::string &threshold,
                                        int64_t seq_len, double accuracy) {
  if (threshold != "1m_10deg" && threshold != "1m_90deg" &&
      threshold != "2m_90deg")
    throw std::invalid_argument("chimera_eval_accuracy: threshold must be "
                                "1m_10deg|1m_90deg|2m_90deg (got '" +
                                threshold + "')");
  std::lock_guard<std::mutex> lock(
      mutex_); // Family::Add is safe, the pair lookup is cheap
  eval_family_
      ->Add({{"model", model},
             {"threshold", threshold},
             {"seq_len", std::to_string(seq_len)}})
      .Set(accuracy);
}

void TrainingMetrics::set_validation(
    int64_t step, double rpe_loss,
    const std::map<std::string, double> &accuracy) {
  std::lock_guard<std::mutex> lock(mutex_);
  for (const auto &[threshold, value] : accuracy)
    validation_accuracy_family_->Add({{"threshold", threshold}}).Set(value);
  validation_loss_->Set(rpe_loss);
  validation_step_->Set(static_cast<double>(step));
}

void TrainingMetrics::on_push_failure() { push_failures_->Increment(); }

} // namespace chimera::monitoring
