#pragma once
// Pose decoder (student and teacher alike), DESIGN.md §4.
//   memory (B, S, Em) is reshaped to (B, S*Em/D, D) decoder tokens (paper: 20x3072 -> 160x384;
//   a History Transformer's T frame tokens -> 8T tokens). Goal images go through the decoder's
//   own ViT (`goal_encoder`) -> P patch tokens each.
//   x   = cross_attn(norm_query(goal patches), norm_memory(memory tokens))     -- NO residual
//   x   = [cls_token, x]  -> blocks.{i} (pre-LN self-attention) -> norm
//   out = head(x[:, 0])   -> 12 = t (3) + R row-major (9)   (models::split_pose12 splits it)
// Q queries per memory: the queries of one memory are batched into a single cross-attention
// over that memory (keys/values computed once, never copied Q times).
#include <torch/torch.h>

#include "models/cross_attention.h"
#include "models/mlp.h"
#include "models/vit.h"

namespace chimera::models {

// Tokens a decoder attends to, with an optional validity mask (History Transformer padding).
struct MemoryTokens {
  torch::Tensor tokens;  // (B, S, Em)
  torch::Tensor valid;   // (B, S) bool, true = real token; undefined = all real
};

struct PoseDecoderOptions {
  ViTOptions goal_encoder;
  int64_t memory_dim = 3072;  // Em, a multiple of dim
  int64_t dim = 384;          // D, must equal goal_encoder.embed_dim
  int64_t blocks = 4;
  int64_t heads = 6;
  double mlp_ratio = 4.0;
  int64_t head_hidden = 384;
  int64_t out_dim = 12;
};

class PoseDecoderImpl : public torch::nn::Module {
 public:
  explicit PoseDecoderImpl(const PoseDecoderOptions& options);

  // memory (B, S, Em), goal_images (B, Q, 3, H, W), memory_valid (B, S) bool -> (B, Q, 12)
  torch::Tensor forward(const torch::Tensor& memory, const torch::Tensor& goal_images,
                        const torch::Tensor& memory_valid = {});
  // goal_images (B, Q, 3, H, W) -> (B, Q, P, D); memory-independent, so reusable across memories.
  torch::Tensor encode_goals(const torch::Tensor& goal_images);
  // memory (B, S, Em), goal_tokens (B, Q, P, D) from encode_goals -> (B, Q, 12)
  torch::Tensor decode_tokens(const torch::Tensor& memory, const torch::Tensor& goal_tokens,
                              const torch::Tensor& memory_valid = {});

  // (B, S, Em) -> (B, S*Em/dim, dim); valid (B, S) -> (B, S*Em/dim) (undefined stays undefined).
  static MemoryTokens reshape_memory(const torch::Tensor& memory, const torch::Tensor& valid, int64_t dim);

  PoseDecoderOptions options;
  ViT goal_encoder_{nullptr};
  torch::nn::LayerNorm norm_query_{nullptr}, norm_memory_{nullptr};
  CrossAttention cross_attn_{nullptr};
  torch::Tensor cls_token_;  // (1, 1, D)
  torch::nn::ModuleList blocks_{nullptr};
  torch::nn::LayerNorm norm_{nullptr};
  Mlp head_{nullptr};  // D -> head_hidden -> 12
};
TORCH_MODULE(PoseDecoder);

}  // namespace chimera::models
