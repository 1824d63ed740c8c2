// LBHT / History Transformer: prefix masking, (non-)causality, batched prefixes, MIM head.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "models/losses.h"
#include "models/model_stats.h"
#include "models/pose.h"
#include "models/teacher_model.h"
#include "models/timestep_embedding.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

using testing::tiny_teacher_options;
using testing::tiny_transformer_options;

torch::Tensor perturb_frame(const torch::Tensor& obs, int64_t t) {
  auto out = obs.clone();
  out.select(1, t).add_(torch::randn_like(out.select(1, t)));
  return out;
}

TEST(TimestepEmbedding, HandValues) {
  auto e = sinusoidal_embedding(torch::tensor({0.0, 1.0, 1000.0}), 4, 10000.0);
  ASSERT_EQ(e.sizes(), (std::vector<int64_t>{3, 4}));
  // dim 4: frequencies 1 and 1/100.
  EXPECT_NEAR(e[0][0].item<float>(), 0.0, 1e-6);
  EXPECT_NEAR(e[0][2].item<float>(), 1.0, 1e-6);
  EXPECT_NEAR(e[1][0].item<float>(), std::sin(1.0), 1e-6);
  EXPECT_NEAR(e[1][1].item<float>(), std::sin(0.01), 1e-6);
  EXPECT_NEAR(e[1][3].item<float>(), std::cos(0.01), 1e-6);
  EXPECT_NEAR(e[2][1].item<float>(), std::sin(10.0), 1e-5);  // past any training length
}

class HistoryTransformerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::manual_seed(0);
    obs = torch::randn({2, 6, 20});
  }
  torch::Tensor obs;
};

TEST_F(HistoryTransformerTest, Shapes) {
  HistoryTransformer lbht(tiny_transformer_options(true));
  auto out = lbht->forward(obs, torch::tensor({6, 3}));
  EXPECT_EQ(out.frames.sizes(), (std::vector<int64_t>{2, 6, 32}));
  EXPECT_EQ(out.bottleneck.sizes(), (std::vector<int64_t>{2, 4, 32}));
  EXPECT_TRUE(out.frame_valid[1].equal(torch::tensor({1, 1, 1, 0, 0, 0}, torch::kBool)));
  EXPECT_FALSE(lbht->memory(obs).valid.defined());
  HistoryTransformer ht(tiny_transformer_options(false));
  auto mem = ht->memory(obs, torch::tensor({6, 3}));
  EXPECT_EQ(mem.tokens.sizes(), (std::vector<int64_t>{2, 6, 32}));
  EXPECT_TRUE(mem.valid.defined());
  EXPECT_THROW(ht->bottleneck(obs), c10::Error);
}

TEST_F(HistoryTransformerTest, BottleneckAtTIgnoresFramesAfterT) {
  HistoryTransformer lbht(tiny_transformer_options(true));
  auto lengths = torch::tensor({4, 2});
  auto b = lbht->bottleneck(obs, lengths);
  // Perturbing frame t+1 (index 4 for sample 0, 2 for sample 1) leaves B̃_t unchanged.
  auto b0 = lbht->bottleneck(perturb_frame(obs, 4), lengths);
  auto b1 = lbht->bottleneck(perturb_frame(obs, 2), lengths);
  EXPECT_TRUE(torch::allclose(b0[0], b[0], 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(b1[1], b[1], 1e-5, 1e-6));
  EXPECT_FALSE(torch::allclose(b1[0], b[0], 1e-4, 1e-4));  // frame 3 is inside sample 0's prefix
  // A padded prefix equals the same prefix run alone (batched prefixes of different lengths).
  EXPECT_TRUE(torch::allclose(lbht->bottleneck(obs.narrow(0, 0, 1).narrow(1, 0, 4)), b.narrow(0, 0, 1), 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(lbht->bottleneck(obs.narrow(0, 1, 1).narrow(1, 0, 2)), b.narrow(0, 1, 1), 1e-5, 1e-6));
}

TEST_F(HistoryTransformerTest, ManyPrefixesOfOneEpisodeInOneCall) {
  HistoryTransformer lbht(tiny_transformer_options(true));
  auto episode = obs.narrow(0, 0, 1);
  auto all = lbht->bottleneck(episode.expand({3, 6, 20}), torch::tensor({2, 4, 6}));
  for (int64_t i = 0; i < 3; ++i) {
    auto alone = lbht->bottleneck(episode.narrow(1, 0, 2 * (i + 1)));
    EXPECT_TRUE(torch::allclose(all.narrow(0, i, 1), alone, 1e-5, 1e-6)) << i;
  }
}

TEST_F(HistoryTransformerTest, NonCausalWithinThePrefix) {
  // Perturbing the last observed frame changes the contextualised token of frame 1.
  HistoryTransformer lbht(tiny_transformer_options(true, /*causal=*/false));
  auto a = lbht->forward(obs).frames, b = lbht->forward(perturb_frame(obs, 5)).frames;
  EXPECT_FALSE(torch::allclose(a.select(1, 0), b.select(1, 0), 1e-4, 1e-4));
  HistoryTransformer ht(tiny_transformer_options(false, false));
  EXPECT_FALSE(torch::allclose(ht->forward(obs).frames.select(1, 0),
                               ht->forward(perturb_frame(obs, 5)).frames.select(1, 0), 1e-4, 1e-4));
}

TEST_F(HistoryTransformerTest, CausalFlagDoesTheOpposite) {
  for (bool bottleneck : {true, false}) {
    HistoryTransformer causal(tiny_transformer_options(bottleneck, /*causal=*/true));
    auto a = causal->forward(obs, torch::tensor({6, 5}));
    auto b = causal->forward(perturb_frame(obs, 2), torch::tensor({6, 5}));
    // Frames 0 and 1 do not see frame 2; frames 2.. do.
    EXPECT_TRUE(torch::allclose(a.frames.narrow(1, 0, 2), b.frames.narrow(1, 0, 2), 1e-5, 1e-6)) << bottleneck;
    EXPECT_FALSE(torch::allclose(a.frames.narrow(1, 3, 1), b.frames.narrow(1, 3, 1), 1e-4, 1e-4)) << bottleneck;
    if (bottleneck) {
      EXPECT_FALSE(torch::allclose(a.bottleneck, b.bottleneck, 1e-4, 1e-4));  // B̃ sees all frames
    }
  }
}

TEST_F(HistoryTransformerTest, HistoryTransformerDecoderIgnoresPaddedFrames) {
  torch::manual_seed(1);
  TeacherModel t(tiny_teacher_options(/*bottleneck=*/false));
  auto goals = torch::randn({2, 2, 3, 28, 28});
  auto lengths = torch::tensor({6, 3});
  auto pose = t->decode(t->memory(obs, lengths), goals);
  ASSERT_EQ(pose.sizes(), (std::vector<int64_t>{2, 2, 12}));
  auto pose2 = t->decode(t->memory(perturb_frame(obs, 4), lengths), goals);
  EXPECT_TRUE(torch::allclose(pose[1], pose2[1], 1e-5, 1e-6));
  EXPECT_FALSE(torch::allclose(pose[0], pose2[0], 1e-5, 1e-5));
}

TEST_F(HistoryTransformerTest, TimestepIndexAbsoluteOrAge) {
  auto o = tiny_transformer_options(true);
  HistoryTransformer absolute(o);
  EXPECT_TRUE(absolute->timestep_index(2, 4, torch::tensor({4, 2}), 1, torch::kCPU)
                  .equal(torch::tensor({{1, 2, 3, 4}}, torch::kLong)));
  o.timestep_age = true;
  HistoryTransformer age(o);
  // The newest observed frame is 0; padded frames after it are clamped to 0 (and key-masked).
  EXPECT_TRUE(age->timestep_index(2, 4, torch::tensor({4, 2}), 1, torch::kCPU)
                  .equal(torch::tensor({{3, 2, 1, 0}, {1, 0, 0, 0}}, torch::kLong)));
  EXPECT_TRUE(age->timestep_index(1, 3, {}, 1, torch::kCPU).equal(torch::tensor({{2, 1, 0}}, torch::kLong)));
}

TEST_F(HistoryTransformerTest, AgeIndexKeepsPrefixesIndependentOfPadding) {
  // What the cache builder and eval rely on: B̃ of a prefix padded to T equals the prefix alone,
  // also when every index depends on the prefix's own length.
  auto o = tiny_transformer_options(true);
  o.timestep_age = true;
  torch::manual_seed(5);
  HistoryTransformer lbht(o);
  auto episode = obs.narrow(0, 0, 1);
  auto all = lbht->bottleneck(episode.expand({3, 6, 20}), torch::tensor({2, 4, 6}));
  for (int64_t i = 0; i < 3; ++i) {
    auto alone = lbht->bottleneck(episode.narrow(1, 0, 2 * (i + 1)));
    EXPECT_TRUE(torch::allclose(all.narrow(0, i, 1), alone, 1e-5, 1e-6)) << i;
  }
  // The same weights with absolute indices: a one-frame prefix is index 1 there, age 0 here.
  torch::manual_seed(5);
  HistoryTransformer absolute(tiny_transformer_options(true));
  auto one = obs.narrow(0, 0, 1).narrow(1, 0, 1);
  EXPECT_FALSE(torch::allclose(absolute->bottleneck(one), lbht->bottleneck(one), 1e-4, 1e-4));
  EXPECT_TRUE(torch::allclose(absolute->forward(one, {}, /*first_step=*/0).bottleneck, lbht->bottleneck(one), 1e-6,
                              1e-7));
}

TEST_F(HistoryTransformerTest, StepOffsetsShiftTheIndicesPerSample) {
  HistoryTransformer lbht(tiny_transformer_options(true));
  auto lengths = torch::tensor({6, 6});
  auto plain = lbht->forward(obs, lengths).bottleneck;
  // Zero offsets are the plain indices; an offset of k on sample 1 equals first_step = 1 + k.
  EXPECT_TRUE(torch::allclose(lbht->forward(obs, lengths, 1, torch::tensor({0, 0})).bottleneck, plain, 1e-6, 1e-7));
  auto shifted = lbht->forward(obs, lengths, 1, torch::tensor({0, 7})).bottleneck;
  EXPECT_TRUE(torch::allclose(shifted[0], plain[0], 1e-6, 1e-7));
  EXPECT_TRUE(torch::allclose(shifted[1], lbht->forward(obs, lengths, 8).bottleneck[1], 1e-5, 1e-6));
  EXPECT_FALSE(torch::allclose(shifted[1], plain[1], 1e-4, 1e-4));
  EXPECT_THROW(lbht->forward(obs, lengths, 1, torch::tensor({1, 2, 3})), c10::Error);
}

TEST(ObservationEncoder, NormalisedOdometryReadsOneTrainingActionAsUnitInputs) {
  auto o = testing::tiny_obs_options();
  o.odom_scale_m = 0.1;
  o.odom_scale_deg = 5.0;
  ObservationEncoder enc(o);
  const double h5 = 2.5 * M_PI / 180.0, h10 = 5.0 * M_PI / 180.0;
  auto u = torch::tensor({{0.0, 0.0, -0.1, 1.0, 0.0, 0.0, 0.0},                          // forward 10 cm
                          {0.0, 0.0, 0.0, std::cos(h5), 0.0, std::sin(h5), 0.0},         // left 5 deg
                          {0.0, 0.0, -0.25, std::cos(h10), 0.0, -std::sin(h10), 0.0}},   // test shift
                         torch::kFloat32);
  auto n = enc->normalize_odometry(u);
  EXPECT_TRUE(torch::allclose(n[0], torch::tensor({0.f, 0.f, -1.f, 0.f, 0.f, 0.f, 0.f}), 1e-5, 1e-6)) << n[0];
  EXPECT_TRUE(torch::allclose(n[1], torch::tensor({0.f, 0.f, 0.f, 1.f, 0.f, 1.f, 0.f}), 1e-4, 1e-5)) << n[1];
  // 25 cm is 2.5 units; a 10 deg turn is sin(5)/sin(2.5) ~ 2 and (1 - cos 5)/(1 - cos 2.5) ~ 4.
  EXPECT_NEAR(n[2][2].item<float>(), -2.5, 1e-5);
  EXPECT_NEAR(n[2][5].item<float>(), -std::sin(h10) / std::sin(h5), 1e-4);
  EXPECT_NEAR(n[2][3].item<float>(), (1 - std::cos(h10)) / (1 - std::cos(h5)), 1e-3);
  ObservationEncoder raw(testing::tiny_obs_options());  // odom_scale_m = 0: u_t as it is
  EXPECT_TRUE(raw->normalize_odometry(u).equal(u));
}

TEST(ObservationEncoder, LinearOdometryEmbeddingScalesWithTheStep) {
  // odom_embed = linear: e(u) = W n(u) + b, so a 25 cm step is 2.5 times a 10 cm step's
  // displacement from the no-motion embedding (the MLP has no such guarantee).
  auto o = testing::tiny_obs_options();
  o.odom_scale_m = 0.1;
  o.odom_linear = true;
  torch::manual_seed(3);
  ObservationEncoder enc(o);
  EXPECT_TRUE(enc->odom_proj_);
  EXPECT_FALSE(enc->odom_mlp_);
  auto images = torch::randn({3, 3, 28, 28});
  auto u = torch::tensor({{0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0},
                          {0.0, 0.0, -0.1, 1.0, 0.0, 0.0, 0.0},
                          {0.0, 0.0, -0.25, 1.0, 0.0, 0.0, 0.0}}, torch::kFloat32);
  auto odom = enc->forward(images, u).narrow(1, o.out_dim() - o.odom_dim, o.odom_dim);  // (3, odom_dim)
  EXPECT_TRUE(torch::allclose(odom[2] - odom[0], 2.5 * (odom[1] - odom[0]), 1e-4, 1e-5));
  EXPECT_GT((odom[1] - odom[0]).abs().max().item<float>(), 1e-3);
}

TEST(TeacherModel, TinyEndToEndWithMim) {
  torch::manual_seed(2);
  TeacherModel t(tiny_teacher_options());
  auto images = torch::randn({2, 5, 3, 28, 28}), odom = torch::randn({2, 5, 7});
  auto obs = t->encode_frames(images, odom);
  ASSERT_EQ(obs.sizes(), (std::vector<int64_t>{2, 5, 20}));
  auto mem = t->memory(obs, torch::tensor({5, 4}));
  EXPECT_EQ(mem.tokens.sizes(), (std::vector<int64_t>{2, 4, 32}));
  EXPECT_TRUE(torch::allclose(mem.tokens, t->bottleneck(obs, torch::tensor({5, 4}))));
  auto goals = torch::randn({2, 3, 3, 28, 28});
  auto pose = t->decode(mem, goals);
  ASSERT_EQ(pose.sizes(), (std::vector<int64_t>{2, 3, 12}));
  auto mask = t->mim_mask(goals);
  ASSERT_EQ(mask.sizes(), (std::vector<int64_t>{2, 3, 4}));
  EXPECT_EQ(mask.sum().item<int64_t>(), 2 * 3 * 3);  // round(0.75 * 4) = 3 per image
  auto pred = t->mim(mem, goals, mask);
  ASSERT_EQ(pred.sizes(), (std::vector<int64_t>{2, 3, 4, 14 * 14 * 3}));
  auto loss = rpe_loss(pose, torch::zeros_like(pose)) + mim_loss(pred, goals, mask, 14);
  loss.backward();
  for (const auto& p : t->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
  }
}

TEST(MimHead, MaskedPatchesCarryNoPixelInformation) {
  // The MIM prediction of a masked patch cannot depend on that patch's pixels.
  torch::manual_seed(3);
  TeacherModel t(tiny_teacher_options());
  MemoryTokens mem{torch::randn({1, 4, 32}), {}};
  auto goals = torch::randn({1, 1, 3, 28, 28});
  auto mask = torch::tensor({0, 1, 1, 1}, torch::kBool).view({1, 1, 4});
  auto changed = goals.clone();
  changed.narrow(3, 14, 14).add_(1.0);  // bottom row of patches (2, 3): masked
  EXPECT_TRUE(torch::allclose(t->mim(mem, goals, mask), t->mim(mem, changed, mask), 1e-5, 1e-6));
  auto visible = goals.clone();
  visible.narrow(3, 0, 14).narrow(4, 0, 14).add_(1.0);  // patch 0: visible
  EXPECT_FALSE(torch::allclose(t->mim(mem, goals, mask), t->mim(mem, visible, mask), 1e-4, 1e-4));
}

TEST(MimHead, RandomPatchMaskCounts) {
  torch::manual_seed(4);
  auto m = random_patch_mask(50, 64, 0.75);
  ASSERT_EQ(m.sizes(), (std::vector<int64_t>{50, 64}));
  EXPECT_TRUE(m.sum(1).eq(48).all().item<bool>());
  EXPECT_FALSE(m[0].equal(m[1]));  // random per row
  EXPECT_TRUE(random_patch_mask(3, 4, 0.1).sum(1).eq(1).all().item<bool>());  // at least one
}

}  // namespace
}  // namespace chimera::models

namespace chimera::models {
namespace {

// An agent's poses along a path with turns (yaw about +y, forward = -z), the odometry between them.
torch::Tensor path_poses(int64_t steps, double step_m, double turn_deg) {
  std::vector<torch::Tensor> poses;
  double x = 0.3, z = -1.2, yaw = 0.4;
  for (int64_t t = 0; t < steps; ++t) {
    const auto q = yaw_to_quat(torch::tensor(yaw, torch::kFloat64));
    poses.push_back(torch::cat({torch::tensor({x, 0.0, z}, torch::kFloat64), q}));
    if (t % 3 == 2) {
      yaw += turn_deg * M_PI / 180;
    } else {
      x -= std::sin(yaw) * step_m;
      z -= std::cos(yaw) * step_m;
    }
  }
  return torch::stack(poses).to(torch::kFloat32).unsqueeze(0);  // (1, T, 7)
}

TEST(PosesRelativeToNewest, EachFramesPoseInTheNewestFrameOfItsPrefix) {
  const auto poses = path_poses(7, 0.25, 10);
  const auto all = poses_relative_to_newest(poses);  // newest = frame 6
  EXPECT_TRUE(torch::allclose(all[0][6], identity_pose({}, torch::kFloat32), 1e-5, 1e-6));
  for (int64_t t = 0; t < 7; ++t)
    EXPECT_TRUE(torch::allclose(all[0][t], pose_relative(poses[0][6], poses[0][t]), 1e-5, 1e-6)) << t;
  // Hand-checked: the agent turned 10° left between frames 5 and 6 (same place), and frame 4 is
  // one 0.25 m step behind frame 5: in frame 6, at (-0.25 sin 10°, 0, +0.25 cos 10°) (+z = behind).
  EXPECT_TRUE(torch::allclose(all[0][5].narrow(0, 0, 3), torch::zeros({3}), 1e-5, 1e-5));
  EXPECT_TRUE(torch::allclose(all[0][5].narrow(0, 3, 4), yaw_to_quat(torch::tensor(-10 * M_PI / 180)).to(torch::kFloat32),
                              1e-5, 1e-5));
  EXPECT_NEAR(all[0][4][0].item<float>(), -0.25 * std::sin(10 * M_PI / 180), 1e-5);
  EXPECT_NEAR(all[0][4][2].item<float>(), 0.25 * std::cos(10 * M_PI / 180), 1e-5);
  // With lengths, each sample's own newest frame.
  const auto two = poses_relative_to_newest(poses.expand({2, 7, 7}), torch::tensor({7, 3}));
  EXPECT_TRUE(torch::allclose(two[1][2], identity_pose({}, torch::kFloat32), 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(two[1][0], pose_relative(poses[0][2], poses[0][0]), 1e-5, 1e-6));
}

TEST(TeacherModel, PoseEmbeddingReadsTheOdometryIntegratedAndOnlyRelativePoses) {
  auto o = tiny_teacher_options();
  o.transformer.pose_embedding = true;
  o.transformer.timestep_age = true;
  o.transformer.obs_dim = o.obs.out_dim() + kFramePoseChannels;
  torch::manual_seed(3);
  TeacherModel t(o);
  const auto poses = path_poses(6, 0.1, 5);
  const auto odometry = odometry_from_poses(poses.to(torch::kFloat64)).to(torch::kFloat32);
  const auto images = torch::randn({1, 6, 3, 28, 28});
  const auto obs = t->encode_frames(images, odometry);
  ASSERT_EQ(obs.sizes(), (std::vector<int64_t>{1, 6, o.transformer.obs_dim}));
  // The last 7 channels: each frame's pose in the first frame, integrated from u_t.
  const auto integrated = obs.narrow(2, o.obs.out_dim(), kFramePoseChannels);
  for (int64_t s = 0; s < 6; ++s)
    EXPECT_TRUE(torch::allclose(integrated[0][s], pose_relative(poses[0][0], poses[0][s]), 1e-4, 1e-5)) << s;
  // Only relative poses enter: the same frames with every pose moved by one rigid transform
  // (another start) give the same B̃; a prefix padded to T equals the prefix alone.
  const auto shift = torch::cat({torch::tensor({2.0f, 0.0f, -3.0f}), yaw_to_quat(torch::tensor(1.1f))});
  auto moved = obs.clone();
  moved.narrow(2, o.obs.out_dim(), kFramePoseChannels).copy_(pose_compose(shift.expand({1, 6, 7}), integrated));
  torch::NoGradGuard no_grad;
  const auto b = t->bottleneck(obs);
  EXPECT_TRUE(torch::allclose(t->bottleneck(moved), b, 1e-4, 1e-5));
  const auto padded = t->bottleneck(obs.expand({2, 6, obs.size(2)}), torch::tensor({6, 4}));
  EXPECT_TRUE(torch::allclose(padded[0], b[0], 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(padded[1], t->bottleneck(obs.narrow(1, 0, 4))[0], 1e-5, 1e-6));
  // ...and the poses matter: another path, the same images, another B̃.
  auto other = obs.clone();
  other.narrow(2, o.obs.out_dim(), kFramePoseChannels)
      .copy_(integrate_odometry(identity_pose({1}, torch::kFloat32),
                                odometry_from_poses(path_poses(6, 0.25, 10).to(torch::kFloat64)).to(torch::kFloat32)));
  EXPECT_FALSE(torch::allclose(t->bottleneck(other), b, 1e-3, 1e-3));
}

}  // namespace
}  // namespace chimera::models
