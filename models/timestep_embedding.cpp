#include "models/timestep_embedding.h"

#include <cmath>

namespace chimera::models {

torch::Tensor sinusoidal_embedding(const torch::Tensor& steps, int64_t dim, double base) {
  TORCH_CHECK(dim > 0 && dim % 2 == 0, "sinusoidal_embedding: dim must be even and > 0, got ", dim);
  const int64_t half = dim / 2;
  auto opts = torch::TensorOptions().dtype(torch::kFloat).device(steps.device());
  auto freqs = torch::exp(torch::arange(half, opts) * (-std::log(base) * 2.0 / static_cast<double>(dim)));
  auto angles = steps.to(torch::kFloat).unsqueeze(-1) * freqs;  // (..., D/2)
  return torch::cat({torch::sin(angles), torch::cos(angles)}, -1);
}

}  // namespace chimera::models
