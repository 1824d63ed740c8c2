// L_RPE, L_dist and the MIM loss on hand-checked numbers.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/losses.h"

namespace chimera::models {
namespace {

TEST(Losses, PackPose12IsTranslationThenRowMajorRotation) {
  auto t = torch::tensor({1.0, 2.0, 3.0});
  auto R = torch::arange(9, torch::kFloat).view({3, 3});
  auto p = pack_pose12(t, R);
  EXPECT_TRUE(p.equal(torch::tensor({1.f, 2.f, 3.f, 0.f, 1.f, 2.f, 3.f, 4.f, 5.f, 6.f, 7.f, 8.f})));
}

TEST(Losses, RpeIsSumOf12AbsDifferencesMeanOverQueries) {
  auto target = torch::zeros({2, 2, 12});
  auto pred = torch::zeros({2, 2, 12});
  pred[0][0][0] = 1.0;   // |t| error 1
  pred[0][1][5] = -2.0;  // |R| error 2
  pred[1][0].fill_(0.5);  // 12 * 0.5 = 6
  // per query: 1, 2, 6, 0 -> mean 2.25
  EXPECT_NEAR(rpe_loss(pred, target).item<float>(), 2.25, 1e-6);
  // Only valid queries count.
  auto valid = torch::tensor({1, 1, 1, 0}, torch::kBool).view({2, 2});
  EXPECT_NEAR(rpe_loss(pred, target, valid).item<float>(), 3.0, 1e-6);
  EXPECT_NEAR(rpe_loss(pred, target, torch::zeros({2, 2}, torch::kBool)).item<float>(), 0.0, 1e-6);
  EXPECT_THROW(rpe_loss(pred, torch::zeros({2, 2, 11})), c10::Error);
}

TEST(Losses, DistillationIsSumOverValuesMeanOverBatch) {
  auto target = torch::zeros({2, 20, 3072});
  auto memory = torch::zeros({2, 20, 3072});
  memory[0].fill_(1.0);          // sum 61,440
  memory[1][0][0] = -4.0;        // sum 4
  EXPECT_NEAR(distillation_loss(memory, target).item<float>(), (61440.0 + 4.0) / 2.0, 1e-3);
  // Gradient of |.| is the sign, scaled by 1 / batch.
  auto m = memory.clone().requires_grad_(true);
  distillation_loss(m, target + 0.5).backward();
  EXPECT_NEAR(m.grad()[0][0][0].item<float>(), 0.5, 1e-6);
  EXPECT_NEAR(m.grad()[1][0][1].item<float>(), -0.5, 1e-6);
}

TEST(Losses, PatchifyOrder) {
  // 1 image, 2 channels, 4x4 pixels, patch 2: patch 1 is the top-right block.
  auto img = torch::arange(32, torch::kFloat).view({1, 2, 4, 4});
  auto p = patchify(img, 2);
  ASSERT_EQ(p.sizes(), (std::vector<int64_t>{1, 4, 8}));
  // Patch 1, pixels (py, px, c): (0,0,c0)=2, (0,0,c1)=18, (0,1,c0)=3, (0,1,c1)=19, (1,0,c0)=6 ...
  EXPECT_TRUE(p[0][1].equal(torch::tensor({2.f, 18.f, 3.f, 19.f, 6.f, 22.f, 7.f, 23.f})));
  // Leading dims are kept: (B, Q, C, H, W) -> (B, Q, P, K).
  EXPECT_EQ(patchify(torch::zeros({2, 3, 3, 28, 28}), 14).sizes(), (std::vector<int64_t>{2, 3, 4, 588}));
}

TEST(Losses, MimTargetsAreNormalisedPerPatch) {
  torch::manual_seed(0);
  auto img = torch::randn({2, 3, 28, 28}) * 3.0 + 1.0;
  auto t = mim_targets(img, 14);
  EXPECT_TRUE(torch::allclose(t.mean(-1), torch::zeros({2, 4}), 1e-5, 1e-5));
  EXPECT_TRUE(torch::allclose(t.var(-1, false, false), torch::ones({2, 4}), 1e-4, 1e-4));
}

TEST(Losses, MimLossCountsMaskedPatchesOnly) {
  torch::manual_seed(1);
  auto img = torch::randn({1, 3, 28, 28});
  auto target = mim_targets(img, 14);   // (1, 4, 588)
  auto mask = torch::tensor({1, 0, 1, 0}, torch::kBool).view({1, 4});
  auto pred = target.clone();
  pred[0][1].add_(100.0);               // unmasked: ignored
  pred[0][2].add_(2.0);                 // masked: squared error 4 on every pixel
  // mean over masked patches of per-patch MSE: (0 + 4) / 2
  EXPECT_NEAR(mim_loss(pred, img, mask, 14).item<float>(), 2.0, 1e-4);
}

}  // namespace
}  // namespace chimera::models
