// run_evaluation (trainer/eval/eval_runner.h) end to end, in process, on the
// tiny config: simulated train/test splits, a teacher, a History Transformer and
// a Kinaema student trained for one step. EvalHooks::predictions replaces the models' outputs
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
#include <map>
#include <string>
#include <tuple>
#include <vector>

#include "checkpoints/durable_file.h"
#include "trainer/config/config.h"
#include "trainer/distill_stage.h"
#include "trainer/eval/eval_runner.h"
#include "trainer/eval/predictions_h5.h"
#include "trainer/eval/report_markdown.h"
#include "trainer/simulate_stage.h"
#include "trainer/teacher_stage.h"

namespace chimera::trainer {
namespace {
namespace fs = std::filesystem;  // paths only: see checkpoints/durable_file.h

fs::path g_dir;  // the suite's data and checkpoints
std::string history_dir() { return (g_dir / "history").string(); }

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
    ASSERT_EQ(run_teacher_training(tiny({"model.teacher.bottleneck=false", "train.out=" + history_dir()}), quiet), 0);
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

// Teacher, History Transformer and student, with every prediction saved.
config::Config three_models(const std::vector<std::string>& more = {}) {
  std::vector<std::string> overrides = {"eval.checkpoints=[" + (g_dir / "teacher").string() + "," + history_dir() +
                                            "," + (g_dir / "student").string() + "]",
                                        "eval.episodes=2", "eval.save_predictions=true"};
  overrides.insert(overrides.end(), more.begin(), more.end());
  return tiny(overrides);
}

TEST_F(EvalRunner, HistoryTransformerIsEvaluatedAsAHistoryModel) {
  const EvalResults r = run_evaluation(three_models());
  ASSERT_EQ(r.models.size(), 3u);
  const ModelResult& history = r.models[1];
  EXPECT_EQ(history.kind, ModelKind::kHistory);
  EXPECT_EQ(history.name, "History Transformer");
  const auto stored = config::load_config(std::string(CHIMERA_SOURCE_DIR) + "/configs/tiny.yaml");
  EXPECT_EQ(history.memory_values, 32 * stored.model.teacher.dim);  // every frame token at the longest length
  ASSERT_EQ(history.table.size(), 2u);
  for (const auto& e : history.table) EXPECT_GT(e.accuracy.total, 0) << "seq_len " << e.seq_len;
  EXPECT_EQ(history.table[0].accuracy.total, r.models[0].table[0].accuracy.total);  // the teacher's queries
  EXPECT_FALSE(history.matrix.cells.empty());
  EXPECT_TRUE(history.stability.steps.empty());  // no fixed-size memory to compare over time
  const std::string md = report_markdown(r, "figures");
  EXPECT_NE(md.find("| History Transformer *(not comparable)* | yes |"), std::string::npos) << md;
  EXPECT_NE(md.find("History Transformer: N_t and token change"), std::string::npos) << md;
}

TEST_F(EvalRunner, EveryModelAnswersFromItsPrefixOnly) {
  // Memory step m is in the grids of both lengths (16: 2, 4, .., 16; 32: 4, 8, .., 32) for
  // m = 4, 8, 12, 16. Evaluated at length 32 the non-causal models hold frames 17..32 too;
  // a model that let them in would answer those queries differently than at length 16.
  run_evaluation(three_models());
  const PredictionsTable t = read_predictions((g_dir / "eval" / "predictions.h5").string());
  ASSERT_EQ(t.model_names.size(), 3u);
  // Rows of one (model, episode, memory step) per length, in the order they were answered
  // (the same eligible queries, in the same order, at both lengths).
  using Key = std::tuple<int32_t, int64_t, int64_t>;
  std::map<Key, std::map<int64_t, std::vector<size_t>>> rows;
  for (size_t i = 0; i < t.rows(); ++i) rows[{t.model[i], t.episode[i], t.memory_step[i]}][t.seq_len[i]].push_back(i);
  std::vector<int64_t> compared(3, 0);
  for (const auto& [key, by_length] : rows) {
    if (by_length.size() != 2) continue;  // m in one grid only
    const auto& at_16 = by_length.at(16);
    const auto& at_32 = by_length.at(32);
    const auto model = static_cast<size_t>(std::get<0>(key));
    ASSERT_EQ(at_16.size(), at_32.size()) << t.model_names[model] << " memory step " << std::get<2>(key);
    for (size_t q = 0; q < at_16.size(); ++q) {
      const size_t i = at_16[q], j = at_32[q];
      ASSERT_EQ(t.query_step[i], t.query_step[j]);
      ASSERT_EQ(t.true_translation[3 * i], t.true_translation[3 * j]);  // the same query
      ++compared[model];
      for (int k = 0; k < 3; ++k)
        EXPECT_NEAR(t.pred_translation[3 * i + k], t.pred_translation[3 * j + k], 1e-4)
            << t.model_names[model] << " episode " << t.episode[i] << " memory step " << t.memory_step[i];
      for (int k = 0; k < 9; ++k)
        EXPECT_NEAR(t.pred_rotation[9 * i + k], t.pred_rotation[9 * j + k], 1e-4) << t.model_names[model];
    }
  }
  for (size_t m = 0; m < 3; ++m) EXPECT_GT(compared[m], 8) << t.model_names[m];
}

TEST_F(EvalRunner, RecordsTheDeviceAndRolloutPrecision) {
  const EvalResults r = run_evaluation(tiny({"train.device=cpu", "eval.episodes=1"}));
  EXPECT_EQ(r.settings.precision, "fp32");  // auto on the CPU: train.bf16 is a GPU setting
  EXPECT_EQ(r.settings.device.rfind("cpu (", 0), 0u) << r.settings.device;
  EXPECT_NE(report_markdown(r, "figures").find(" on " + r.settings.device + " (student rollout in fp32)"),
            std::string::npos);
  try {
    run_evaluation(tiny({"train.device=cpu", "eval.episodes=1", "eval.precision=bf16"}));
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("eval.precision=bf16"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("CPU"), std::string::npos) << e.what();
  }
}

// On GPU, eval.precision=fp32 keeps the student rollout in fp32; bf16 (what auto picks with
// train.bf16) rolls it out on a bf16 copy: same queries, answers within bf16's error.
TEST_F(EvalRunner, Bf16RolloutAnswersLikeTheFp32One_CUDA) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  const std::string student = "eval.checkpoints=[" + (g_dir / "student").string() + "]";
  auto answers = [&](const std::string& precision) {
    const auto out = g_dir / ("eval-" + precision);
    const EvalResults r = run_evaluation(tiny({student, "eval.episodes=2", "eval.save_predictions=true",
                                               "eval.precision=" + precision, "eval.out=" + out.string()}));
    EXPECT_EQ(r.settings.precision, precision);
    EXPECT_EQ(r.settings.device.rfind("cpu", 0), std::string::npos) << r.settings.device;
    return read_predictions((out / "predictions.h5").string());
  };
  const PredictionsTable fp32 = answers("fp32");
  const PredictionsTable bf16 = answers("bf16");
  ASSERT_EQ(fp32.rows(), bf16.rows());
  ASSERT_GT(fp32.rows(), 0u);
  double worst = 0;
  for (size_t i = 0; i < fp32.rows(); ++i) {
    ASSERT_EQ(fp32.query_step[i], bf16.query_step[i]);
    for (int k = 0; k < 3; ++k)
      worst = std::max(worst, static_cast<double>(std::abs(fp32.pred_translation[3 * i + k] - bf16.pred_translation[3 * i + k])));
  }
  EXPECT_LT(worst, 0.05) << "largest translation difference, metres";
}

}  // namespace
}  // namespace chimera::trainer
