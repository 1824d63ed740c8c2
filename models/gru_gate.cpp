#include "models/gru_gate.h"

namespace chimera::models {

GruGateImpl::GruGateImpl(const GruGateOptions& o) : options(o) {
  TORCH_CHECK(o.dim > 0 && o.layers > 0, "GruGate: dim and layers must be > 0, got ", o.dim, ", ", o.layers);
  cells_ = register_module("cells", torch::nn::ModuleList());
  for (int64_t k = 0; k < o.layers; ++k) cells_->push_back(torch::nn::GRUCell(o.dim, o.dim));
}

torch::Tensor GruGateImpl::forward(const torch::Tensor& input, const torch::Tensor& hidden) {
  TORCH_CHECK(input.dim() == 2 && input.sizes() == hidden.sizes() && input.size(1) == options.dim,
              "GruGate: input and hidden must both be (N, ", options.dim, "), got ", input.sizes(), " and ",
              hidden.sizes());
  torch::Tensor x = input;
  for (const auto& cell : *cells_) x = cell->as<torch::nn::GRUCell>()->forward(x, hidden);
  return x;
}

}  // namespace chimera::models
