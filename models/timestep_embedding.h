#pragma once
// Sinusoidal timestep embedding (Vaswani et al.): defined for any step, so it extrapolates
// past the training length.  emb[..., i]       = sin(t / base^(2i/D)),  i < D/2
//                            emb[..., D/2 + i] = cos(t / base^(2i/D))
//   steps (...) any numeric dtype -> (..., D) float
#include <torch/torch.h>

namespace chimera::models {

torch::Tensor sinusoidal_embedding(const torch::Tensor& steps, int64_t dim, double base = 10000.0);

}  // namespace chimera::models
