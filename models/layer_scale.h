#pragma once
// LayerScale (DINOv2 `ls1.gamma`): per-channel learned scale, x (..., D) * gamma (D).
#include <torch/torch.h>

namespace chimera::models {

struct LayerScaleOptions {
  int64_t dim = 0;
  double init = 1.0;
};

class LayerScaleImpl : public torch::nn::Module {
 public:
  explicit LayerScaleImpl(const LayerScaleOptions& options);
  torch::Tensor forward(const torch::Tensor& x) { return x * gamma_; }  // (..., D) -> (..., D)

  torch::Tensor gamma_;  // (D)
};
TORCH_MODULE(LayerScale);

}  // namespace chimera::models
