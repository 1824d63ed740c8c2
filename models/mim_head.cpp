#include "models/mim_head.h"

#include <algorithm>
#include <cmath>

#include "models/init.h"
#include "models/pose_decoder.h"
#include "models/transformer_block.h"

namespace chimera::models {

MimHeadImpl::MimHeadImpl(const MimHeadOptions& o) : options(o) {
  TORCH_CHECK(o.dim > 0 && o.heads > 0 && o.dim % o.heads == 0, "MimHead: heads (", o.heads, ") must divide dim (",
              o.dim, ")");
  TORCH_CHECK(o.memory_dim > 0 && o.memory_dim % o.dim == 0, "MimHead: memory_dim (", o.memory_dim,
              ") must be a positive multiple of dim (", o.dim, ")");
  TORCH_CHECK(o.blocks > 0 && o.patch_size > 0 && o.channels > 0, "MimHead: blocks, patch_size, channels > 0");
  norm_query_ = register_module("norm_query", make_layer_norm(o.dim));
  norm_memory_ = register_module("norm_memory", make_layer_norm(o.dim));
  cross_attn_ = register_module("cross_attn", CrossAttention(CrossAttentionOptions{o.dim, o.dim, o.heads}));
  blocks_ = register_module("blocks", torch::nn::ModuleList());
  for (int64_t i = 0; i < o.blocks; ++i) {
    blocks_->push_back(TransformerBlock(TransformerBlockOptions{o.dim, o.heads, o.mlp_ratio, 0.0, 1e-6}));
  }
  norm_ = register_module("norm", make_layer_norm(o.dim));
  pred_ = register_module("pred", make_linear(o.dim, o.patch_size * o.patch_size * o.channels));
}

torch::Tensor MimHeadImpl::forward(const torch::Tensor& memory, const torch::Tensor& goal_tokens,
                                   const torch::Tensor& memory_valid) {
  TORCH_CHECK(goal_tokens.dim() == 4 && goal_tokens.size(0) == memory.size(0) && goal_tokens.size(3) == options.dim,
              "MimHead: goal_tokens must be (B=", memory.size(0), ", Q, P, ", options.dim, "), got ", goal_tokens.sizes());
  TORCH_CHECK(memory.dim() == 3 && memory.size(2) == options.memory_dim, "MimHead: memory must be (B, S, ",
              options.memory_dim, "), got ", memory.sizes());
  const int64_t b = goal_tokens.size(0), q = goal_tokens.size(1), p = goal_tokens.size(2), d = options.dim;
  const MemoryTokens mem = PoseDecoderImpl::reshape_memory(memory, memory_valid, d);
  auto x = goal_tokens.reshape({b, q * p, d});
  x = x + cross_attn_(norm_query_(x), norm_memory_(mem.tokens), mem.valid);
  x = x.view({b * q, p, d});
  for (const auto& block : *blocks_) x = block->as<TransformerBlock>()->forward(x);
  return pred_(norm_(x)).view({b, q, p, pred_->options.out_features()});
}

torch::Tensor random_patch_mask(int64_t rows, int64_t patches, double ratio, const torch::Device& device) {
  TORCH_CHECK(rows >= 0 && patches >= 2, "random_patch_mask: need rows >= 0 and patches >= 2, got ", rows, ", ",
              patches);
  TORCH_CHECK(ratio > 0.0 && ratio < 1.0, "random_patch_mask: ratio must be in (0, 1), got ", ratio);
  const int64_t masked =
      std::clamp<int64_t>(static_cast<int64_t>(std::llround(ratio * static_cast<double>(patches))), 1, patches - 1);
  auto noise = torch::rand({rows, patches}, torch::TensorOptions().device(device));
  auto rank = noise.argsort(/*dim=*/1, /*descending=*/false).argsort(1, false);  // rank of each patch's noise in its row
  return rank < masked;
}

}  // namespace chimera::models
