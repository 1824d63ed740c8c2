#include "models/observation_encoder.h"

#include <cmath>

#include "models/init.h"

namespace chimera::models {

ObservationEncoderImpl::ObservationEncoderImpl(const ObservationEncoderOptions& o) : options(o) {
  TORCH_CHECK(o.patch_proj_dim > 0 && o.odom_in > 0 && o.odom_dim > 0,
              "ObservationEncoder: patch_proj_dim, odom_in, odom_dim must be > 0");
  TORCH_CHECK(o.odom_scale_m <= 0 || (o.odom_in == 7 && o.odom_scale_deg > 0 && o.odom_scale_deg < 180),
              "ObservationEncoder: normalised odometry needs odom_in = 7 and odom_scale_deg in (0, 180)");
  vit_ = register_module("vit", ViT(o.vit));
  patch_proj_ = register_module("patch_proj", make_linear(o.vit.embed_dim, o.patch_proj_dim));
  if (o.odom_linear) {
    odom_proj_ = register_module("odom_proj", make_linear(o.odom_in, o.odom_dim));
  } else {
    odom_mlp_ = register_module("odom_mlp", Mlp(MlpOptions{o.odom_in, o.odom_dim, o.odom_dim}));
  }
}

torch::Tensor ObservationEncoderImpl::forward(const torch::Tensor& images, const torch::Tensor& odometry) {
  TORCH_CHECK(odometry.dim() == 2 && odometry.size(0) == images.size(0) && odometry.size(1) == options.odom_in,
              "ObservationEncoder: odometry must be (N=", images.size(0), ", ", options.odom_in, "), got ",
              odometry.sizes());
  auto patches = patch_proj_(vit_(images));  // (N, P, patch_proj_dim)
  auto x = patches.flatten(1);               // (N, P * patch_proj_dim)
  const auto odom = normalize_odometry(odometry).to(x.dtype());
  auto u = options.odom_linear ? odom_proj_(odom) : odom_mlp_(odom);  // (N, odom_dim)
  return torch::cat({x, u}, 1);
}

torch::Tensor ObservationEncoderImpl::normalize_odometry(const torch::Tensor& odometry) const {
  if (options.odom_scale_m <= 0) return odometry;
  const double half = 0.5 * options.odom_scale_deg * M_PI / 180.0;
  auto u = odometry.to(torch::kFloat32);
  return torch::cat({u.narrow(-1, 0, 3) / options.odom_scale_m, (1.0 - u.narrow(-1, 3, 1)) / (1.0 - std::cos(half)),
                     u.narrow(-1, 4, 3) / std::sin(half)},
                    -1);
}

torch::Tensor ObservationEncoderImpl::encode_sequence(const torch::Tensor& images, const torch::Tensor& odometry) {
  TORCH_CHECK(images.dim() == 5 && odometry.dim() == 3 && images.size(0) == odometry.size(0) &&
                  images.size(1) == odometry.size(1),
              "ObservationEncoder: expected images (B, T, 3, H, W) and odometry (B, T, 7), got ", images.sizes(),
              " and ", odometry.sizes());
  const int64_t b = images.size(0), t = images.size(1);
  auto out = forward(images.flatten(0, 1), odometry.flatten(0, 1));
  return out.view({b, t, out.size(1)});
}

}  // namespace chimera::models
