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
  TORCH_CHECK(!(folded_ && is_training()), "TransformerBlock: a block with folded LayerScale is for inference only");
  const bool scale = ls1_ && !folded_;
  auto a = attn_->forward(norm1_(x), mask);
  auto y = x + (scale ? ls1_(a) : a);
  auto m = mlp_(norm2_(y));
  return y + (scale ? ls2_(m) : m);
}

void TransformerBlockImpl::fold_layer_scale_from(const TransformerBlockImpl& source) {
  if (!ls1_) return;
  TORCH_CHECK(source.ls1_ && source.ls2_, "TransformerBlock: fold source has no LayerScale");
  torch::NoGradGuard no_grad;
  auto fold = [](Linear& dst, const Linear& src, const torch::Tensor& gamma) {
    dst->weight.copy_(src->weight * gamma.unsqueeze(1));  // W (out, in): row o scaled by gamma_o
    dst->bias.copy_(src->bias * gamma);
  };
  fold(attn_->proj_, source.attn_->proj_, source.ls1_->gamma_);
  fold(mlp_->fc2_, source.mlp_->fc2_, source.ls2_->gamma_);
  folded_ = true;
}

}  // namespace chimera::models
