// The benchmarks' ATen op counter (trainer/bench/op_counter.h): hand-countable programs.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/linear.h"
#include "trainer/bench/op_counter.h"

namespace chimera::bench {
namespace {

TEST(OpCounter, CountsTopLevelCallsByName) {
  const auto a = torch::ones({4}), b = torch::ones({4});
  OpCounter counter;
  auto c = a + b;  // aten::add
  c = c * b;       // aten::mul
  c = c + a;       // aten::add
  const OpCounts n = counter.counts();
  EXPECT_EQ(n.top_level, 3);
  EXPECT_EQ(n.top_names.at("aten::add"), 2);
  EXPECT_EQ(n.top_names.at("aten::mul"), 1);
  EXPECT_EQ(n.syncs, 0);
  EXPECT_EQ(n.backward_nodes, 0);
  EXPECT_GE(n.ops, n.top_level);
  EXPECT_EQ(n.top_summary(1), "aten::add x2");
}

TEST(OpCounter, ItemIsOneSyncEvenThoughItCallsLocalScalarDense) {
  const auto a = torch::ones({3});
  OpCounter counter;
  const double s = a.sum().item<double>();
  const OpCounts n = counter.counts();
  EXPECT_DOUBLE_EQ(s, 3.0);
  EXPECT_EQ(n.syncs, 1);  // aten::item, its nested aten::_local_scalar_dense not counted again
  EXPECT_EQ(n.sync_summary(), "aten::item x1");
  EXPECT_TRUE(is_sync_op("aten::nonzero"));
  EXPECT_FALSE(is_sync_op("aten::add"));
}

TEST(OpCounter, CountsAutogradNodesAndTheOpsInsideThem) {
  const auto w = torch::ones({2}, torch::requires_grad());
  const auto x = torch::full({2}, 3.0);
  const auto loss = (w * x).sum();  // MulBackward0, SumBackward0, AccumulateGrad
  OpCounter counter;
  loss.backward();
  const OpCounts n = counter.counts();
  EXPECT_TRUE(torch::equal(w.grad(), x));
  EXPECT_GE(n.backward_nodes, 3);
  EXPECT_GT(n.in_backward, 0);
  EXPECT_LE(n.in_backward, n.ops);
}

TEST(OpCounter, DifferencesSplitPhasesAndOnlyOneCounterAtATime) {
  const auto a = torch::ones({2});
  OpCounter counter;
  auto b = a + a;
  const OpCounts first = counter.counts();
  b = b.exp();
  b = b.exp();
  const OpCounts second = counter.counts() - first;
  EXPECT_EQ(first.top_level, 1);
  EXPECT_EQ(second.top_level, 2);
  EXPECT_EQ(second.top_names.count("aten::add"), 0u);  // zero entries are dropped
  EXPECT_EQ(second.top_names.at("aten::exp"), 2);
  EXPECT_THROW(OpCounter another, c10::Error);
}

TEST(OpCounter, KernelsAreTheInnermostOpsOtherThanViews) {
  const auto a = torch::ones({2, 3}), b = torch::ones({3, 2});
  OpCounter counter;
  auto c = a.t();        // aten::t: a view, no kernel
  c = c.reshape({6});        // t() is not contiguous: reshape clones it (one copy_)
  auto d = torch::mm(a, b);  // one kernel (the allocation nested inside it is no kernel)
  const OpCounts n = counter.counts();
  EXPECT_EQ(n.kernel_names.count("aten::t"), 0u);
  EXPECT_EQ(n.kernel_names.at("aten::mm"), 1);
  EXPECT_EQ(n.kernel_names.at("aten::copy_"), 1);  // reshape of a transposed tensor: clone -> copy_
  EXPECT_EQ(n.kernels, 2);
  EXPECT_EQ(n.kernel_summary(1), "aten::copy_ x1");  // ties keep name order
  EXPECT_TRUE(is_metadata_op("aten::view"));
  EXPECT_FALSE(is_metadata_op("aten::mm"));
  EXPECT_EQ(d.sum().item<float>(), 12.0f);
}

// Why models::Linear exists: on a 3-D input LibTorch's C++ torch::nn::Linear runs matmul and a
// separate bias add_; ours runs at::linear, one addmm (the same values).
TEST(OpCounter, ModelsLinearIsOneAddmmWhereTorchNnLinearAddsTheBiasSeparately) {
  torch::manual_seed(0);
  models::Linear ours(torch::nn::LinearOptions(8, 16));
  torch::nn::Linear plain(torch::nn::LinearOptions(8, 16));
  {
    torch::NoGradGuard no_grad;
    plain->weight.copy_(ours->weight);
    plain->bias.copy_(ours->bias);
  }
  const auto x = torch::randn({2, 5, 8});
  torch::Tensor a, b;
  OpCounts n_ours, n_plain;
  {
    OpCounter counter;
    a = ours(x);
    n_ours = counter.counts();
  }
  {
    OpCounter counter;
    b = plain(x);
    n_plain = counter.counts();
  }
  EXPECT_TRUE(torch::allclose(a, b, 1e-5, 1e-6));
  EXPECT_EQ(n_ours.top_names.at("aten::linear"), 1);
  EXPECT_EQ(n_plain.top_names.count("aten::linear"), 0u);
  EXPECT_EQ(n_plain.top_names.at("aten::matmul"), 1);
  EXPECT_EQ(n_plain.top_names.at("aten::add_"), 1);
  EXPECT_NE(ours->as<torch::nn::Linear>(), nullptr);  // code that looks for torch::nn::Linear finds ours
}

TEST(OpCounter, CountsNothingAfterItStops) {
  const auto a = torch::ones({2});
  { OpCounter counter; }
  auto b = a + a;
  OpCounter counter;
  EXPECT_EQ(counter.counts().ops, 0);
  b = b + a;
  EXPECT_EQ(counter.counts().top_level, 1);
}

}  // namespace
}  // namespace chimera::bench
