// The inference-speed formulations of the student step against the old ones:
//   Kinaema: project_observations + update_projected == correction(cat([M + e, õ])) + blocks + gate
//            (the paper's formulation, written out here), and projecting all T steps at once ==
//            projecting step by step;
//   inference_copy: same parameter names and values (LayerScale folded into the linear before
//            it), fused gate, same outputs; refresh copies in-place updates of the source;
//   StudentStepGraph with projected_obs == the model's update loop (CPU and CUDA graph);
//   bf16 weights (CUDA): the graph on the bf16 copy stays within bf16 tolerance of fp32.
// Tolerances: fp32 1e-5 relative / 1e-6 absolute (summation order only); bf16 5e-2 relative
// error over the tensor, as tests/models/precision_cuda_test.cpp.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/inference_copy.h"
#include "models/memories/kinaema.h"
#include "models/student_step_graph.h"
#include "tests/models/cuda_test_util.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

double rel_error(const torch::Tensor& a, const torch::Tensor& b) {
  return ((a.to(torch::kFloat) - b.to(torch::kFloat)).norm() / b.to(torch::kFloat).norm().clamp_min(1e-12))
      .item<double>();
}

std::shared_ptr<KinaemaImpl> kinaema_of(const StudentModel& s) {
  auto k = std::dynamic_pointer_cast<KinaemaImpl>(s->memory_);
  EXPECT_TRUE(k);
  return k;
}

// DESIGN.md §4 as written: one Linear on the concatenation, then blocks, norm and the gate.
torch::Tensor paper_update(KinaemaImpl& k, const torch::Tensor& memory, const torch::Tensor& obs) {
  const int64_t b = memory.size(0), s = k.options.slots, e = k.options.dim;
  const auto cat = torch::cat({memory + k.slot_embed_, obs.unsqueeze(1).expand({b, s, k.options.obs_dim})}, 2);
  auto x = k.correction_(cat);
  for (const auto& block : *k.blocks_) x = block->as<TransformerBlock>()->forward(x);
  x = k.norm_(x);
  torch::Tensor h = x.reshape({b * s, e});
  for (const auto& cell : *k.gate_->cells_) h = cell->as<torch::nn::GRUCell>()->forward(h, memory.reshape({b * s, e}));
  return h.view({b, s, e});
}

TEST(KinaemaInference, ProjectedUpdateEqualsTheConcatenatedCorrection) {
  torch::manual_seed(10);
  StudentModel s(testing::tiny_student_options());
  auto k = kinaema_of(s);
  torch::NoGradGuard no_grad;
  const auto obs = torch::randn({3, 7, k->options.obs_dim});
  const auto all = k->project_observations(obs);  // (B, T, E), one matmul
  ASSERT_EQ(all.sizes(), (std::vector<int64_t>{3, 7, k->options.dim}));
  auto m = s->init_memory(3).clone();
  for (int64_t t = 0; t < 7; ++t) {
    const auto one = k->project_observations(obs.select(1, t));
    EXPECT_TRUE(torch::allclose(all.select(1, t), one, 1e-5, 1e-6)) << t;
    const auto expected = paper_update(*k, m, obs.select(1, t));
    EXPECT_TRUE(torch::allclose(k->update_projected(m, all.select(1, t)), expected, 1e-5, 1e-6)) << t;
    EXPECT_TRUE(torch::allclose(s->update(m, obs.select(1, t)), expected, 1e-5, 1e-6)) << t;
    m = expected;
  }
  EXPECT_THROW(k->update_projected(m, torch::zeros({3, k->options.obs_dim})), c10::Error);
}

bool is_folded_linear(const std::string& name) {
  // LayerScale is folded into the linear before it in the copy's ViT blocks.
  const bool vit = name.find("vit.blocks.") != std::string::npos || name.find("goal_encoder.blocks.") != std::string::npos;
  return vit && (name.find("attn.proj.") != std::string::npos || name.find("mlp.fc2.") != std::string::npos);
}

TEST(InferenceCopy, SameParametersFusedGateFoldedLayerScaleSameOutputs) {
  torch::manual_seed(11);
  StudentModel s(testing::tiny_student_options());
  {
    torch::NoGradGuard no_grad;  // gammas away from their init of 1 and biases from 0, so that folding shows
    for (auto& item : s->named_parameters()) {
      if (item.key().find(".gamma") != std::string::npos) item.value().uniform_(0.5, 1.5);
      if (item.key().find(".bias") != std::string::npos) item.value().uniform_(-0.1, 0.1);
    }
  }
  auto copy = inference_copy(s, torch::kCPU, torch::kFloat32);
  const auto src = s->named_parameters(), dst = copy->named_parameters();
  ASSERT_EQ(src.size(), dst.size());
  int64_t folded = 0;
  for (const auto& item : src) {
    const auto* other = dst.find(item.key());
    ASSERT_TRUE(other) << item.key();
    if (!is_folded_linear(item.key())) {
      EXPECT_TRUE(torch::equal(*other, item.value())) << item.key();
      continue;
    }
    ++folded;  // W' = gamma_o * W[o, :], b' = gamma * b, gamma from ls1 (attn.proj) or ls2 (mlp.fc2)
    const bool attn = item.key().find("attn.proj.") != std::string::npos;
    const std::string block = item.key().substr(0, item.key().find(attn ? "attn.proj." : "mlp.fc2."));
    const auto gamma = src[block + (attn ? "ls1.gamma" : "ls2.gamma")];
    const auto expected = item.value().dim() == 2 ? item.value() * gamma.unsqueeze(1) : item.value() * gamma;
    EXPECT_TRUE(torch::allclose(*other, expected, 1e-6, 1e-7)) << item.key();
    EXPECT_FALSE(torch::allclose(*other, item.value())) << item.key();
  }
  const int64_t vit_blocks = s->options.obs.vit.depth + s->options.decoder.goal_encoder.depth;
  EXPECT_EQ(folded, 4 * vit_blocks);  // proj and fc2, weight and bias
  EXPECT_TRUE(kinaema_of(copy)->gate_->hidden_fused());
  EXPECT_FALSE(kinaema_of(s)->gate_->hidden_fused());  // the source is untouched
  EXPECT_FALSE(copy->is_training());
  torch::NoGradGuard no_grad;
  const auto images = torch::randn({2, 3, 28, 28}), odom = torch::randn({2, 7}),
             goals = torch::randn({2, 2, 3, 28, 28});
  const auto m0 = s->init_memory(2);
  const auto expected = s->update(m0, s->obs_encoder_->forward(images, odom));
  const auto got = copy->update(m0, copy->obs_encoder_->forward(images, odom));
  EXPECT_TRUE(torch::allclose(got, expected, 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(copy->decode(got, goals), s->decode(expected, goals), 1e-5, 1e-6));
  // The source changes in place (an optimizer step); refresh brings the copy along.
  for (auto& p : s->parameters()) p.mul_(0.9);
  refresh_inference_copy(copy, s);
  EXPECT_TRUE(kinaema_of(copy)->gate_->hidden_fused());
  EXPECT_TRUE(torch::allclose(copy->update(m0, s->obs_encoder_->forward(images, odom)),
                              s->update(m0, s->obs_encoder_->forward(images, odom)), 1e-5, 1e-6));
}

TEST(InferenceCopy, PositionalEmbeddingIsResizedOnceAndRefreshed) {
  // Tiny ViTs store a 3x3 grid and see 2x2 patches: every training forward resizes it.
  torch::manual_seed(13);
  StudentModel s(testing::tiny_student_options());
  auto copy = inference_copy(s, torch::kCPU, torch::kFloat32);
  for (auto* vit : {copy->obs_encoder_->vit_.get(), copy->decoder_->goal_encoder_.get()})
    EXPECT_TRUE(vit->has_resized_pos_embed());
  EXPECT_FALSE(s->obs_encoder_->vit_->has_resized_pos_embed());  // the source resizes per call
  torch::NoGradGuard no_grad;
  const auto images = torch::randn({2, 3, 28, 28});
  const auto expected = s->obs_encoder_->vit_->forward(images);
  EXPECT_TRUE(torch::allclose(copy->obs_encoder_->vit_->forward(images), expected, 1e-5, 1e-6));
  // The copy reads its cache, not pos_embed: changing pos_embed alone changes nothing ...
  auto& vit = *copy->obs_encoder_->vit_;
  vit.pos_embed_.add_(1.0);
  EXPECT_TRUE(torch::allclose(vit.forward(images), expected, 1e-5, 1e-6));
  // ... and refresh recomputes it from the source's new values.
  s->obs_encoder_->vit_->pos_embed_.mul_(0.5);
  refresh_inference_copy(copy, s);
  EXPECT_TRUE(torch::allclose(vit.forward(images), s->obs_encoder_->vit_->forward(images), 1e-5, 1e-6));
  EXPECT_FALSE(torch::allclose(vit.forward(images), expected, 1e-3, 1e-3));
}

TEST(StudentStepGraph, ProjectedObservationsEqualTheUpdateLoop) {
  torch::manual_seed(12);
  StudentModel s(testing::tiny_student_options());
  StudentStepGraphOptions o;
  o.batch = 2;
  o.projected_obs = true;
  StudentStepGraph step(s, o, torch::kCPU);
  const auto obs = torch::randn({2, 6, s->options.memory.obs_dim});
  const auto inputs = step.project(obs);
  step.reset(s->init_memory(2));
  torch::NoGradGuard no_grad;
  auto m = s->init_memory(2);
  for (int64_t t = 0; t < 6; ++t) {
    m = s->update(m, obs.select(1, t));
    EXPECT_TRUE(torch::allclose(step.step(inputs.select(1, t)), m, 1e-5, 1e-6)) << t;
  }
  StudentStepGraphOptions bad = o;
  bad.encode_frame = true;
  EXPECT_THROW(StudentStepGraph(s, bad, torch::kCPU), c10::Error);
}

// bf16 weights on CUDA: graph == eager on the same copy; both within bf16 tolerance of the fp32
// model; the rollout returns fp32 memories.
TEST(StudentStepGraph, Bf16WeightsWithinToleranceOfFp32_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(13);
  StudentModelOptions mo = testing::tiny_student_options();
  mo.memory.dim = 64;  // widths like precision_cuda_test's
  mo.decoder.memory_dim = 64;
  StudentModel s(mo);
  s->to(torch::kCUDA);
  const auto f = torch::TensorOptions().device(torch::kCUDA);
  const auto images = torch::randn({2, 8, 3, 28, 28}, f), odom = torch::randn({2, 8, 7}, f);
  const auto goals = torch::randn({2, 3, 3, 28, 28}, f);
  StudentStepGraphOptions o;
  o.batch = 2;
  o.encode_frame = true;
  o.queries = 3;
  StudentStepGraph graphed(s, o, torch::kCUDA);  // bf16 + bf16_weights are the defaults
  o.use_graph = false;
  StudentStepGraph eager(s, o, torch::kCUDA);
  ASSERT_TRUE(graphed.graphed());
  EXPECT_EQ(graphed.runner()->parameters().front().scalar_type(), torch::kBFloat16);
  EXPECT_EQ(s->parameters().front().scalar_type(), torch::kFloat32);  // masters untouched
  EXPECT_TRUE(kinaema_of(graphed.runner())->gate_->hidden_fused());
  graphed.reset(s->init_memory(2));
  eager.reset(s->init_memory(2));
  torch::NoGradGuard no_grad;
  auto m = s->init_memory(2);
  for (int64_t t = 0; t < 8; ++t) {
    const auto a = graphed.step(images.select(1, t), odom.select(1, t), goals).clone();
    const auto b = eager.step(images.select(1, t), odom.select(1, t), goals).clone();
    EXPECT_TRUE(torch::allclose(a.to(torch::kFloat), b.to(torch::kFloat), 1e-3, 1e-3)) << t;
    m = s->update(m, s->obs_encoder_->forward(images.select(1, t), odom.select(1, t)));
  }
  EXPECT_LT(rel_error(graphed.memory(), m), 5e-2);                                // the memory after 8 recurrent steps
  const auto pose = graphed.step(images.select(1, 0), odom.select(1, 0), goals);  // one more step
  m = s->update(m, s->obs_encoder_->forward(images.select(1, 0), odom.select(1, 0)));
  EXPECT_LT(rel_error(pose, s->decode(m, goals)), 5e-2);  // the decoded poses

  const auto obs = torch::randn({2, 10, mo.memory.obs_dim}, f);
  StudentRollout rollout(s, torch::kCUDA, /*bf16=*/true);
  const auto traj = rollout.run(obs, s->init_memory(2));
  auto ref = s->init_memory(2);
  for (int64_t t = 0; t < 10; ++t) ref = s->update(ref, obs.select(1, t));
  EXPECT_EQ(traj.back().scalar_type(), torch::kFloat32);
  EXPECT_LT(rel_error(traj.back(), ref), 5e-2);
}

}  // namespace
}  // namespace chimera::models
