// Not a unit test: a stand-in training rank for the Prometheus end-to-end test
// (tests/python/test_monitoring_prometheus.py) until `chimera train-teacher`
// reports through monitoring. Disabled, so it runs only when asked for:
//
//   mpirun -np 2 chimera_monitoring_tests --gtest_also_run_disabled_tests
//          --gtest_filter=FakeTrainingRank.DISABLED_Run
//
// It serves /metrics as a real rank would (Monitor built from monitoring.*-like
// values), rank 0 writes the file-SD JSON, and every metric the dashboard
// plots gets data. Settings come from the environment:
//   CHIMERA_MONITORING_PORT, _SD_FILE, _JOB, _PUSHGATEWAY, _PUSH_EVERY_S
//   monitoring.* CHIMERA_FAKE_RANK_STOP_FILE  stop once this file exists
//   CHIMERA_FAKE_RANK_SECONDS    stop after this long anyway (default 30)
// Rank and local rank come from Open MPI's environment (else rank 0 of 1).
#include <gtest/gtest.h>

#include <sys/stat.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <string>
#include <thread>

#include "monitoring/monitor.h"

namespace chimera::monitoring {
namespace {

std::string env(const char *name, const std::string &fallback = "") {
  const char *v = std::getenv(name);
  return v ? v : fallback;
}

bool exists(const std::string &path) {
  struct stat st;
  return !path.empty() && ::stat(path.c_str(), &st) == 0;
}

TEST(FakeTrainingRank, DISABLED_Run) {
  RankInfo rank;
  rank.rank = std::stoi(env("OMPI_COMM_WORLD_RANK", "0"));
  rank.local_rank = std::stoi(env("OMPI_COMM_WORLD_LOCAL_RANK", "0"));
  rank.world_size = std::stoi(env("OMPI_COMM_WORLD_SIZE", "1"));
  MonitorOptions o;
  o.port = std::stoi(env("CHIMERA_MONITORING_PORT", "9400"));
  o.sd_file = env("CHIMERA_MONITORING_SD_FILE");
  o.job = env("CHIMERA_MONITORING_JOB", "chimera-fake");
  o.pushgateway = env("CHIMERA_MONITORING_PUSHGATEWAY");
  o.push_every_s = std::stod(env("CHIMERA_MONITORING_PUSH_EVERY_S", "0"));
  o.checkpoint_every_steps = 10;
  const std::string stop_file = env("CHIMERA_FAKE_RANK_STOP_FILE");
  const double max_seconds = std::stod(env("CHIMERA_FAKE_RANK_SECONDS", "30"));

  Monitor monitor(o, rank, Stage::kTeacher);
  // One host: every rank's endpoint is port + local rank (a real run
  // all-gathers endpoint()).
  std::vector<std::string> endpoints;
  for (int r = 0; r < rank.world_size; ++r)
    endpoints.push_back("127.0.0.1:" + std::to_string(o.port + r));
  monitor.publish_targets(endpoints);

  auto &m = monitor.metrics();
  const auto start = std::chrono::steady_clock::now();
  const double slow = 1.0 + 0.5 * rank.rank; // rank 1 is the straggler
  for (int step = 0;; ++step) {
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
            .count();
    if (elapsed > max_seconds || exists(stop_file))
      break;
    const double step_seconds = 0.05;
    std::this_thread::sleep_for(std::chrono::duration<double>(step_seconds));
    StepStats s;
    s.samples = 4;
    s.frames = 4 * 100;
    s.loss_rpe = 3.0 * std::exp(-0.01 * step);
    s.loss_mim = 0.5 * std::exp(-0.02 * step);
    s.loss_total = *s.loss_rpe + *s.loss_mim;
    s.learning_rate = 1.5e-4 * std::min(1.0, (step + 1) / 20.0);
    s.grad_norm = 1.0 / (1 + 0.1 * step);
    s.step_seconds = step_seconds;
    s.data_wait_seconds = 0.002 * slow;
    s.allreduce_exposed_seconds = 0.01 / slow;
    s.mfu = 0.35 / slow;
    s.skipped = step == 7;
    m.on_step(s);
    m.set_run_steps(step + 1, 100000);
    m.set_gpu_memory(1e9 + 1e6 * step, 2e9);
    m.on_cache_lookup(3, 1);
    m.on_cache_build(2);
    if (step % 10 == 0)
      m.on_checkpoint(0.01);
    if (step == 3) {
      for (int len : {200, 800}) {
        m.set_eval_accuracy("Chimera (ours)", "1m_10deg", len, 0.2);
        m.set_eval_accuracy("Chimera (ours)", "1m_90deg", len, 0.5);
        m.set_eval_accuracy("Chimera (ours)", "2m_90deg", len, 0.7);
      }
    }
  }
  monitor.finish();
}

} // namespace
} // namespace chimera::monitoring
