// models/gru_gate.h: the fused hidden products (one batched matmul for every cell's [r, z, n]
// hidden weights) equal the cells run one by one; parameter names, shapes and values are
// unchanged by fusing; training (grad mode) and broken views fall back to the cells.
// Tolerances: fp32 on CPU 1e-6 (only the matmul's summation order differs).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/gru_gate.h"
#include "tests/models/cuda_test_util.h"

namespace chimera::models {
namespace {

// The old formulation: torch::nn::GRUCell after GRUCell, every one with hidden = `hidden`.
torch::Tensor cells_one_by_one(GruGate& g, const torch::Tensor& input, const torch::Tensor& hidden) {
  torch::NoGradGuard no_grad;
  torch::Tensor x = input;
  for (const auto& cell : *g->cells_) x = cell->as<torch::nn::GRUCell>()->forward(x, hidden);
  return x;
}

std::map<std::string, torch::Tensor> snapshot(const torch::nn::Module& m) {
  std::map<std::string, torch::Tensor> out;
  for (const auto& item : m.named_parameters()) out[item.key()] = item.value().detach().clone();
  return out;
}

TEST(GruGate, FusedHiddenProductsEqualTheCells) {
  torch::manual_seed(0);
  GruGate g(GruGateOptions{16, 3});
  const auto input = torch::randn({5, 16}), hidden = torch::randn({5, 16});
  const auto before = snapshot(*g);
  const auto expected = cells_one_by_one(g, input, hidden);
  EXPECT_FALSE(g->hidden_fused());
  g->fuse_hidden_weights();
  ASSERT_TRUE(g->hidden_fused());
  const auto after = snapshot(*g);
  ASSERT_EQ(after.size(), before.size());  // same names, shapes and values
  for (const auto& [name, value] : before) {
    ASSERT_TRUE(after.count(name)) << name;
    EXPECT_TRUE(torch::equal(after.at(name), value)) << name;
  }
  torch::NoGradGuard no_grad;
  const auto fused = g(input, hidden);
  EXPECT_TRUE(torch::allclose(fused, expected, 1e-6, 1e-6)) << (fused - expected).abs().max().item<float>();
}

TEST(GruGate, InPlaceUpdatesReachTheFusedWeights) {
  torch::manual_seed(1);
  GruGate g(GruGateOptions{8, 2});
  g->fuse_hidden_weights();
  {
    torch::NoGradGuard no_grad;  // what an optimizer step or a checkpoint load does
    for (auto& p : g->parameters()) p.mul_(0.5).add_(0.01);
  }
  ASSERT_TRUE(g->hidden_fused());
  const auto input = torch::randn({3, 8}), hidden = torch::randn({3, 8});
  torch::NoGradGuard no_grad;
  EXPECT_TRUE(torch::allclose(g(input, hidden), cells_one_by_one(g, input, hidden), 1e-6, 1e-6));
}

TEST(GruGate, TrainingAndBrokenViewsFallBackToTheCells) {
  torch::manual_seed(2);
  GruGate g(GruGateOptions{8, 2});
  g->fuse_hidden_weights();
  const auto input = torch::randn({3, 8}), hidden = torch::randn({3, 8});
  // Grad mode: the cells' own autograd path, gradients reach every weight_hh.
  const auto out = g(input, hidden);
  EXPECT_TRUE(torch::equal(out.detach(), cells_one_by_one(g, input, hidden)));
  out.sum().backward();
  for (const auto& cell : *g->cells_) {
    const auto& w = cell->as<torch::nn::GRUCell>()->weight_hh;
    ASSERT_TRUE(w.grad().defined());
    EXPECT_GT(w.grad().abs().sum().item<double>(), 0.0);
  }
  // to() gives every parameter new storage: no longer fused, same numbers.
  g->to(torch::kDouble);
  EXPECT_FALSE(g->hidden_fused());
  torch::NoGradGuard no_grad;
  const auto in64 = input.to(torch::kDouble), h64 = hidden.to(torch::kDouble);
  EXPECT_TRUE(torch::equal(g(in64, h64), cells_one_by_one(g, in64, h64)));
  g->fuse_hidden_weights();  // fusing again after to() works
  EXPECT_TRUE(g->hidden_fused());
  EXPECT_TRUE(torch::allclose(g(in64, h64), cells_one_by_one(g, in64, h64), 1e-12, 1e-12));
}

// CUDA: ATen's fused pointwise GRU kernel on the batched hidden products, fp32 and bf16.
TEST(GruGate, FusedHiddenProductsEqualTheCells_CUDA) {
  SKIP_WITHOUT_CUDA();
  torch::manual_seed(3);
  for (auto dtype : {torch::kFloat32, torch::kBFloat16}) {
    GruGate g(GruGateOptions{64, 3});
    g->to(torch::kCUDA, dtype);
    const auto f = torch::TensorOptions().device(torch::kCUDA).dtype(dtype);
    const auto input = torch::randn({20, 64}, f), hidden = torch::randn({20, 64}, f);
    const auto expected = cells_one_by_one(g, input, hidden).to(torch::kFloat);
    g->fuse_hidden_weights();
    ASSERT_TRUE(g->hidden_fused());
    torch::NoGradGuard no_grad;
    const auto fused = g(input, hidden).to(torch::kFloat);
    const double tol = dtype == torch::kFloat32 ? 1e-5 : 2e-2;  // bf16: one rounding of each product
    EXPECT_TRUE(torch::allclose(fused, expected, tol, tol))
        << dtype << " " << (fused - expected).abs().max().item<float>();
  }
}

}  // namespace
}  // namespace chimera::models
