#include "models/losses.h"

namespace chimera::models {

torch::Tensor pack_pose12(const torch::Tensor& translation, const torch::Tensor& rotation) {
  TORCH_CHECK(translation.size(-1) == 3 && rotation.dim() >= 2 && rotation.size(-1) == 3 && rotation.size(-2) == 3,
              "pack_pose12: expected (..., 3) and (..., 3, 3), got ", translation.sizes(), " and ", rotation.sizes());
  return torch::cat({translation, rotation.flatten(-2)}, -1);
}

torch::Tensor rpe_loss(const torch::Tensor& pred, const torch::Tensor& target, const torch::Tensor& valid) {
  TORCH_CHECK(pred.sizes() == target.sizes() && pred.size(-1) == 12, "rpe_loss: pred and target must both be (..., 12), got ",
              pred.sizes(), " and ", target.sizes());
  auto per_query = (pred - target.to(pred.dtype())).abs().sum(-1);  // (...)
  if (!valid.defined()) return per_query.mean();
  TORCH_CHECK(valid.sizes() == per_query.sizes(), "rpe_loss: valid must be ", per_query.sizes(), ", got ", valid.sizes());
  auto w = valid.to(per_query.dtype());
  return (per_query * w).sum() / w.sum().clamp_min(1.0);
}

torch::Tensor distillation_loss(const torch::Tensor& memory, const torch::Tensor& target) {
  TORCH_CHECK(memory.dim() == 3 && memory.sizes() == target.sizes(), "distillation_loss: memory and target must both be (B, S, E), got ",
              memory.sizes(), " and ", target.sizes());
  return (memory - target.to(memory.dtype())).abs().flatten(1).sum(1).mean();
}

torch::Tensor patchify(const torch::Tensor& images, int64_t p) {
  TORCH_CHECK(images.dim() >= 3 && p > 0 && images.size(-1) % p == 0 && images.size(-2) % p == 0,
              "patchify: images (..., C, H, W) with H, W multiples of ", p, " expected, got ", images.sizes());
  const auto lead = images.sizes().slice(0, images.dim() - 3).vec();
  const int64_t c = images.size(-3), h = images.size(-2) / p, w = images.size(-1) / p;
  auto x = images.reshape({-1, c, h, p, w, p}).permute({0, 2, 4, 3, 5, 1});  // (N, h, w, py, px, C)
  auto shape = lead;
  shape.push_back(h * w);
  shape.push_back(p * p * c);
  return x.reshape(shape);
}

torch::Tensor mim_targets(const torch::Tensor& images, int64_t patch_size, double eps) {
  auto x = patchify(images, patch_size).to(torch::kFloat);
  auto mean = x.mean(-1, true);
  auto var = x.var(-1, /*unbiased=*/false, /*keepdim=*/true);
  return (x - mean) / torch::sqrt(var + eps);
}

torch::Tensor mim_loss(const torch::Tensor& pred, const torch::Tensor& images, const torch::Tensor& mask,
                       int64_t patch_size) {
  auto target = mim_targets(images, patch_size);
  TORCH_CHECK(pred.sizes() == target.sizes(), "mim_loss: pred ", pred.sizes(), " does not match the targets ",
              target.sizes());
  TORCH_CHECK(mask.sizes() == pred.sizes().slice(0, pred.dim() - 1), "mim_loss: mask must be ",
              pred.sizes().slice(0, pred.dim() - 1), ", got ", mask.sizes());
  auto per_patch = (pred.to(torch::kFloat) - target).pow(2).mean(-1);  // (..., P)
  auto w = mask.to(per_patch.dtype());
  return (per_patch * w).sum() / w.sum().clamp_min(1.0);
}

}  // namespace chimera::models
