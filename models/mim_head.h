#pragma once
// The teacher's masked-image-modelling head: a second decoder that reconstructs the masked
// patches of a query image from the (masked) goal-encoder tokens and the teacher's memory.
//   x    = masked goal tokens (the teacher decoder's goal encoder run with mask_token)
//   x    = x + cross_attn(norm_query(x), norm_memory(memory tokens))   (memory reshaped as in PoseDecoder)
//   x    = blocks.{i}(x) -> norm -> pred: Linear(D -> patch_size^2 * 3) per patch
//   memory (B, S, Em), tokens (B, Q, P, D) -> (B, Q, P, patch_size^2 * 3)   (pixel order: models::patchify)
// The loss (models::mim_loss) is L2 on per-patch normalised pixels over masked patches only.
#include <torch/torch.h>

#include "models/linear.h"

#include "models/cross_attention.h"

namespace chimera::models {

struct MimHeadOptions {
  int64_t dim = 384;
  int64_t memory_dim = 3072;
  int64_t heads = 6;
  double mlp_ratio = 4.0;
  int64_t blocks = 2;
  int64_t patch_size = 14;
  int64_t channels = 3;
};

class MimHeadImpl : public torch::nn::Module {
 public:
  explicit MimHeadImpl(const MimHeadOptions& options);
  torch::Tensor forward(const torch::Tensor& memory, const torch::Tensor& goal_tokens,
                        const torch::Tensor& memory_valid = {});

  MimHeadOptions options;
  torch::nn::LayerNorm norm_query_{nullptr}, norm_memory_{nullptr};
  CrossAttention cross_attn_{nullptr};
  torch::nn::ModuleList blocks_{nullptr};
  torch::nn::LayerNorm norm_{nullptr};
  Linear pred_{nullptr};
};
TORCH_MODULE(MimHead);

// A random patch mask with exactly round(ratio * patches) masked patches per row (at least 1,
// at most patches - 1), drawn with the global torch RNG.   -> (rows, patches) bool, true = masked
torch::Tensor random_patch_mask(int64_t rows, int64_t patches, double ratio, const torch::Device& device = torch::kCPU);

}  // namespace chimera::models
