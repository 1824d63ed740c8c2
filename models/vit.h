#pragma once
// ViT-S/14 frame encoder in the DINOv2 layout, so that converted DINOv2 weights load
// (see vit_weights.h). Parameter names:
//   cls_token (1, 1, D)   pos_embed (1, 1 + G*G, D)   mask_token (1, D) [only if options.mask_token]
//   patch_embed.proj.{weight (D, 3, p, p), bias (D)}
//   blocks.{i}.norm1 / attn.qkv / attn.proj / ls1.gamma / norm2 / mlp.fc1 / mlp.fc2 / ls2.gamma
//   norm.{weight, bias}
// The positional embedding is stored on a pos_grid x pos_grid grid (37 in DINOv2) and
// bicubically resized to the input's patch grid exactly as DINOv2 does (scale factor
// (grid + 0.1) / pos_grid, no antialiasing).
//
// Input: ImageNet-normalised float images (N, 3, H, W), H and W multiples of patch_size.
// forward          -> (N, P, D) final-normed patch tokens, P = (H/p)*(W/p), row-major
// forward_features -> (N, 1 + P, D) final-normed CLS + patch tokens
#include <torch/torch.h>

#include <string>

#include "models/transformer_block.h"

namespace chimera::models {

struct ViTOptions {
  int64_t embed_dim = 384;
  int64_t depth = 12;
  int64_t heads = 6;
  double mlp_ratio = 4.0;
  int64_t patch_size = 14;
  int64_t pos_grid = 37;
  double layerscale_init = 1.0;
  int64_t image_size = 112;   // expected input side (sets num_patches(); other sizes work too)
  bool mask_token = false;    // learned token replacing masked patches (MIM); DINOv2 has one
  double ln_eps = 1e-6;
  double pos_interp_offset = 0.1;  // DINOv2's interpolate_offset

  int64_t grid() const { return image_size / patch_size; }
  int64_t num_patches() const { return grid() * grid(); }
};

class ViTImpl : public torch::nn::Module {
 public:
  explicit ViTImpl(const ViTOptions& options);

  // images (N, 3, H, W); mask (N, P) bool, true = patch replaced by mask_token (needs
  // options.mask_token) -> (N, P, D)
  torch::Tensor forward(const torch::Tensor& images, const torch::Tensor& mask = {});
  // -> (N, 1 + P, D), index 0 = CLS
  torch::Tensor forward_features(const torch::Tensor& images, const torch::Tensor& mask = {});
  // pos_embed resized to a gh x gw patch grid: (1, 1 + gh*gw, D)
  torch::Tensor resized_pos_embed(int64_t gh, int64_t gw) const;

  // chunk > 0: training forwards recompute the whole ViT in backward, `chunk` images at a time
  // (models/activation_checkpoint.h); 0 = store every activation (default).
  void set_activation_checkpointing(int64_t chunk);
  int64_t activation_checkpointing() const { return checkpoint_chunk_; }

  // Frozen: no parameter requires grad and forward runs under NoGradGuard.
  void set_frozen(bool frozen);
  bool frozen() const { return frozen_; }

  // Loads a DINOv2-named state dict written by torch.save (see vit_weights.h).
  void load_weights(const std::string& path);

  // Inference copies (models/inference_copy.h): pos_embed resized once to the options' grid, a
  // constant between weight updates, instead of a bicubic resize on every forward. Forwards at
  // that grid read the cache; refresh_resized_pos_embed recomputes it in place, so a captured
  // CUDA graph keeps reading the same storage. Training modules never set it.
  void cache_resized_pos_embed();
  void refresh_resized_pos_embed();
  bool has_resized_pos_embed() const { return pos_cache_.defined(); }

  ViTOptions options;
  torch::Tensor cls_token_;   // (1, 1, D)
  torch::Tensor pos_embed_;   // (1, 1 + pos_grid^2, D)
  torch::Tensor mask_token_;  // (1, D) or undefined
  torch::nn::Conv2d patch_proj_{nullptr};
  torch::nn::ModuleList blocks_{nullptr};
  torch::nn::LayerNorm norm_{nullptr};

 private:
  // The ViT on images (N, 3, H, W), mask (N, P) or undefined -> (N, 1 + P, D).
  torch::Tensor features(const torch::Tensor& images, const torch::Tensor& mask);

  bool frozen_ = false;
  int64_t checkpoint_chunk_ = 0;
  torch::Tensor pos_cache_;  // (1, 1 + grid^2, D): resized_pos_embed(grid, grid), or undefined
};
TORCH_MODULE(ViT);

}  // namespace chimera::models
