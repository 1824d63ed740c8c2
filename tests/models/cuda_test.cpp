// GPU paths (skipped without a GPU): SDPA kernels with masks, and the tiny models on CUDA
// matching the CPU.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "models/attention.h"
#include "models/losses.h"
#include "tests/models/cuda_test_util.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

TEST(Attention, MasksOnGpuKernels_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(0);
  const auto f = torch::TensorOptions().device(torch::kCUDA).dtype(torch::kBFloat16);
  auto q = torch::randn({2, 4, 37, 64}, f), k = torch::randn({2, 4, 41, 64}, f), v = torch::randn({2, 4, 41, 64}, f);
  AttentionMask mask;
  mask.key_valid = torch::arange(41, torch::kCUDA).unsqueeze(0) < torch::tensor({41, 20}, torch::kCUDA).unsqueeze(1);
  auto out = attention(q, k, v, mask).to(torch::kFloat);
  auto qf = q.to(torch::kFloat), kf = k.to(torch::kFloat), vf = v.to(torch::kFloat);
  auto scores = torch::matmul(qf, kf.transpose(-2, -1)) / 8.0;
  scores = scores.masked_fill(mask.key_valid.view({2, 1, 1, 41}).logical_not(), -1e30);
  auto expected = torch::matmul(torch::softmax(scores, -1), vf);
  EXPECT_LT((out - expected).abs().max().item<float>(), 3e-2);
  AttentionMask causal;
  causal.causal = true;
  auto kc = k.narrow(2, 0, 37), vc = v.narrow(2, 0, 37);
  auto c = attention(q, kc, vc, causal).to(torch::kFloat);
  auto cs = (torch::matmul(qf, kc.to(torch::kFloat).transpose(-2, -1)) / 8.0)
                .masked_fill(torch::ones({37, 37}, torch::kCUDA).tril().logical_not().to(torch::kBool), -1e30);
  EXPECT_LT((c - torch::matmul(torch::softmax(cs, -1), vc.to(torch::kFloat))).abs().max().item<float>(), 3e-2);
}

TEST(TeacherModel, TinyMatchesCpu_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(1);
  TeacherModel t(testing::tiny_teacher_options());
  auto images = torch::randn({2, 5, 3, 28, 28}), odom = torch::randn({2, 5, 7}), goals = torch::randn({2, 3, 3, 28, 28});
  auto lengths = torch::tensor({5, 3});
  auto cpu = t->decode(t->memory(t->encode_frames(images, odom), lengths), goals);
  t->to(torch::kCUDA);
  auto gpu = t->decode(t->memory(t->encode_frames(images.cuda(), odom.cuda()), lengths.cuda()), goals.cuda());
  EXPECT_TRUE(torch::allclose(gpu.cpu(), cpu, 1e-3, 1e-4));
  rpe_loss(gpu, torch::zeros_like(gpu)).backward();
  EXPECT_TRUE(t->transformer_->input_proj_->weight.grad().defined());
}

TEST(StudentModel, TinyMatchesCpu_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(2);
  StudentModel s(testing::tiny_student_options());
  auto images = torch::randn({2, 4, 3, 28, 28}), odom = torch::randn({2, 4, 7}), goals = torch::randn({2, 3, 3, 28, 28});
  auto run = [&](const torch::Device& dev) {
    auto obs = s->encode_frames(images.to(dev), odom.to(dev));
    auto m = s->init_memory(2);
    for (int t = 0; t < 4; ++t) m = s->update(m, obs.select(1, t));
    return s->decode(m, goals.to(dev)).cpu();
  };
  auto cpu = run(torch::kCPU);
  s->to(torch::kCUDA);
  EXPECT_TRUE(torch::allclose(run(torch::kCUDA), cpu, 1e-3, 1e-4));
}

}  // namespace
}  // namespace chimera::models
