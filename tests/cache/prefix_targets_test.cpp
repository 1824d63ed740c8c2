// The builder's teacher computation (frames encoded once, prefixes batched with
// key-padding masks) equals a fresh teacher forward over each prefix alone, and
// the live distiller's targets; the batching does not change a target.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/pose.h"
#include "trainer/cache/prefix_targets.h"
#include "trainer/config/config.h"
#include "trainer/model_factory.h"
#include "data/segment_plan.h"
#include "trainer/teacher_targets.h"

namespace chimera::trainer::cache {
namespace {

struct Episode {
  torch::Tensor images, odometry;
};

Episode random_episode(int64_t T, int64_t S, uint64_t seed) {
  torch::manual_seed(seed);
  Episode e;
  e.images = torch::randn({T, 3, S, S});
  e.odometry = torch::cat({torch::randn({T, 3}) * 0.1, torch::nn::functional::normalize(
                                                            torch::randn({T, 4}), torch::nn::functional::NormalizeFuncOptions().dim(1))},
                          1);
  e.odometry[0] = models::identity_pose({}, torch::kFloat32);
  return e;
}

class PrefixTargets : public ::testing::Test {
 protected:
  void SetUp() override {
    config_ = config::load_config(std::string(CHIMERA_SOURCE_DIR) + "/configs/tiny.yaml");
    torch::manual_seed(0);
    teacher_ = make_teacher(config_, false);
    teacher_->eval();
  }
  config::Config config_;
  models::TeacherModel teacher_{nullptr};
};

TEST_F(PrefixTargets, EachTargetEqualsAFreshForwardOverItsPrefix) {
  torch::NoGradGuard no_grad;
  const data::SegmentPlan plan(config_.distill.min_len, config_.distill.max_len, config_.distill.segments,
                         config_.cache.stride);
  const auto ends = plan.ends_for_length(40);
  ASSERT_EQ(ends, (std::vector<int64_t>{2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24}));
  const auto ep = random_episode(40, config_.data.image_size, 1);
  const auto cached = episode_prefix_targets(teacher_, ep.images, ep.odometry, ends, 3, torch::kCPU, false);
  ASSERT_EQ(cached.sizes(), (std::vector<int64_t>{12, config_.model.teacher.tokens, config_.model.teacher.dim}));
  for (size_t k = 0; k < ends.size(); ++k) {
    const int64_t e = ends[k];
    const auto obs = teacher_->encode_frames(ep.images.narrow(0, 0, e).unsqueeze(0), ep.odometry.narrow(0, 0, e).unsqueeze(0));
    const auto fresh = teacher_->bottleneck(obs)[0];
    EXPECT_TRUE(torch::allclose(cached[k], fresh, 1e-5, 1e-5))
        << "end " << e << ": max diff " << (cached[k] - fresh).abs().max().item<double>();
  }
  // prefix_batch only groups the work: 1 and 8 prefixes per forward give the same targets.
  const auto one = episode_prefix_targets(teacher_, ep.images, ep.odometry, ends, 1, torch::kCPU, false);
  const auto all = episode_prefix_targets(teacher_, ep.images, ep.odometry, ends, 8, torch::kCPU, false);
  EXPECT_TRUE(torch::allclose(one, all, 1e-5, 1e-5));
  EXPECT_TRUE(torch::allclose(one, cached, 1e-5, 1e-5));
}

TEST_F(PrefixTargets, EqualTheLiveDistillersTargets) {
  torch::NoGradGuard no_grad;
  const std::vector<int64_t> draw = {6, 12, 18, 24};
  const auto a = random_episode(24, config_.data.image_size, 2), b = random_episode(24, config_.data.image_size, 3);
  const auto obs = teacher_->encode_frames(torch::stack({a.images, b.images}), torch::stack({a.odometry, b.odometry}));
  const auto live = bottleneck_at_ends(teacher_, obs, draw);  // (N, B, S, E)
  const auto cached_a = episode_prefix_targets(teacher_, a.images, a.odometry, draw, 8, torch::kCPU, false);
  const auto cached_b = episode_prefix_targets(teacher_, b.images, b.odometry, draw, 8, torch::kCPU, false);
  EXPECT_TRUE(torch::allclose(live.select(1, 0), cached_a, 1e-5, 1e-5));
  EXPECT_TRUE(torch::allclose(live.select(1, 1), cached_b, 1e-5, 1e-5));
}

}  // namespace
}  // namespace chimera::trainer::cache
