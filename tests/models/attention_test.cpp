// The attention function against the explicit softmax(QK^T / sqrt(d)) V formula.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "models/attention.h"
#include "models/cross_attention.h"
#include "models/self_attention.h"

namespace chimera::models {
namespace {

// Tiny CPU tensors gain nothing from intra-op threads, and on a loaded machine OpenMP barriers
// make them many times slower: the whole models suite runs single-threaded.
const bool kSingleThreaded = [] {
  torch::set_num_threads(1);
  return true;
}();

// softmax(q k^T / sqrt(d) + log(allowed)) v, written out.
torch::Tensor reference(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                        const torch::Tensor& allowed /* (N or 1, 1, Lq, Lk) bool or undefined */) {
  auto scores = torch::matmul(q, k.transpose(-2, -1)) / std::sqrt(static_cast<double>(q.size(-1)));
  if (allowed.defined()) scores = scores.masked_fill(allowed.logical_not(), -1e30);
  return torch::matmul(torch::softmax(scores, -1), v);
}

class AttentionTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::manual_seed(7);
    q = torch::randn({2, 3, 5, 4}, torch::kDouble);
    k = torch::randn({2, 3, 6, 4}, torch::kDouble);
    v = torch::randn({2, 3, 6, 4}, torch::kDouble);
  }
  torch::Tensor q, k, v;
};

TEST_F(AttentionTest, NoMaskMatchesSoftmaxFormula) {
  EXPECT_TRUE(torch::allclose(attention(q, k, v), reference(q, k, v, {}), 1e-10, 1e-12));
}

TEST_F(AttentionTest, HandCheckedTwoKeys) {
  // One query [1, 0] against keys [1, 0] and [0, 0]: weights softmax([1/sqrt2, 0]).
  auto q1 = torch::tensor({1.0, 0.0}, torch::kDouble).view({1, 1, 1, 2});
  auto k1 = torch::tensor({1.0, 0.0, 0.0, 0.0}, torch::kDouble).view({1, 1, 2, 2});
  auto v1 = torch::tensor({10.0, 0.0, 0.0, 20.0}, torch::kDouble).view({1, 1, 2, 2});
  const double a = std::exp(1.0 / std::sqrt(2.0)), w0 = a / (a + 1.0), w1 = 1.0 / (a + 1.0);
  auto out = attention(q1, k1, v1).flatten();
  EXPECT_NEAR(out[0].item<double>(), 10.0 * w0, 1e-12);
  EXPECT_NEAR(out[1].item<double>(), 20.0 * w1, 1e-12);
}

TEST_F(AttentionTest, KeyPaddingMatchesFormulaAndIgnoresPaddedKeys) {
  AttentionMask mask;
  mask.key_valid = torch::tensor({1, 1, 1, 0, 0, 0, 1, 1, 1, 1, 1, 0}, torch::kBool).view({2, 6});
  auto out = attention(q, k, v, mask);
  EXPECT_TRUE(torch::allclose(out, reference(q, k, v, mask.key_valid.view({2, 1, 1, 6})), 1e-10, 1e-12));
  // Changing a padded key/value changes nothing.
  auto k2 = k.clone(), v2 = v.clone();
  k2.select(2, 4).add_(5.0);
  v2.select(2, 4).add_(5.0);
  auto out2 = attention(q, k2, v2, mask);
  EXPECT_TRUE(torch::allclose(out.select(0, 0), out2.select(0, 0), 1e-12, 1e-12));
  EXPECT_FALSE(torch::allclose(out.select(0, 1), out2.select(0, 1), 1e-6, 1e-6));
}

TEST_F(AttentionTest, CausalMatchesFormula) {
  auto ks = k.narrow(2, 0, 5), vs = v.narrow(2, 0, 5);
  AttentionMask mask;
  mask.causal = true;
  auto tril = torch::ones({5, 5}, torch::kBool).tril().view({1, 1, 5, 5});
  EXPECT_TRUE(torch::allclose(attention(q, ks, vs, mask), reference(q, ks, vs, tril), 1e-10, 1e-12));
  // With padding too: both constraints at once.
  mask.key_valid = torch::tensor({1, 1, 1, 1, 0, 1, 1, 0, 0, 0}, torch::kBool).view({2, 5});
  auto both = torch::logical_and(tril, mask.key_valid.view({2, 1, 1, 5}));
  EXPECT_TRUE(torch::allclose(attention(q, ks, vs, mask), reference(q, ks, vs, both), 1e-10, 1e-12));
}

TEST_F(AttentionTest, ExplicitAllowedMaskMatchesFormula) {
  AttentionMask mask;
  auto allowed = torch::rand({1, 5, 6}) > 0.5;
  allowed.select(2, 0).fill_(true);  // every row keeps a key
  mask.allowed = allowed;
  EXPECT_TRUE(torch::allclose(attention(q, k, v, mask), reference(q, k, v, allowed.unsqueeze(1)), 1e-10, 1e-12));
}

// Puts the process-wide SDPA switches back as they were.
struct SavedSdpSwitches {
  at::Context& c = at::globalContext();
  const bool flash = c.userEnabledFlashSDP(), mem = c.userEnabledMemEfficientSDP(), math = c.userEnabledMathSDP(),
             cudnn = c.userEnabledCuDNNSDP();
  ~SavedSdpSwitches() {
    c.setSDPUseFlash(flash);
    c.setSDPUseMemEfficient(mem);
    c.setSDPUseMath(math);
    c.setSDPUseCuDNN(cudnn);
  }
};

TEST(AttentionKernels, SelectionSetsTheSdpaSwitchesAndKeepsTheResult) {
  SavedSdpSwitches saved;
  auto& c = at::globalContext();
  torch::manual_seed(11);
  const auto q = torch::randn({2, 3, 7, 8}), k = torch::randn({2, 3, 9, 8}), v = torch::randn({2, 3, 9, 8});
  auto choice = [&] { return static_cast<at::SDPBackend>(at::_fused_sdp_choice(q, k, v, {}, 0.0, false)); };

  select_attention_kernels("flash");
  EXPECT_TRUE(c.userEnabledFlashSDP() && c.userEnabledMemEfficientSDP() && c.userEnabledMathSDP());
  EXPECT_FALSE(c.userEnabledCuDNNSDP());
  EXPECT_EQ(choice(), at::SDPBackend::flash_attention);  // the CPU's fused kernel
  const auto fused = attention(q, k, v);

  select_attention_kernels("math");
  EXPECT_FALSE(c.userEnabledFlashSDP() || c.userEnabledMemEfficientSDP() || c.userEnabledCuDNNSDP());
  EXPECT_EQ(choice(), at::SDPBackend::math);
  const auto math = attention(q, k, v);
  EXPECT_TRUE(torch::allclose(fused, math, 1e-5, 1e-6)) << (fused - math).abs().max().item<float>();

  select_attention_kernels("auto");
  EXPECT_TRUE(c.userEnabledFlashSDP() && c.userEnabledMemEfficientSDP() && c.userEnabledMathSDP() &&
              c.userEnabledCuDNNSDP());
  EXPECT_THROW(select_attention_kernels("cudnn"), c10::Error);
}

TEST(SelfAttentionModule, MatchesManualHeads) {
  torch::manual_seed(3);
  SelfAttention attn(SelfAttentionOptions{8, 2, true});
  attn->to(torch::kDouble);
  auto x = torch::randn({2, 3, 8}, torch::kDouble);
  auto y = attn->forward(x);
  ASSERT_EQ(y.sizes(), (std::vector<int64_t>{2, 3, 8}));
  // Manual: qkv output laid out (3, H, Dh).
  auto qkv = attn->qkv_(x).view({2, 3, 3, 2, 4}).permute({2, 0, 3, 1, 4});
  auto heads = reference(qkv[0], qkv[1], qkv[2], {});
  auto expected = attn->proj_(heads.transpose(1, 2).reshape({2, 3, 8}));
  EXPECT_TRUE(torch::allclose(y, expected, 1e-10, 1e-12));
}

TEST(CrossAttentionModule, ShapesAndPadding) {
  torch::manual_seed(4);
  CrossAttention ca(CrossAttentionOptions{8, 6, 2});
  auto x = torch::randn({2, 5, 8}), mem = torch::randn({2, 4, 6});
  auto valid = torch::tensor({1, 1, 0, 0, 1, 1, 1, 1}, torch::kBool).view({2, 4});
  auto y = ca->forward(x, mem, valid);
  ASSERT_EQ(y.sizes(), (std::vector<int64_t>{2, 5, 8}));
  auto mem2 = mem.clone();
  mem2[0][3].add_(3.0);
  EXPECT_TRUE(torch::allclose(ca->forward(x, mem2, valid), y));
  EXPECT_THROW(ca->forward(x, torch::randn({2, 4, 8})), c10::Error);
}

}  // namespace
}  // namespace chimera::models
