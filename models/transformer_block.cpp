#include "models/transformer_block.h"

#include "models/activation_checkpoint.h"
#include "models/init.h"

namespace chimera::models {

TransformerBlockImpl::TransformerBlockImpl(const TransformerBlockOptions& o) : options(o) {
  TORCH_CHECK(o.dim > 0 && o.heads > 0 && o.dim % o.heads == 0, "TransformerBlock: heads (", o.heads,
              ") must divide dim (", o.dim, ")");
  TORCH_CHECK(o.mlp_hidden() > 0, "TransformerBlock: mlp_ratio must be > 0, got ", o.mlp_ratio);
  norm1_ = register_module("norm1", make_layer_norm(o.dim, o.ln_eps));
  attn_ = register_module("attn", SelfAttention(SelfAttentionOptions{o.dim, o.heads, true}));
  if (o.layerscale_init > 0) ls1_ = register_module("ls1", LayerScale(LayerScaleOptions{o.dim, o.layerscale_init}));
  norm2_ = register_module("norm2", make_layer_norm(o.dim, o.ln_eps));
  mlp_ = register_module("mlp", Mlp(MlpOptions{o.dim, o.mlp_hidden(), o.dim}));
  if (o.layerscale_init > 0) ls2_ = register_module("ls2", LayerScale(LayerScaleOptions{o.dim, o.layerscale_init}));
}

torch::Tensor TransformerBlockImpl::forward(const torch::Tensor& x, const AttentionMask& mask) {
  if (!checkpoint_) return block(x, mask);
  const auto params = parameters();
  if (!checkpoint_active({x}, params)) return block(x, mask);
  // The mask tensors are captured (they stay alive anyway); only x is an input of the node.
  return checkpoint1([this, mask](const std::vector<torch::Tensor>& in) { return block(in[0], mask); }, {x}, params);
}

torch::Tensor TransformerBlockImpl::block(const torch::Tensor& x, const AttentionMask& mask) {
  auto a = attn_->forward(norm1_(x), mask);
  auto y = x + (ls1_ ? ls1_(a) : a);
  auto m = mlp_(norm2_(y));
  return y + (ls2_ ? ls2_(m) : m);
}

}  // namespace chimera::models
