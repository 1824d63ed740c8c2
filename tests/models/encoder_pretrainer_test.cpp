// EncoderPretrainer (masked-image modelling of the frame encoder): what a masked patch's
// prediction may depend on, the loss it trains, and that it learns.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/encoder_pretrainer.h"
#include "models/losses.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

TEST(EncoderPretrainer, MaskedPatchesPixelsNeverReachThePrediction) {
  torch::manual_seed(0);
  EncoderPretrainer m(testing::tiny_vit_options());  // 28 px, patch 14: 4 patches
  ASSERT_TRUE(m->vit_->mask_token_.defined());
  auto images = torch::randn({2, 3, 28, 28});
  auto mask = torch::tensor({{true, false, false, true}, {false, true, false, false}});
  auto pred = m->forward(images, mask);
  ASSERT_EQ(pred.sizes(), (std::vector<int64_t>{2, 4, 14 * 14 * 3}));
  // Changing the pixels of image 0's masked patch 0 (top left) changes nothing; changing its
  // visible patch 1 (top right) changes the predictions.
  auto hidden = images.clone(), seen = images.clone();
  hidden[0].narrow(1, 0, 14).narrow(2, 0, 14).add_(5.0);
  seen[0].narrow(1, 0, 14).narrow(2, 14, 14).add_(5.0);
  EXPECT_TRUE(torch::allclose(m->forward(hidden, mask), pred, 1e-5, 1e-6));
  EXPECT_FALSE(torch::allclose(m->forward(seen, mask)[0], pred[0], 1e-3, 1e-3));
  EXPECT_NEAR(m->loss(images, mask).item<double>(), mim_loss(pred, images, mask, 14).item<double>(), 1e-6);
}

TEST(EncoderPretrainer, LearnsToFillInMaskedPatches) {
  torch::manual_seed(1);
  EncoderPretrainer m(testing::tiny_vit_options());
  // Smooth images (a gradient plus a per-image offset): a masked patch is predictable from the rest.
  auto ramp = torch::linspace(-1, 1, 28).view({1, 1, 1, 28}).expand({8, 3, 28, 28});
  auto images = ramp * torch::randn({8, 3, 1, 1}) + torch::randn({8, 3, 1, 1});
  auto mask = torch::zeros({8, 4}, torch::kBool);
  mask.select(1, 0).fill_(true);
  torch::optim::Adam adam(m->parameters(), torch::optim::AdamOptions(3e-3));
  const double first = m->loss(images, mask).item<double>();
  for (int i = 0; i < 150; ++i) {
    adam.zero_grad();
    m->loss(images, mask).backward();
    adam.step();
  }
  EXPECT_LT(m->loss(images, mask).item<double>(), 0.3 * first);
}

}  // namespace
}  // namespace chimera::models
