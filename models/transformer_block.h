#pragma once
// Pre-LN transformer block in DINOv2 layout and names:
//   x = x + ls1(attn(norm1(x)));  x = x + ls2(mlp(norm2(x)))
// `ls1`/`ls2` (LayerScale) exist only when layerscale_init > 0.
//   x (N, L, D) -> (N, L, D)
#include <torch/torch.h>

#include "models/layer_scale.h"
#include "models/mlp.h"
#include "models/self_attention.h"

namespace chimera::models {

struct TransformerBlockOptions {
  int64_t dim = 0;
  int64_t heads = 1;
  double mlp_ratio = 4.0;
  double layerscale_init = 0.0;  // <= 0: no LayerScale
  double ln_eps = 1e-6;
  int64_t mlp_hidden() const { return static_cast<int64_t>(static_cast<double>(dim) * mlp_ratio); }
};

class TransformerBlockImpl : public torch::nn::Module {
 public:
  explicit TransformerBlockImpl(const TransformerBlockOptions& options);
  torch::Tensor forward(const torch::Tensor& x, const AttentionMask& mask = {});
  // on: training forwards store only the block input x and recompute the block in backward
  // (models/activation_checkpoint.h). Off by default.
  void set_activation_checkpointing(bool on) { checkpoint_ = on; }
  bool activation_checkpointing() const { return checkpoint_; }
  // Inference copies only (models/inference_copy.h): attn.proj and mlp.fc2 get `source`'s
  // weights scaled by its ls1 / ls2 gamma (computed in the source's dtype, fp32 masters), and
  // forward skips the two per-channel multiplies: two kernels fewer per block. The gammas keep
  // their raw values. Call again after copying raw values into proj / fc2 (refresh). No-op
  // without LayerScale; training forwards of a folded block are refused.
  void fold_layer_scale_from(const TransformerBlockImpl& source);
  bool layer_scale_folded() const { return folded_; }

  TransformerBlockOptions options;
  torch::nn::LayerNorm norm1_{nullptr}, norm2_{nullptr};
  SelfAttention attn_{nullptr};
  Mlp mlp_{nullptr};
  LayerScale ls1_{nullptr}, ls2_{nullptr};

 private:
  torch::Tensor block(const torch::Tensor& x, const AttentionMask& mask);
  bool checkpoint_ = false;
  bool folded_ = false;
};
TORCH_MODULE(TransformerBlock);

}  // namespace chimera::models
