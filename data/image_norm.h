#pragma once
// ImageNet normalization of uint8 HWC images. The loaders hand out the uint8 frames as stored
// (data/batch.h); the training loops normalize them on their device with normalize_on_device.
#include <torch/torch.h>

namespace chimera::data {

// mean (0.485, 0.456, 0.406), std (0.229, 0.224, 0.225) on [0, 1] pixels.
// (..., H, W, 3) uint8 -> (..., 3, H, W) float32 contiguous on `device`, (x / 255 − mean) / std.
// The uint8 tensor is copied to the device first (non_blocking: asynchronous from pinned
// memory, a quarter of the float32 bytes) and converted there. Bit-identical on every device:
// the division by 255 is a true division on CUDA too (no reciprocal multiply).
// valid: optional bool mask over the leading dims (..., e.g. QuerySet::valid (B, Q)); entries
// where it is false come out all 0 (the loader's padding queries, zeros in normalized space).
torch::Tensor normalize_on_device(const torch::Tensor& rgb_u8, const torch::Device& device,
                                  const torch::Tensor& valid = {});
// normalize_on_device on the tensor's own device.
torch::Tensor normalize_images(const torch::Tensor& rgb_u8);
// The inverse, for pictures and tests: (..., 3, H, W) float32 -> (..., H, W, 3) uint8.
torch::Tensor denormalize_images(const torch::Tensor& images);

}  // namespace chimera::data
