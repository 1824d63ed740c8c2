// The facade: names, labels, and what each call does to the series.
#include "monitoring/training_metrics.h"

#include <gtest/gtest.h>
#include <prometheus/registry.h>
#include <prometheus/text_serializer.h>

#include <cmath>
#include <limits>

#include "tests/monitoring/exposition.h"

namespace chimera::monitoring {
namespace {

std::string text(const prometheus::Registry &r) {
  return prometheus::TextSerializer().Serialize(r.Collect());
}

using testing::find_value;
using testing::has_series;

struct TrainingMetricsTest : ::testing::Test {
  std::shared_ptr<prometheus::Registry> registry =
      std::make_shared<prometheus::Registry>();
  TrainingMetrics m{registry, MetricLabels{"run1", "distill", 3, "node7"},
                    /*checkpoint_every_steps=*/100};
  // The series `name` of this process (all four constant labels) with `extra`
  // labels.
  double value(const std::string &t, const std::string &name,
               std::map<std::string, std::string> extra = {}) const {
    extra.insert({{"job", "run1"},
                  {"stage", "distill"},
                  {"rank", "3"},
                  {"host", "node7"}});
    return find_value(t, name, extra);
  }
};

StepStats good_step() {
  StepStats s;
  s.samples = 4;
  s.frames = 400;
  s.loss_total = 2.5;
  s.loss_rpe = 2.0;
  s.loss_dist = 0.5;
  s.learning_rate = 1.5e-4;
  s.grad_norm = 0.75;
  s.step_seconds = 0.5;
  s.data_wait_seconds = 0.1;
  s.allreduce_exposed_seconds = 0.05;
  s.mfu = 0.4;
  return s;
}

TEST_F(TrainingMetricsTest, StepUpdatesCountersGaugesAndHistogram) {
  m.on_step(good_step());
  m.on_step(good_step());
  const std::string t = text(*registry);
  EXPECT_EQ(value(t, "chimera_steps_total"), 2);
  EXPECT_EQ(value(t, "chimera_samples_total"), 8);
  EXPECT_EQ(value(t, "chimera_frames_total"), 800);
  EXPECT_EQ(value(t, "chimera_bad_steps_total"), 0);
  EXPECT_EQ(value(t, "chimera_loss", {{"component", "total"}}), 2.5);
  EXPECT_EQ(value(t, "chimera_loss", {{"component", "rpe"}}), 2.0);
  EXPECT_EQ(value(t, "chimera_loss", {{"component", "dist"}}), 0.5);
  EXPECT_FALSE(has_series(t, "chimera_loss", {{"component", "mim"}}))
      << "unset components are not exported";
  EXPECT_DOUBLE_EQ(value(t, "chimera_learning_rate"), 1.5e-4);
  EXPECT_EQ(value(t, "chimera_grad_norm"), 0.75);
  EXPECT_EQ(value(t, "chimera_step_duration_seconds_count"), 2);
  EXPECT_EQ(value(t, "chimera_step_duration_seconds_sum"), 1.0);
  EXPECT_DOUBLE_EQ(value(t, "chimera_data_wait_seconds_total"), 0.2);
  EXPECT_DOUBLE_EQ(value(t, "chimera_allreduce_exposed_seconds_total"), 0.1);
  EXPECT_EQ(value(t, "chimera_throughput_frames_per_second"), 800);
  EXPECT_EQ(value(t, "chimera_mfu_ratio"), 0.4);
  // every_steps (100) times the mean step time (0.5 s).
  EXPECT_DOUBLE_EQ(value(t, "chimera_checkpoint_expected_interval_seconds"),
                   50);
}

TEST_F(TrainingMetricsTest, MfuAndGpuMemoryOnlyOnceReported) {
  StepStats s = good_step();
  s.mfu.reset();
  m.on_step(s);
  const std::string t = text(*registry);
  EXPECT_FALSE(has_series(t, "chimera_mfu_ratio"));
  EXPECT_FALSE(has_series(t, "chimera_gpu_memory_bytes"));
}

TEST_F(TrainingMetricsTest, SkippedOrNonFiniteStepsAreBadNotProgress) {
  StepStats skipped = good_step();
  skipped.skipped = true;
  StepStats nan = good_step();
  nan.loss_rpe = std::numeric_limits<double>::quiet_NaN();
  StepStats inf = good_step();
  inf.grad_norm = std::numeric_limits<double>::infinity();
  m.on_step(skipped);
  m.on_step(inf);
  m.on_step(nan);
  const std::string t = text(*registry);
  EXPECT_EQ(value(t, "chimera_bad_steps_total"), 3);
  EXPECT_EQ(value(t, "chimera_steps_total"), 0);
  EXPECT_EQ(value(t, "chimera_samples_total"), 0);
  EXPECT_TRUE(std::isnan(value(t, "chimera_loss", {{"component", "rpe"}})))
      << "NaN stays visible";
}

TEST_F(TrainingMetricsTest, ProgressTimestampsStartAtConstructionAndMove) {
  const std::string t0 = text(*registry);
  const double start = value(t0, "chimera_start_timestamp_seconds");
  EXPECT_GT(start, 1.6e9);
  EXPECT_EQ(value(t0, "chimera_last_progress_timestamp_seconds"), start);
  EXPECT_FALSE(
      has_series(t0, "chimera_checkpoint_last_success_timestamp_seconds"))
      << "no checkpoint yet: no series, not a 1970 timestamp";
  m.on_checkpoint(2.5);
  m.heartbeat();
  const std::string t1 = text(*registry);
  EXPECT_GE(value(t1, "chimera_checkpoint_last_success_timestamp_seconds"),
            start);
  EXPECT_EQ(value(t1, "chimera_checkpoint_duration_seconds"), 2.5);
  EXPECT_GE(value(t1, "chimera_last_progress_timestamp_seconds"), start);
}

TEST_F(TrainingMetricsTest, CacheGpuEvalAndPushCounters) {
  m.on_cache_lookup(7, 3);
  m.on_cache_lookup(1, 0);
  m.on_cache_build(12);
  m.set_gpu_memory(1e9, 2e9);
  m.set_eval_accuracy("Chimera (ours)", "1m_10deg", 200, 0.25);
  m.set_eval_accuracy("Kinaema", "2m_90deg", 800, 0.75);
  m.on_push_failure();
  m.on_checkpoint_failed();
  const std::string t = text(*registry);
  EXPECT_EQ(value(t, "chimera_cache_targets_total", {{"result", "hit"}}), 8);
  EXPECT_EQ(value(t, "chimera_cache_targets_total", {{"result", "miss"}}), 3);
  EXPECT_EQ(value(t, "chimera_cache_build_targets_total"), 12);
  EXPECT_EQ(value(t, "chimera_gpu_memory_bytes", {{"kind", "allocated"}}), 1e9);
  EXPECT_EQ(value(t, "chimera_gpu_memory_bytes", {{"kind", "reserved"}}), 2e9);
  EXPECT_EQ(value(t, "chimera_eval_accuracy",
                  {{"model", "Chimera (ours)"},
                   {"seq_len", "200"},
                   {"threshold", "1m_10deg"}}),
            0.25);
  EXPECT_EQ(value(t, "chimera_eval_accuracy",
                  {{"model", "Kinaema"},
                   {"seq_len", "800"},
                   {"threshold", "2m_90deg"}}),
            0.75);
  EXPECT_EQ(value(t, "chimera_pushgateway_failures_total"), 1);
  EXPECT_EQ(value(t, "chimera_checkpoint_failures_total"), 1);
}

TEST_F(TrainingMetricsTest, RunStepsAndBuildInfo) {
  m.set_run_steps(120, 500);
  const std::string t = text(*registry);
  EXPECT_EQ(value(t, "chimera_run_step"), 120);
  EXPECT_EQ(value(t, "chimera_run_steps_planned"), 500);
#ifdef CHIMERA_HAS_CUDA
  const std::string cuda = "yes";
#else
  const std::string cuda = "no";
#endif
  EXPECT_EQ(value(t, "chimera_build_info",
                  {{"version", CHIMERA_VERSION}, {"cuda", cuda}}),
            1);
}

TEST_F(TrainingMetricsTest, RunFinishedAppearsOnlyAtACleanEnd) {
  EXPECT_FALSE(has_series(text(*registry),
                          "chimera_run_finished_timestamp_seconds", {}))
      << "a running (or crashed) process has no finished mark";
  const double start =
      value(text(*registry), "chimera_start_timestamp_seconds");
  m.on_run_end(RunEnd::kRequeue);
  const std::string t = text(*registry);
  EXPECT_GE(value(t, "chimera_run_finished_timestamp_seconds",
                  {{"outcome", "requeue"}}),
            start);
  EXPECT_FALSE(has_series(t, "chimera_run_finished_timestamp_seconds",
                          {{"outcome", "complete"}}));
}

TEST_F(TrainingMetricsTest, RejectsHighCardinalityOrUnknownLabelValues) {
  EXPECT_THROW(m.set_eval_accuracy("m", "1.5m_10deg", 200, 0.1),
               std::invalid_argument);
  EXPECT_THROW(TrainingMetrics(registry, MetricLabels{"j", "training", 0, "h"}),
               std::invalid_argument);
  EXPECT_THROW(TrainingMetrics(nullptr, MetricLabels{}), std::invalid_argument);
}

TEST(TrainingMetricsBuckets, IncreasingAndCoverMillisecondsToMinutes) {
  const auto b = TrainingMetrics::step_duration_buckets();
  ASSERT_GE(b.size(), 10u);
  for (size_t i = 1; i < b.size(); ++i)
    EXPECT_GT(b[i], b[i - 1]);
  EXPECT_LE(b.front(), 0.01);
  EXPECT_GE(b.back(), 60);
}

} // namespace
} // namespace chimera::monitoring
