#pragma once
// Multi-head self-attention with a fused qkv projection (DINOv2 `attn.qkv`, `attn.proj`).
//   x (N, L, D) -> (N, L, D)
#include <torch/torch.h>

#include "models/linear.h"

#include "models/attention.h"

namespace chimera::models {

struct SelfAttentionOptions {
  int64_t dim = 0;
  int64_t heads = 1;
  bool qkv_bias = true;
};

class SelfAttentionImpl : public torch::nn::Module {
 public:
  explicit SelfAttentionImpl(const SelfAttentionOptions& options);
  torch::Tensor forward(const torch::Tensor& x, const AttentionMask& mask = {});

  SelfAttentionOptions options;
  Linear qkv_{nullptr};   // D -> 3D, output laid out (3, H, Dh)
  Linear proj_{nullptr};  // D -> D
};
TORCH_MODULE(SelfAttention);

}  // namespace chimera::models
