#pragma once
// Two-layer MLP with exact GELU (DINOv2 `mlp.fc1` / `mlp.fc2`).
//   x (..., in) -> fc1 -> GELU -> fc2 -> (..., out)
#include <torch/torch.h>

#include "models/linear.h"

namespace chimera::models {

struct MlpOptions {
  int64_t in = 0;
  int64_t hidden = 0;
  int64_t out = 0;
};

class MlpImpl : public torch::nn::Module {
 public:
  explicit MlpImpl(const MlpOptions& options);
  torch::Tensor forward(const torch::Tensor& x);  // (..., in) -> (..., out)

  MlpOptions options;
  Linear fc1_{nullptr}, fc2_{nullptr};
};
TORCH_MODULE(Mlp);

}  // namespace chimera::models
