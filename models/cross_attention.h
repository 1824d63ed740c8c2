#pragma once
// Multi-head cross-attention: queries from x, keys/values from a memory.
//   x (N, Lq, D), memory (N, Lk, Dkv), key_valid (N, Lk) bool or undefined -> (N, Lq, D)
// No normalisation and no residual here: callers decide (the pose decoder has none).
#include <torch/torch.h>

#include "models/linear.h"

#include "models/attention.h"

namespace chimera::models {

struct CrossAttentionOptions {
  int64_t dim = 0;     // query / output width
  int64_t kv_dim = 0;  // memory width (0 = dim)
  int64_t heads = 1;
};

class CrossAttentionImpl : public torch::nn::Module {
 public:
  explicit CrossAttentionImpl(const CrossAttentionOptions& options);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& memory,
                        const torch::Tensor& key_valid = {});

  CrossAttentionOptions options;
  Linear q_{nullptr};     // D -> D
  Linear kv_{nullptr};    // Dkv -> 2D, output laid out (2, H, Dh)
  Linear proj_{nullptr};  // D -> D
};
TORCH_MODULE(CrossAttention);

}  // namespace chimera::models
