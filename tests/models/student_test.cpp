// Kinaema student: shapes, statelessness of the update (O(1) in t), the shared GRU gate.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/model_stats.h"
#include "models/student_model.h"
#include "tests/models/measured_flops.h"
#include "tests/models/tiny_models.h"

namespace chimera::models {
namespace {

using testing::tiny_kinaema_options;
using testing::tiny_student_options;

TEST(ObservationEncoder, TinyShapesAndLayout) {
  torch::manual_seed(0);
  ObservationEncoder enc(testing::tiny_obs_options());
  EXPECT_EQ(enc->options.out_dim(), 4 * 4 + 4);
  auto images = torch::randn({2, 3, 3, 28, 28}), odom = torch::randn({2, 3, 7});
  auto seq = enc->encode_sequence(images, odom);
  ASSERT_EQ(seq.sizes(), (std::vector<int64_t>{2, 3, 20}));
  // Layout: [patches x proj (16) | odometry (4)]; odometry only moves the last 4 values.
  auto odom2 = odom.clone();
  odom2.add_(1.0);
  auto seq2 = enc->encode_sequence(images, odom2);
  EXPECT_TRUE(torch::allclose(seq.narrow(2, 0, 16), seq2.narrow(2, 0, 16)));
  EXPECT_FALSE(torch::allclose(seq.narrow(2, 16, 4), seq2.narrow(2, 16, 4)));
  // Batched sequence encoding = per-frame encoding.
  EXPECT_TRUE(torch::allclose(seq[1][2], enc->forward(images[1][2].unsqueeze(0), odom[1][2].unsqueeze(0))[0], 1e-5, 1e-6));
}

TEST(ObservationEncoder, PaperWidthIs4160) {
  ObservationEncoderOptions o;
  EXPECT_EQ(o.out_dim(), 64 * 64 + 64);
}

TEST(Kinaema, TinyShapes) {
  torch::manual_seed(0);
  Kinaema k(tiny_kinaema_options());
  auto m = k->init_memory(3);
  ASSERT_EQ(m.sizes(), (std::vector<int64_t>{3, 4, 32}));
  EXPECT_TRUE(torch::allclose(m[0], k->memory0_) && torch::allclose(m[2], k->memory0_));
  auto m1 = k->update(m, torch::randn({3, 20}));
  EXPECT_EQ(m1.sizes(), m.sizes());
  EXPECT_FALSE(torch::allclose(m1, m));
  EXPECT_THROW(k->update(m, torch::randn({3, 21})), c10::Error);
  EXPECT_THROW(k->update(torch::randn({3, 5, 32}), torch::randn({3, 20})), c10::Error);
}

TEST(Kinaema, CorrectionMatchesConcatenatedLinear) {
  // The split computation equals Linear([M + e, õ]) of DESIGN.md: check via a 1-layer model
  // whose blocks and gate are bypassed by comparing against a manual forward.
  torch::manual_seed(5);
  Kinaema k(tiny_kinaema_options());
  k->to(torch::kDouble);
  auto m = torch::randn({2, 4, 32}, torch::kDouble), o = torch::randn({2, 20}, torch::kDouble);
  auto x = k->correction_(torch::cat({m + k->slot_embed_, o.unsqueeze(1).expand({2, 4, 20})}, 2));
  for (const auto& block : *k->blocks_) x = block->as<TransformerBlock>()->forward(x);
  x = k->norm_(x);
  auto expected = k->gate_(x.reshape({8, 32}), m.reshape({8, 32})).view({2, 4, 32});
  EXPECT_TRUE(torch::allclose(k->update(m, o), expected, 1e-10, 1e-12));
}

TEST(Kinaema, UpdateIsStatelessAndConstantSize) {
  // The update sees only (M_{t-1}, õ_t): after a 60-step rollout, the same inputs give the same
  // output as on a fresh module; memory and parameters keep their sizes (O(1) in t).
  torch::manual_seed(1);
  Kinaema k(tiny_kinaema_options());
  torch::NoGradGuard g;
  const int64_t params = count_parameters(*k);
  auto probe_m = torch::randn({2, 4, 32}), probe_o = torch::randn({2, 20});
  auto before = k->update(probe_m, probe_o);
  auto m = k->init_memory(2);
  for (int t = 0; t < 60; ++t) {
    m = k->update(m, torch::randn({2, 20}));
    ASSERT_EQ(m.sizes(), (std::vector<int64_t>{2, 4, 32}));
  }
  EXPECT_TRUE(torch::equal(k->update(probe_m, probe_o), before));
  EXPECT_EQ(count_parameters(*k), params);
  EXPECT_TRUE(k->buffers().empty());
}

TEST(Kinaema, UpdateFlopsAreWhatTheUpdateRunsAndGrowLinearlyWithTheSequence) {
  // The analytic cost (models/model_stats.h) against the matmuls a rollout actually runs: one
  // update costs exactly kinaema_update_flops, and T updates T times that (O(1) per step, T = 3 and
  // T = 7 measured, not assumed). Batch 1: the estimates are per sequence.
  torch::manual_seed(3);
  Kinaema k(tiny_kinaema_options());
  torch::NoGradGuard no_grad;
  auto rollout = [&](int64_t steps) {
    return testing::measured_matmul_flops([&] {
      auto m = k->init_memory(1);
      for (int64_t t = 0; t < steps; ++t) m = k->update(m, torch::randn({1, k->options.obs_dim}));
    });
  };
  const double per_step = kinaema_update_flops(k->options);
  EXPECT_GT(per_step, 0);
  EXPECT_DOUBLE_EQ(rollout(1), per_step);
  EXPECT_DOUBLE_EQ(rollout(3), 3 * per_step);
  EXPECT_DOUBLE_EQ(rollout(7), 7 * per_step);
  // At paper size the three blocks dominate, the correction and the gates add the rest.
  KinaemaOptions paper;
  const double blocks = 3 * transformer_block_flops(3072, 20, 4.0);
  EXPECT_DOUBLE_EQ(kinaema_update_flops(paper),
                   blocks + 2.0 * 20 * 3072 * 3072 + 2.0 * 4160 * 3072 + 3 * 2 * (2.0 * 20 * 3072 * 9216));
}

TEST(GruGate, SharedAcrossSlotsAndHandChecked) {
  // The gate's parameters do not depend on B: Kinaema with 20 and 40 slots differ only by
  // memory0 + slot_embed (2 * 20 * E values).
  KinaemaOptions a = tiny_kinaema_options(), b = tiny_kinaema_options();
  a.slots = 20;
  b.slots = 40;
  Kinaema ka(a), kb(b);
  EXPECT_EQ(count_parameters(*ka->gate_), count_parameters(*kb->gate_));
  EXPECT_EQ(count_parameters(*kb) - count_parameters(*ka), 2 * 20 * 32);
  // Paper size: 3 GRUCells(3072, 3072): 3 * (2 * 3*3072*3072 + 2 * 3*3072) = 169,924,608.
  GruGate gate(GruGateOptions{3072, 3});
  EXPECT_EQ(count_parameters(*gate), 169924608);
}

TEST(GruGate, EveryCellTakesThePreviousMemoryAsHidden) {
  torch::manual_seed(2);
  GruGate gate(GruGateOptions{8, 3});
  auto x = torch::randn({5, 8}), h = torch::randn({5, 8});
  auto expected = x;
  for (const auto& cell : *gate->cells_) expected = cell->as<torch::nn::GRUCell>()->forward(expected, h);
  EXPECT_TRUE(torch::allclose(gate(x, h), expected));
  // A single GRUCell with the same hidden state by hand: h' = (1 - z) * n + z * h.
  auto c = gate->cells_->ptr(0)->as<torch::nn::GRUCell>();
  auto gi = torch::nn::functional::linear(x, c->weight_ih, c->bias_ih).chunk(3, 1);
  auto gh = torch::nn::functional::linear(h, c->weight_hh, c->bias_hh).chunk(3, 1);
  auto r = torch::sigmoid(gi[0] + gh[0]), z = torch::sigmoid(gi[1] + gh[1]);
  auto n = torch::tanh(gi[2] + r * gh[2]);
  EXPECT_TRUE(torch::allclose(c->forward(x, h), (1 - z) * n + z * h, 1e-5, 1e-6));
}

TEST(StudentModel, TinyEndToEndShapes) {
  torch::manual_seed(3);
  StudentModel s(tiny_student_options());
  auto obs = s->encode_frames(torch::randn({2, 5, 3, 28, 28}), torch::randn({2, 5, 7}));
  ASSERT_EQ(obs.sizes(), (std::vector<int64_t>{2, 5, 20}));
  auto m = s->init_memory(2);
  for (int t = 0; t < 5; ++t) m = s->update(m, obs.select(1, t));
  auto goals = torch::randn({2, 3, 3, 28, 28});
  auto pose = s->decode(m, goals);
  ASSERT_EQ(pose.sizes(), (std::vector<int64_t>{2, 3, 12}));
  EXPECT_TRUE(torch::allclose(s->decode_tokens(m, s->encode_goals(goals)), pose));
  pose.abs().sum().backward();
  for (const auto& p : s->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
  }
  // Breakdown by submodule sums to the total.
  int64_t sum = 0;
  for (const auto& entry : parameter_breakdown(*s)) sum += entry.params;
  EXPECT_EQ(sum, count_parameters(*s));
  EXPECT_EQ(parameter_breakdown(*s).size(), 3u);
}

}  // namespace
}  // namespace chimera::models
