// Mem-RPE accuracy thresholds against hand-made predictions.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "trainer/eval/accuracy.h"

namespace chimera::trainer {
namespace {

// A prediction `metres` off along x and rotated `degrees` about y, relative to
// a ground truth at the origin with identity rotation; `scale` multiplies the
// predicted rotation (a raw decoder output need not be a rotation).
torch::Tensor prediction(double metres, double degrees, double scale = 1.0) {
  const double a = degrees * M_PI / 180.0;
  const double c = std::cos(a) * scale, s = std::sin(a) * scale;
  return torch::tensor({metres, 0.0, 0.0, c, 0.0, s, 0.0, scale, 0.0, -s, 0.0, c}, torch::kFloat64).view({1, 12});
}

PoseErrors errors_of(const torch::Tensor& pred) {
  return pose_errors(pred, torch::zeros({pred.size(0), 3}, torch::kFloat64),
                     torch::eye(3, torch::kFloat64).expand({pred.size(0), 3, 3}));
}

TEST(Accuracy, PoseErrorsAreMetresAndDegrees) {
  const auto errors = errors_of(prediction(0.9, 9.0));
  EXPECT_NEAR(errors.translation_m.item<double>(), 0.9, 1e-12);
  EXPECT_NEAR(errors.rotation_deg.item<double>(), 9.0, 1e-9);
}

TEST(Accuracy, ThresholdsMatchThePaper) {
  EXPECT_EQ(count_within(errors_of(prediction(0.9, 9.0))), (std::array<int64_t, 3>{1, 1, 1}));
  EXPECT_EQ(count_within(errors_of(prediction(1.1, 9.0))), (std::array<int64_t, 3>{0, 0, 1}));
  EXPECT_EQ(count_within(errors_of(prediction(0.5, 45.0))), (std::array<int64_t, 3>{0, 1, 1}));
  EXPECT_EQ(count_within(errors_of(prediction(1.5, 120.0))), (std::array<int64_t, 3>{0, 0, 0}));
  EXPECT_EQ(count_within(errors_of(prediction(2.5, 1.0))), (std::array<int64_t, 3>{0, 0, 0}));
}

TEST(Accuracy, RotationIsProjectedOntoSO3BeforeTheAngle) {
  // A rotation of 9 degrees scaled by 3 is not a rotation; its SVD projection
  // is the 9-degree rotation, so it still counts for every threshold.
  const auto errors = errors_of(prediction(0.1, 9.0, 3.0));
  EXPECT_NEAR(errors.rotation_deg.item<double>(), 9.0, 1e-9);
  EXPECT_EQ(count_within(errors), (std::array<int64_t, 3>{1, 1, 1}));
}

TEST(Accuracy, CounterAccumulatesPercentages) {
  AccuracyCounter counter;
  counter.add(errors_of(torch::cat({prediction(0.9, 9.0), prediction(1.1, 9.0)})));
  counter.add(errors_of(torch::cat({prediction(0.2, 50.0), prediction(3.0, 0.0)})));
  EXPECT_EQ(counter.total, 4);
  const auto percent = counter.percent();
  EXPECT_DOUBLE_EQ(percent[0], 25.0);
  EXPECT_DOUBLE_EQ(percent[1], 50.0);
  EXPECT_DOUBLE_EQ(percent[2], 75.0);
}

}  // namespace
}  // namespace chimera::trainer
