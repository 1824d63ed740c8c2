// Pose decoder: shapes, no residual from the goal encoder, gradient flow, batched queries.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/pose_decoder.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

class PoseDecoderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::manual_seed(0);
    decoder = PoseDecoder(testing::tiny_decoder_options(/*memory_dim=*/32));
    goals_a = torch::randn({2, 3, 3, 28, 28});
    goals_b = torch::randn({2, 3, 3, 28, 28});
    memory = torch::randn({2, 4, 32});
  }
  PoseDecoder decoder{nullptr};
  torch::Tensor goals_a, goals_b, memory;
};

TEST_F(PoseDecoderTest, ReshapesMemoryIntoDecoderTokens) {
  auto r = PoseDecoderImpl::reshape_memory(memory, {}, 16);
  ASSERT_EQ(r.tokens.sizes(), (std::vector<int64_t>{2, 8, 16}));
  EXPECT_TRUE(r.tokens[1][3].equal(memory[1][1].narrow(0, 16, 16)));  // slot 1, second half
  auto valid = torch::tensor({1, 1, 0, 0, 1, 1, 1, 0}, torch::kBool).view({2, 4});
  auto rv = PoseDecoderImpl::reshape_memory(memory, valid, 16);
  EXPECT_TRUE(rv.valid[0].equal(torch::tensor({1, 1, 1, 1, 0, 0, 0, 0}, torch::kBool)));
  // Paper size: 20 x 3072 -> 160 x 384.
  EXPECT_EQ(PoseDecoderImpl::reshape_memory(torch::zeros({1, 20, 3072}), {}, 384).tokens.sizes(),
            (std::vector<int64_t>{1, 160, 384}));
}

TEST_F(PoseDecoderTest, OutputShape) {
  EXPECT_EQ(decoder->forward(memory, goals_a).sizes(), (std::vector<int64_t>{2, 3, 12}));
  EXPECT_THROW(decoder->forward(torch::randn({2, 4, 30}), goals_a), c10::Error);
}

// d(output)/d(goal images) for a given memory.
torch::Tensor goal_gradient(PoseDecoder& decoder, const torch::Tensor& memory, const torch::Tensor& goals) {
  auto g = goals.clone().requires_grad_(true);
  decoder->forward(memory, g).sum().backward();
  return g.grad();
}

TEST_F(PoseDecoderTest, NoResidualFromTheGoalEncoder) {
  // Memory of zeros: every memory token is the same, so the cross-attention output is the same
  // for every goal patch; with no residual, the goal image cannot reach the output at all.
  auto zeros = torch::zeros({2, 4, 32});
  EXPECT_TRUE(torch::allclose(decoder->forward(zeros, goals_a), decoder->forward(zeros, goals_b), 0.0, 1e-6));
  EXPECT_LT(goal_gradient(decoder, zeros, goals_a).abs().max().item<float>(), 1e-9f);
  // With an informative memory the goal matters (through the attention weights only), and the
  // memory itself matters.
  EXPECT_GT(goal_gradient(decoder, memory, goals_a).abs().max().item<float>(), 1e-7f);
  EXPECT_GT((decoder->forward(memory, goals_a) - decoder->forward(memory, goals_b)).abs().max().item<float>(), 1e-6f);
  EXPECT_FALSE(torch::allclose(decoder->forward(zeros, goals_a), decoder->forward(memory, goals_a), 1e-4, 1e-4));
}

TEST_F(PoseDecoderTest, GradientsReachMemoryGoalEncoderAndHead) {
  auto m = memory.clone().requires_grad_(true);
  decoder->forward(m, goals_a).pow(2).sum().backward();
  ASSERT_TRUE(m.grad().defined());
  EXPECT_GT(m.grad().abs().sum().item<float>(), 0.0f);
  EXPECT_GT(decoder->goal_encoder_->patch_proj_->weight.grad().abs().sum().item<float>(), 0.0f);
  EXPECT_GT(decoder->head_->fc2_->weight.grad().abs().sum().item<float>(), 0.0f);
  EXPECT_GT(decoder->cls_token_.grad().abs().sum().item<float>(), 0.0f);
}

TEST_F(PoseDecoderTest, BatchedQueriesEqualOneAtATime) {
  auto all = decoder->forward(memory, goals_a);
  for (int64_t q = 0; q < 3; ++q) {
    auto one = decoder->forward(memory, goals_a.narrow(1, q, 1));
    EXPECT_TRUE(torch::allclose(all.narrow(1, q, 1), one, 1e-5, 1e-6)) << q;
  }
  EXPECT_TRUE(torch::allclose(decoder->decode_tokens(memory, decoder->encode_goals(goals_a)), all));
}

TEST_F(PoseDecoderTest, PaddedMemoryTokensAreIgnored) {
  auto valid = torch::tensor({1, 1, 1, 0, 1, 1, 0, 0}, torch::kBool).view({2, 4});
  auto out = decoder->forward(memory, goals_a, valid);
  auto changed = memory.clone();
  changed[0][3].add_(5.0);
  changed[1][2].add_(5.0);
  EXPECT_TRUE(torch::allclose(decoder->forward(changed, goals_a, valid), out, 1e-5, 1e-6));
  // Equals the decoder on the truncated memory.
  EXPECT_TRUE(torch::allclose(decoder->forward(memory.narrow(0, 1, 1).narrow(1, 0, 2), goals_a.narrow(0, 1, 1)),
                              out.narrow(0, 1, 1), 1e-5, 1e-6));
}

}  // namespace
}  // namespace chimera::models
