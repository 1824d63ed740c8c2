#pragma once
// Observation encoder (student and teacher each own one):
//   õ_t = [ patch_proj(ViT(x_t)) flattened (P * patch_proj_dim),  odom_mlp(u_t) (odom_dim) ]
// Paper sizes: 64 patches x 64 + 64 = 4160.
//   images (N, 3, H, W) ImageNet-normalised, odometry (N, 7) = t (3) + unit quaternion (w, x, y, z)
//   -> (N, out_dim())
// Submodules: vit (ViT-S/14, DINOv2 names), patch_proj (Linear D -> patch_proj_dim),
// odom_mlp (fc1 7 -> odom_dim, GELU, fc2 odom_dim -> odom_dim), or with odom_linear the single
// Linear odom_proj (7 -> odom_dim): an embedding linear in u_t, so a step 2.5x the training one
// is embedded as 2.5x its displacement from the no-motion embedding instead of an MLP's guess.
// Odometry normalisation (odom_scale_m > 0): the embedding reads u_t in units of one training action,
//   (t / s_m, (1 − q_w) / (1 − cos(s_θ/2)), q_xyz / sin(s_θ/2)),
// so a 10 cm step and a 5° turn are unit inputs and the 25 cm / 10° test motion is 2.5 and ~2,
// not values a few hundredths apart from the training ones.
#include <torch/torch.h>

#include "models/linear.h"

#include "models/mlp.h"
#include "models/vit.h"

namespace chimera::models {

struct ObservationEncoderOptions {
  ViTOptions vit;
  int64_t patch_proj_dim = 64;
  int64_t odom_in = 7;
  int64_t odom_dim = 64;
  double odom_scale_m = 0.0;    // > 0: translation unit of the normalised odometry (0 = raw u_t)
  double odom_scale_deg = 5.0;  // rotation unit (used when odom_scale_m > 0)
  bool odom_linear = false;     // odom_proj (Linear) instead of odom_mlp

  int64_t out_dim() const { return vit.num_patches() * patch_proj_dim + odom_dim; }
};

class ObservationEncoderImpl : public torch::nn::Module {
 public:
  explicit ObservationEncoderImpl(const ObservationEncoderOptions& options);

  // images (N, 3, H, W), odometry (N, 7) -> (N, out_dim)
  torch::Tensor forward(const torch::Tensor& images, const torch::Tensor& odometry);
  // images (B, T, 3, H, W), odometry (B, T, 7) -> (B, T, out_dim); one batched ViT call over B*T.
  torch::Tensor encode_sequence(const torch::Tensor& images, const torch::Tensor& odometry);
  // odometry (..., 7) -> what odom_mlp reads (..., 7): normalised as above, or unchanged.
  torch::Tensor normalize_odometry(const torch::Tensor& odometry) const;

  ObservationEncoderOptions options;
  ViT vit_{nullptr};
  Linear patch_proj_{nullptr};
  Mlp odom_mlp_{nullptr};        // unless odom_linear
  Linear odom_proj_{nullptr};    // odom_linear only
};
TORCH_MODULE(ObservationEncoder);

}  // namespace chimera::models
