// Per-sample training randomness (trainer/sample_rng.h): drawn from (seed, step, episode) only.
#include <gtest/gtest.h>

#include <torch/torch.h>

#include <cmath>

#include "trainer/sample_rng.h"

namespace chimera::trainer {
namespace {

TEST(PerSampleLogUniform, FactorsLieInTheRangeAndSpreadOverBothSides) {
  std::vector<int64_t> episodes(400);
  for (int64_t i = 0; i < 400; ++i) episodes[i] = i;
  const auto factors = per_sample_log_uniform(episodes, 3.0, /*seed=*/7, /*step=*/2);
  ASSERT_EQ(factors.sizes(), torch::IntArrayRef({400}));
  EXPECT_GE(factors.min().item<float>(), 1.0f / 3.0f);
  EXPECT_LE(factors.max().item<float>(), 3.0f);
  // log-uniform: the logs are uniform on [-ln 3, ln 3], mean 0 and a quarter of them beyond ±ln(3)/2
  const auto logs = factors.log();
  EXPECT_NEAR(logs.mean().item<double>(), 0.0, 0.1);
  EXPECT_NEAR((logs.abs() > std::log(3.0) / 2).to(torch::kFloat64).mean().item<double>(), 0.5, 0.08);
}

TEST(PerSampleLogUniform, EachSampleDependsOnItsEpisodeNotOnItsPlaceInTheBatch) {
  const auto whole = per_sample_log_uniform({5, 9, 12}, 2.0, 1, 4);
  const auto split = per_sample_log_uniform({12, 9}, 2.0, 1, 4);
  EXPECT_FLOAT_EQ(whole[2].item<float>(), split[0].item<float>());
  EXPECT_FLOAT_EQ(whole[1].item<float>(), split[1].item<float>());
  EXPECT_NE(whole[1].item<float>(), per_sample_log_uniform({9}, 2.0, 1, 5)[0].item<float>());  // another step
  EXPECT_TRUE(per_sample_log_uniform({1, 2}, 1.0, 1, 4).eq(1).all().item<bool>());             // 1 = off
}

}  // namespace
}  // namespace chimera::trainer
