#pragma once
// Kinaema's shared gate: a stack of GRU cells whose weights are shared by all memory slots.
// Every cell takes the previous memory M_{t-1,b} as its hidden state; cell 1 takes the
// transformer output of slot b as input, cell k+1 the output of cell k; the last cell's
// output is M_{t,b}. The parameter count does not depend on the number of slots.
//   input (N, E), hidden (N, E) -> (N, E)      (N = batch * slots)
//
// Fused hidden products (inference): since every cell reads the same hidden state, the L
// hidden-side products h W_hh,k^T (each already [r, z, n] in one (3E, E) matrix) are one
// batched matmul (L, N, 3E) when fuse_hidden_weights() has laid the cells' weight_hh / bias_hh
// out as views of one (L, 3E, E) / (L, 3E) tensor. The input-side products cannot be fused
// across cells (cell k+1's input is cell k's output); each is one (3E, E) matmul already.
// Parameter names, shapes and values are unchanged. The fused path runs only with grad mode
// off and while the views are intact (module->to() or replaced parameters break them; forward
// then falls back to the cells one by one, same math).
#include <torch/torch.h>

namespace chimera::models {

struct GruGateOptions {
  int64_t dim = 3072;
  int64_t layers = 3;
};

class GruGateImpl : public torch::nn::Module {
 public:
  explicit GruGateImpl(const GruGateOptions& options);
  torch::Tensor forward(const torch::Tensor& input, const torch::Tensor& hidden);

  // Re-lays every cell's weight_hh / bias_hh as a view of one stacked tensor (values, names,
  // device and dtype unchanged; in-place updates keep working). For inference copies of a model:
  // a checkpoint saved from a fused module would store the stacked storage for each view.
  void fuse_hidden_weights();
  // True while the cells' weight_hh / bias_hh are still the views of the stacked tensors.
  bool hidden_fused() const;

  GruGateOptions options;
  torch::nn::ModuleList cells_{nullptr};  // "cells.{k}" GRUCell(E, E)

 private:
  torch::Tensor forward_cells(const torch::Tensor& input, const torch::Tensor& hidden);
  torch::Tensor forward_fused(const torch::Tensor& input, const torch::Tensor& hidden);
  torch::nn::GRUCellImpl& cell(size_t k) { return *cells_[k]->as<torch::nn::GRUCell>(); }

  torch::Tensor w_hh_;  // (L, 3E, E) stacked weight_hh (not a parameter: the cells own the views)
  torch::Tensor b_hh_;  // (L, 3E) stacked bias_hh
};
TORCH_MODULE(GruGate);

}  // namespace chimera::models
