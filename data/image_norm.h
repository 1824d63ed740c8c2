#pragma once
// ImageNet normalization of uint8 HWC images, done on the fly by the loaders.
#include <torch/torch.h>

namespace chimera::data {

// mean (0.485, 0.456, 0.406), std (0.229, 0.224, 0.225) on [0, 1] pixels.
// (..., H, W, 3) uint8 -> (..., 3, H, W) float32, (x / 255 − mean) / std.
torch::Tensor normalize_images(const torch::Tensor& rgb_u8);
// The inverse, for pictures and tests: (..., 3, H, W) float32 -> (..., H, W, 3) uint8.
torch::Tensor denormalize_images(const torch::Tensor& images);

}  // namespace chimera::data
