// The learning-rate schedule and the optimizer groups, against hand-computed values.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "trainer/lr_schedule.h"
#include "trainer/optimizer.h"

namespace chimera::trainer {
namespace {

TEST(CosineSchedule, LinearWarmupThenCosineToTheFloor) {
  // lr 1.0, floor 0.0, 4 warm-up steps, 14 steps in all: cosine over steps 4..13.
  const CosineSchedule schedule(1.0, 0.0, 4, 14);
  EXPECT_DOUBLE_EQ(schedule.at(0), 0.25);
  EXPECT_DOUBLE_EQ(schedule.at(1), 0.5);
  EXPECT_DOUBLE_EQ(schedule.at(3), 1.0);
  EXPECT_DOUBLE_EQ(schedule.at(4), 1.0);                        // progress 0
  EXPECT_NEAR(schedule.at(8), 0.5 * (1 + std::cos(M_PI * 4 / 9.0)), 1e-12);  // progress 4/9
  EXPECT_NEAR(schedule.at(13), 0.0, 1e-12);                     // last step reaches the floor
  EXPECT_NEAR(schedule.at(100), 0.0, 1e-12);                    // and stays there
}

TEST(CosineSchedule, FloorIsMinLr) {
  const CosineSchedule schedule(1.5e-4, 1e-8, 0 + 1, 11);
  EXPECT_NEAR(schedule.at(10), 1e-8, 1e-20);
  EXPECT_NEAR(schedule.at(1), 1.5e-4, 1e-20);
}

TEST(CosineSchedule, RejectsWarmupNotShorterThanTraining) {
  EXPECT_THROW(CosineSchedule(1.0, 0.0, 10, 10), std::invalid_argument);
}

TEST(Optimizer, DecaysOnlyWeightMatricesWithPaperHyperparameters) {
  torch::nn::Sequential net(torch::nn::Linear(3, 4), torch::nn::LayerNorm(torch::nn::LayerNormOptions({4})));
  config::OptimConfig options;
  auto adamw = make_adamw(*net, options);
  ASSERT_EQ(adamw->param_groups().size(), 2u);
  const auto& decayed = static_cast<const torch::optim::AdamWOptions&>(adamw->param_groups()[0].options());
  const auto& plain = static_cast<const torch::optim::AdamWOptions&>(adamw->param_groups()[1].options());
  EXPECT_EQ(adamw->param_groups()[0].params().size(), 1u);  // the Linear weight
  EXPECT_EQ(adamw->param_groups()[1].params().size(), 3u);  // bias, norm weight, norm bias
  EXPECT_DOUBLE_EQ(decayed.weight_decay(), 0.05);
  EXPECT_DOUBLE_EQ(plain.weight_decay(), 0.0);
  EXPECT_DOUBLE_EQ(std::get<0>(decayed.betas()), 0.9);
  EXPECT_DOUBLE_EQ(std::get<1>(decayed.betas()), 0.99);
  EXPECT_DOUBLE_EQ(decayed.eps(), 1e-15);

  const CosineSchedule schedule(2.0, 0.0, 2, 10);
  schedule.apply(*adamw, 0);
  for (const auto& group : adamw->param_groups()) EXPECT_DOUBLE_EQ(group.options().get_lr(), 1.0);
}

}  // namespace
}  // namespace chimera::trainer
