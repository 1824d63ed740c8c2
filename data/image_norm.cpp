#include "data/image_norm.h"

namespace chimera::data {
namespace {

torch::Tensor mean3() { return torch::tensor({0.485f, 0.456f, 0.406f}).view({3, 1, 1}); }
torch::Tensor std3() { return torch::tensor({0.229f, 0.224f, 0.225f}).view({3, 1, 1}); }

}  // namespace

torch::Tensor normalize_images(const torch::Tensor& rgb) {
  TORCH_CHECK(rgb.dim() >= 3 && rgb.size(-1) == 3 && rgb.scalar_type() == torch::kUInt8,
              "normalize_images: expected (..., H, W, 3) uint8, got ", rgb.sizes(), " ", rgb.scalar_type());
  auto x = rgb.to(torch::kFloat32).movedim(-1, -3).div_(255.0f);  // (..., 3, H, W)
  return ((x - mean3()) / std3()).contiguous();
}

torch::Tensor denormalize_images(const torch::Tensor& images) {
  auto x = (images * std3() + mean3()) * 255.0f;
  return x.round().clamp(0, 255).to(torch::kUInt8).movedim(-3, -1).contiguous();
}

}  // namespace chimera::data
