// run_evaluation (trainer/eval/eval_runner.h) end to end, in process, on the
// tiny config: simulated train/test splits, a teacher and a Kinaema student
// trained for one step. EvalHooks::predictions replaces the models' outputs
// right before they are scored, so everything else — memories, query
// selection, ground truth, pose_errors, the counters of Table 1 and of every
// curve — is the code `chimera eval` runs.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <torch/torch.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "checkpoints/durable_file.h"
#include "trainer/config/config.h"
#include "trainer/distill_stage.h"
#include "trainer/eval/eval_runner.h"
#include "trainer/simulate_stage.h"
#include "trainer/teacher_stage.h"

namespace chimera::trainer {
namespace {
namespace fs = std::filesystem;  // paths only: see checkpoints/durable_file.h

fs::path g_dir;  // the suite's data and checkpoints

std::vector<std::string> tiny_overrides() {
  return {"data.train=" + (g_dir / "train.h5").string(),
          "data.test=" + (g_dir / "test.h5").string(),
          "data.episodes=4",
          "train.steps=1",
          "train.out=" + (g_dir / "teacher").string(),
          "distill.out=" + (g_dir / "student").string(),
          "distill.weight=0",
          "eval.out=" + (g_dir / "eval").string(),
          "eval.checkpoints=[" + (g_dir / "teacher").string() + "," + (g_dir / "student").string() + "]"};
}

config::Config tiny(const std::vector<std::string>& more = {}) {
  auto overrides = tiny_overrides();
  overrides.insert(overrides.end(), more.begin(), more.end());
  return config::load_config(std::string(CHIMERA_SOURCE_DIR) + "/configs/tiny.yaml", overrides);
}

class EvalRunner : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const char* tmp = std::getenv("TMPDIR");
    g_dir = fs::path(tmp && *tmp ? tmp : "/tmp") / ("chimera_eval_runner_" + std::to_string(::getpid()));
    checkpoints::durable::remove_tree(g_dir);
    ASSERT_EQ(::mkdir(g_dir.c_str(), 0755), 0) << g_dir;
    run_simulation(tiny({"data.split=train"}));
    run_simulation(tiny({"data.split=test"}));
    StageOptions quiet;
    quiet.print_config = false;
    ASSERT_EQ(run_teacher_training(tiny(), quiet), 0);
    ASSERT_EQ(run_distillation(tiny(), quiet), 0);
  }
  static void TearDownTestSuite() { checkpoints::durable::remove_tree(g_dir); }
};

// The ground truth as a decoder output (t, R row-major).
torch::Tensor as_pose12(const torch::Tensor& t, const torch::Tensor& R) {
  return torch::cat({t, R.reshape({-1, 9})}, 1);
}

// Every counter of a model's result, with a label for failure messages.
std::vector<std::pair<std::string, AccuracyCounter>> all_counters(const ModelResult& m) {
  std::vector<std::pair<std::string, AccuracyCounter>> out;
  for (const auto& e : m.table) out.emplace_back("table seq_len " + std::to_string(e.seq_len), e.accuracy);
  for (size_t i = 0; i < m.query_age.by_query_step.bins.size(); ++i)
    out.emplace_back("query_age bin " + std::to_string(i), m.query_age.by_query_step.bins[i]);
  for (size_t i = 0; i < m.encoded_length.accuracy.size(); ++i)
    out.emplace_back("encoded_length " + std::to_string(m.encoded_length.steps[i]), m.encoded_length.accuracy[i]);
  for (size_t i = 0; i < m.matrix.cells.size(); ++i)
    out.emplace_back("matrix cell " + std::to_string(i), m.matrix.cells[i]);
  return out;
}

// Runs the evaluation with `predict` and checks that every non-empty counter
// holds within[k] == expected[k] * total (expected = 1: all, 0: none).
void expect_fractions(const config::Config& config, const EvalHooks& hooks, std::array<int, 3> expected) {
  const EvalResults r = run_evaluation(config, hooks);
  ASSERT_EQ(r.models.size(), 2u);
  for (const auto& m : r.models) {
    ASSERT_EQ(m.table.size(), 2u) << m.name;
    for (const auto& e : m.table) EXPECT_GT(e.accuracy.total, 0) << m.name << " seq_len " << e.seq_len;
    int64_t nonempty = 0;
    for (const auto& [what, c] : all_counters(m)) {
      if (c.total == 0) continue;
      ++nonempty;
      for (int k = 0; k < 3; ++k)
        EXPECT_EQ(c.within[k], expected[k] * c.total) << m.name << " " << what << " threshold " << kThresholds[k].name;
      const auto p = c.percent();
      for (int k = 0; k < 3; ++k) EXPECT_DOUBLE_EQ(p[k], 100.0 * expected[k]) << m.name << " " << what;
    }
    // The table (2) and at least some bins of each curve and of the matrix.
    EXPECT_GE(nonempty, 2 + 3) << m.name;
  }
}

TEST_F(EvalRunner, PerfectPredictorScoresHundredPercentEverywhere) {
  EvalHooks perfect;
  perfect.predictions = [](const torch::Tensor& predicted, const models::RelativePose& truth) {
    EXPECT_EQ(predicted.size(0), truth.translation.size(0));
    EXPECT_EQ(predicted.size(1), 12);
    return as_pose12(truth.translation, truth.rotation);
  };
  for (const std::string queries : {"alt", "observed"}) {
    SCOPED_TRACE("eval.queries=" + queries);
    expect_fractions(tiny({"eval.queries=" + queries}), perfect, {1, 1, 1});
  }
}

TEST_F(EvalRunner, ThresholdsApplyThroughTheWholeLoop) {
  // 1.5 m off, rotation exact: only 2 m / 90° holds.
  EvalHooks far;
  far.predictions = [](const torch::Tensor&, const models::RelativePose& truth) {
    auto t = truth.translation.clone();
    t.select(1, 0).add_(1.5);
    return as_pose12(t, truth.rotation);
  };
  expect_fractions(tiny(), far, {0, 0, 1});
  // 0.5 m off and 45° about the vertical axis, as a non-orthogonal 2x-scaled
  // matrix (the SVD projection must undo the scale): 1 m / 90° and 2 m / 90° hold.
  EvalHooks turned;
  turned.predictions = [](const torch::Tensor&, const models::RelativePose& truth) {
    const double c = std::cos(M_PI / 4), s = std::sin(M_PI / 4);
    const auto turn = torch::tensor({c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c}, torch::kFloat64).view({3, 3});
    auto t = truth.translation.clone();
    t.select(1, 2).add_(0.5);
    return as_pose12(t, 2.0 * torch::matmul(truth.rotation, turn));
  };
  expect_fractions(tiny(), turned, {0, 1, 1});
}

TEST_F(EvalRunner, MemoryStabilityOfStudentAndTeacher) {
  const EvalResults r = run_evaluation(tiny({"eval.episodes=3"}));
  ASSERT_EQ(r.models.size(), 2u);
  const auto& teacher = r.models[0].stability;
  const auto& student = r.models[1].stability;
  ASSERT_EQ(r.models[0].kind, ModelKind::kTeacher);
  // Student: every step 1..32 of the longest length, 3 episodes, the histogram.
  EXPECT_EQ(student.sampling, "every_step");
  EXPECT_EQ(student.episodes, 3);
  ASSERT_EQ(student.steps.size(), 32u);
  EXPECT_EQ(student.steps.front(), 1);
  EXPECT_EQ(student.steps.back(), 32);
  EXPECT_EQ(student.token_change_episodes, 3);
  int64_t tokens = 0;
  for (auto c : student.token_change_counts) tokens += c;
  EXPECT_EQ(tokens, 3 * 4);  // 4 slots
  // Teacher: N_t at the grid steps 4, 8, ..., 32 from prefixes t and t - 1.
  EXPECT_EQ(teacher.sampling, "prefixes");
  EXPECT_EQ(teacher.episodes, 3);
  EXPECT_EQ(teacher.steps, (std::vector<int64_t>{4, 8, 12, 16, 20, 24, 28, 32}));
  EXPECT_EQ(teacher.tokens, 4);
  EXPECT_TRUE(teacher.token_change_counts.empty());
  for (const auto* s : {&teacher, &student})
    for (double n : s->normalized_update_norm) EXPECT_TRUE(std::isfinite(n) && n > 0) << n;
}

}  // namespace
}  // namespace chimera::trainer
