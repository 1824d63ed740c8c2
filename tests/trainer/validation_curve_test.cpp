// ValidationCurve (trainer/eval/validation_curve.h): the plateau rule on hand-made curves, and the
// file as the curve's state — a resumed run drops the points after its checkpoint and decides as
// the uninterrupted run does.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "../checkpoints/checkpoint_fixtures.h"
#include "trainer/eval/validation_curve.h"

namespace chimera::trainer {
namespace {

ValidationPoint point(int64_t step, double rpe_loss, double acc_2m90 = 0) {
  ValidationPoint p;
  p.step = step;
  p.seq_len = 200;
  p.episodes = 4;
  p.queries = 40;
  p.accuracy = {acc_2m90 / 4, acc_2m90 / 2, acc_2m90};
  p.rpe_loss = rpe_loss;
  return p;
}

std::string read(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

TEST(ValidationCurve, StopsAfterPatienceValidationsWithoutAnImprovementLargerThanMinDelta) {
  const checkpoints::testing::TempDir dir("validation-plateau");
  ValidationCurve curve(dir.path / "validation.jsonl", "rpe_loss", /*patience=*/2, /*min_delta=*/0.05, 0);
  // 5.0 -> 4.0 -> 3.9: improvements (by 1.0 and 0.1 > 0.05); 3.95 and 3.86: not better than 3.9 - 0.05.
  const double losses[] = {5.0, 4.0, 3.9, 3.95, 3.86};
  const int64_t since[] = {0, 0, 0, 1, 2};
  for (int i = 0; i < 5; ++i) {
    curve.add(point(10 * (i + 1), losses[i]));
    EXPECT_EQ(curve.since_best(), since[i]) << "after point " << i;
    EXPECT_EQ(curve.plateaued(), i == 4) << "after point " << i;
  }
  EXPECT_EQ(curve.best()->step, 30);
}

TEST(ValidationCurve, AccuracyIsBetterWhenHigherAndPatienceZeroNeverStops) {
  const checkpoints::testing::TempDir dir("validation-accuracy");
  ValidationCurve by_accuracy(dir.path / "a.jsonl", "accuracy", 1, 0.0, 0);
  ValidationCurve never(dir.path / "b.jsonl", "accuracy", 0, 0.0, 0);
  for (auto* curve : {&by_accuracy, &never}) {
    curve->add(point(1, 9.0, 20.0));
    curve->add(point(2, 9.0, 30.0));  // better accuracy, same loss
  }
  EXPECT_EQ(by_accuracy.best()->step, 2);
  EXPECT_FALSE(by_accuracy.plateaued());
  by_accuracy.add(point(3, 1.0, 30.0));  // equal accuracy: no improvement, whatever the loss does
  never.add(point(3, 1.0, 30.0));
  EXPECT_TRUE(by_accuracy.plateaued());
  EXPECT_FALSE(never.plateaued());
  EXPECT_EQ(never.since_best(), 1);
}

TEST(ValidationCurve, AResumedCurveKeepsThePointsUpToItsStepAndDecidesAsTheUninterruptedOne) {
  const checkpoints::testing::TempDir dir("validation-resume");
  const auto path = dir.path / "validation.jsonl";
  {
    ValidationCurve curve(path, "rpe_loss", 2, 0.0, 0);
    for (int64_t step : {2, 4, 6}) curve.add(point(step, 10.0 - static_cast<double>(step)));
    curve.add(point(8, 5.0));  // written after the checkpoint at step 6: a crash follows
  }
  ValidationCurve resumed(path, "rpe_loss", 2, 0.0, /*resumed_step=*/6);
  ASSERT_EQ(resumed.points().size(), 3u);
  EXPECT_EQ(resumed.points().back().step, 6);
  EXPECT_EQ(resumed.best()->step, 6);
  EXPECT_EQ(read(path).find("\"step\":8"), std::string::npos) << "the later point stays in the file";
  // The same two points the uninterrupted run saw next end both at the same step.
  resumed.add(point(8, 5.0));
  EXPECT_FALSE(resumed.plateaued());
  resumed.add(point(10, 4.5));
  EXPECT_TRUE(resumed.plateaued());
  // A reopened curve reads every field back.
  ValidationCurve again(path, "rpe_loss", 2, 0.0, 100);
  ASSERT_EQ(again.points().size(), 5u);
  EXPECT_EQ(again.points()[4].queries, 40);
  EXPECT_DOUBLE_EQ(again.points()[4].rpe_loss, 4.5);
  EXPECT_TRUE(again.plateaued());
}

TEST(ValidationCurve, ALineThatIsNotAPointIsRefusedNamingFileAndLine) {
  const checkpoints::testing::TempDir dir("validation-bad");
  const auto path = dir.path / "validation.jsonl";
  { ValidationCurve(path, "rpe_loss", 0, 0.0, 0).add(point(1, 1.0)); }
  std::ofstream(path, std::ios::app) << "{\"step\": 2}\n";
  try {
    ValidationCurve curve(path, "rpe_loss", 0, 0.0, 10);
    FAIL() << "accepted a line without its fields";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path.string() + ":2:"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace chimera::trainer
