#include "models/pose_decoder.h"

#include "models/init.h"
#include "models/transformer_block.h"

namespace chimera::models {

PoseDecoderImpl::PoseDecoderImpl(const PoseDecoderOptions& o) : options(o) {
  TORCH_CHECK(o.dim > 0 && o.heads > 0 && o.dim % o.heads == 0, "PoseDecoder: heads (", o.heads,
              ") must divide dim (", o.dim, ")");
  TORCH_CHECK(o.goal_encoder.embed_dim == o.dim, "PoseDecoder: goal encoder width (", o.goal_encoder.embed_dim,
              ") must equal the decoder dim (", o.dim, ")");
  TORCH_CHECK(o.memory_dim > 0 && o.memory_dim % o.dim == 0, "PoseDecoder: memory_dim (", o.memory_dim,
              ") must be a positive multiple of dim (", o.dim, ")");
  TORCH_CHECK(o.blocks > 0 && o.head_hidden > 0 && o.out_dim > 0, "PoseDecoder: blocks, head_hidden, out_dim > 0");
  goal_encoder_ = register_module("goal_encoder", ViT(o.goal_encoder));
  norm_query_ = register_module("norm_query", make_layer_norm(o.dim));
  norm_memory_ = register_module("norm_memory", make_layer_norm(o.dim));
  cross_attn_ = register_module("cross_attn", CrossAttention(CrossAttentionOptions{o.dim, o.dim, o.heads}));
  cls_token_ = register_parameter("cls_token", torch::zeros({1, 1, o.dim}));
  trunc_normal_(cls_token_);
  blocks_ = register_module("blocks", torch::nn::ModuleList());
  for (int64_t i = 0; i < o.blocks; ++i) {
    blocks_->push_back(TransformerBlock(TransformerBlockOptions{o.dim, o.heads, o.mlp_ratio, 0.0, 1e-6}));
  }
  norm_ = register_module("norm", make_layer_norm(o.dim));
  head_ = register_module("head", Mlp(MlpOptions{o.dim, o.head_hidden, o.out_dim}));
}

MemoryTokens PoseDecoderImpl::reshape_memory(const torch::Tensor& memory, const torch::Tensor& valid, int64_t dim) {
  TORCH_CHECK(memory.dim() == 3 && memory.size(2) % dim == 0, "PoseDecoder: memory must be (B, S, k*", dim,
              "), got ", memory.sizes());
  const int64_t b = memory.size(0), s = memory.size(1), k = memory.size(2) / dim;
  MemoryTokens out;
  out.tokens = memory.reshape({b, s * k, dim});
  if (valid.defined()) {
    TORCH_CHECK(valid.dim() == 2 && valid.size(0) == b && valid.size(1) == s, "PoseDecoder: memory_valid must be (B=",
                b, ", S=", s, "), got ", valid.sizes());
    out.valid = valid.to(torch::kBool).repeat_interleave(k, 1);
  }
  return out;
}

torch::Tensor PoseDecoderImpl::encode_goals(const torch::Tensor& goal_images) {
  TORCH_CHECK(goal_images.dim() == 5, "PoseDecoder: goal_images must be (B, Q, 3, H, W), got ", goal_images.sizes());
  const int64_t b = goal_images.size(0), q = goal_images.size(1);
  auto tokens = goal_encoder_(goal_images.flatten(0, 1));  // (B*Q, P, D)
  return tokens.view({b, q, tokens.size(1), tokens.size(2)});
}

torch::Tensor PoseDecoderImpl::decode_tokens(const torch::Tensor& memory, const torch::Tensor& goal_tokens,
                                             const torch::Tensor& memory_valid) {
  TORCH_CHECK(goal_tokens.dim() == 4 && goal_tokens.size(0) == memory.size(0) && goal_tokens.size(3) == options.dim,
              "PoseDecoder: goal_tokens must be (B=", memory.size(0), ", Q, P, ", options.dim, "), got ",
              goal_tokens.sizes());
  TORCH_CHECK(memory.dim() == 3 && memory.size(2) == options.memory_dim, "PoseDecoder: memory must be (B, S, ",
              options.memory_dim, "), got ", memory.sizes());
  const int64_t b = goal_tokens.size(0), q = goal_tokens.size(1), p = goal_tokens.size(2), d = options.dim;
  const MemoryTokens mem = reshape_memory(memory, memory_valid, d);
  // All Q*P query patches of a sample attend to that sample's memory in one call.
  auto x = cross_attn_(norm_query_(goal_tokens.reshape({b, q * p, d})), norm_memory_(mem.tokens), mem.valid);
  x = x.view({b * q, p, d});
  x = torch::cat({cls_token_.expand({b * q, 1, d}).to(x.dtype()), x}, 1);  // (B*Q, 1 + P, D)
  for (const auto& block : *blocks_) x = block->as<TransformerBlock>()->forward(x);
  auto cls = norm_(x.select(1, 0));  // (B*Q, D)
  return head_(cls).view({b, q, options.out_dim});
}

torch::Tensor PoseDecoderImpl::forward(const torch::Tensor& memory, const torch::Tensor& goal_images,
                                       const torch::Tensor& memory_valid) {
  return decode_tokens(memory, encode_goals(goal_images), memory_valid);
}

}  // namespace chimera::models
