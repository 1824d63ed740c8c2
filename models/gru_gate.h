#pragma once
// Kinaema's shared gate: a stack of GRU cells whose weights are shared by all memory slots.
// Every cell takes the previous memory M_{t-1,b} as its hidden state; cell 1 takes the
// transformer output of slot b as input, cell k+1 the output of cell k; the last cell's
// output is M_{t,b}. The parameter count does not depend on the number of slots.
//   input (N, E), hidden (N, E) -> (N, E)      (N = batch * slots)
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

  GruGateOptions options;
  torch::nn::ModuleList cells_{nullptr};  // "cells.{k}" GRUCell(E, E)
};
TORCH_MODULE(GruGate);

}  // namespace chimera::models
