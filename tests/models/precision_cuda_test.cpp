// GPU numerics (skipped without a GPU): bf16 autocast outputs of the three models stay within
// tolerance of float32, and the flash SDPA kernel equals the math kernel.
#include <ATen/SDPBackend.h>
#include <ATen/autocast_mode.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/attention.h"
#include "models/history_transformer.h"
#include "tests/models/cuda_test_util.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

using testing::Bf16;

// Relative error |a - b| / |b| over the whole tensor.
double rel_error(const torch::Tensor& a, const torch::Tensor& b) {
  return ((a.to(torch::kFloat) - b.to(torch::kFloat)).norm() / b.to(torch::kFloat).norm().clamp_min(1e-12)).item<double>();
}

// Wider than tiny (bf16 error grows with width, so check it at widths like the paper's heads).
ViTOptions vit_options() {
  ViTOptions o = testing::tiny_vit_options();
  o.embed_dim = 64;
  o.depth = 2;
  o.heads = 2;
  return o;
}

TEST(Bf16Autocast, ObservationEncoderAndViT_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(0);
  ObservationEncoderOptions o = testing::tiny_obs_options();
  o.vit = vit_options();
  ObservationEncoder enc(o);
  enc->to(torch::kCUDA);
  torch::NoGradGuard no_grad;
  const auto images = torch::randn({4, 3, 28, 28}, torch::kCUDA), odom = torch::randn({4, 7}, torch::kCUDA);
  const auto fp32 = enc->forward(images, odom);
  torch::Tensor bf16;
  {
    Bf16 autocast;
    bf16 = enc->forward(images, odom);
  }
  EXPECT_EQ(bf16.scalar_type(), torch::kBFloat16);
  EXPECT_LT(rel_error(bf16, fp32), 3e-2);
}

TEST(Bf16Autocast, StudentRolloutAndDecode_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(1);
  StudentModel s(testing::tiny_student_options());
  s->to(torch::kCUDA);
  torch::NoGradGuard no_grad;
  const auto images = torch::randn({2, 8, 3, 28, 28}, torch::kCUDA), odom = torch::randn({2, 8, 7}, torch::kCUDA);
  const auto goals = torch::randn({2, 3, 3, 28, 28}, torch::kCUDA);
  auto run = [&] {
    auto obs = s->encode_frames(images, odom);
    auto m = s->init_memory(2);
    for (int t = 0; t < 8; ++t) m = s->update(m, obs.select(1, t));
    return std::make_pair(m, s->decode(m, goals));
  };
  const auto fp32 = run();
  std::pair<torch::Tensor, torch::Tensor> bf16;
  {
    Bf16 autocast;
    bf16 = run();
  }
  EXPECT_LT(rel_error(bf16.first, fp32.first), 5e-2);   // the memory after 8 recurrent steps
  EXPECT_LT(rel_error(bf16.second, fp32.second), 5e-2);  // the decoded poses
}

TEST(Bf16Autocast, TeacherMemoryDecodeAndMim_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(2);
  TeacherModel t(testing::tiny_teacher_options());
  t->to(torch::kCUDA);
  torch::NoGradGuard no_grad;
  const auto images = torch::randn({2, 12, 3, 28, 28}, torch::kCUDA), odom = torch::randn({2, 12, 7}, torch::kCUDA);
  const auto goals = torch::randn({2, 3, 3, 28, 28}, torch::kCUDA);
  const auto mask = t->mim_mask(goals);
  const auto lengths = torch::tensor({12, 7}, torch::kCUDA);
  auto run = [&] {
    const auto memory = t->memory(t->encode_frames(images, odom), lengths);
    return std::make_tuple(memory.tokens, t->decode(memory, goals), t->mim(memory, goals, mask));
  };
  const auto fp32 = run();
  decltype(run()) bf16;
  {
    Bf16 autocast;
    bf16 = run();
  }
  EXPECT_LT(rel_error(std::get<0>(bf16), std::get<0>(fp32)), 3e-2);
  EXPECT_LT(rel_error(std::get<1>(bf16), std::get<1>(fp32)), 5e-2);
  EXPECT_LT(rel_error(std::get<2>(bf16), std::get<2>(fp32)), 5e-2);
}

// Restores the global SDPA backend switches.
struct SdpBackends {
  bool flash = at::globalContext().userEnabledFlashSDP(), mem = at::globalContext().userEnabledMemEfficientSDP(),
       math = at::globalContext().userEnabledMathSDP(), cudnn = at::globalContext().userEnabledCuDNNSDP();
  void only(at::SDPBackend b) {
    at::globalContext().setSDPUseFlash(b == at::SDPBackend::flash_attention);
    at::globalContext().setSDPUseMemEfficient(b == at::SDPBackend::efficient_attention);
    at::globalContext().setSDPUseMath(b == at::SDPBackend::math);
    at::globalContext().setSDPUseCuDNN(b == at::SDPBackend::cudnn_attention);
  }
  ~SdpBackends() {
    at::globalContext().setSDPUseFlash(flash);
    at::globalContext().setSDPUseMemEfficient(mem);
    at::globalContext().setSDPUseMath(math);
    at::globalContext().setSDPUseCuDNN(cudnn);
  }
};

TEST(Sdpa, FlashKernelEqualsMath_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(3);
  // The teacher's shapes at paper head width: (B, 24 heads, T + 20 tokens, 128), bf16.
  const auto f = torch::TensorOptions().device(torch::kCUDA).dtype(torch::kBFloat16);
  const auto q = torch::randn({2, 24, 220, 128}, f), k = torch::randn({2, 24, 220, 128}, f),
             v = torch::randn({2, 24, 220, 128}, f);
  SdpBackends backends;
  // PyTorch's own order prefers cuDNN's kernel on an H100 for these shapes (seen 2026-12-12);
  // train.attention_kernel=flash (the default) gets flash for unmasked and causal attention,
  // and the memory-efficient kernel, not cuDNN's, with a key-padding mask.
  select_attention_kernels("flash");
  EXPECT_EQ(at::_fused_sdp_choice(q, k, v, {}, 0.0, false), static_cast<int64_t>(at::SDPBackend::flash_attention));
  EXPECT_EQ(at::_fused_sdp_choice(q, k, v, {}, 0.0, true), static_cast<int64_t>(at::SDPBackend::flash_attention));
  AttentionMask padded;
  padded.key_valid = torch::ones({2, 220}, torch::TensorOptions().dtype(torch::kBool).device(torch::kCUDA));
  padded.key_valid.narrow(1, 200, 20).fill_(false);
  // As scaled_dot_product_attention hands it on: an additive bias in q's dtype.
  const auto allowed = combined_attention_mask(padded, 220, 220, q.device());
  const auto bias = torch::zeros(allowed.sizes(), f).masked_fill(allowed.logical_not(), -INFINITY);
  EXPECT_EQ(at::_fused_sdp_choice(q, k, v, bias, 0.0, false),
            static_cast<int64_t>(at::SDPBackend::efficient_attention));
  backends.only(at::SDPBackend::flash_attention);
  const auto flash = attention(q, k, v);
  AttentionMask causal;
  causal.causal = true;
  const auto flash_causal = attention(q, k, v, causal);
  backends.only(at::SDPBackend::cudnn_attention);
  const auto cudnn = attention(q, k, v);
  backends.only(at::SDPBackend::math);
  const auto math = attention(q, k, v);
  const auto math_causal = attention(q, k, v, causal);
  EXPECT_LT(rel_error(flash, math), 1e-2);
  EXPECT_LT(rel_error(cudnn, math), 1e-2);
  EXPECT_LT(rel_error(flash_causal, math_causal), 1e-2);
  // And through a whole LBHT forward (no lengths: the flash path) vs the math kernel.
  HistoryTransformerOptions o = testing::tiny_transformer_options();
  o.dim = 256;
  o.heads = 2;  // head width 128 like the paper's 3072 / 24
  HistoryTransformer lbht(o);
  lbht->to(torch::kCUDA, torch::kBFloat16);
  torch::NoGradGuard no_grad;
  const auto obs = torch::randn({2, 30, o.obs_dim}, f);
  backends.only(at::SDPBackend::flash_attention);
  const auto a = lbht->bottleneck(obs);
  backends.only(at::SDPBackend::math);
  const auto b = lbht->bottleneck(obs);
  EXPECT_LT(rel_error(a, b), 2e-2);
}

}  // namespace
}  // namespace chimera::models
