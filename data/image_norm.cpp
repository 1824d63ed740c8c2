#include "data/image_norm.h"

namespace chimera::data {
namespace {

constexpr float kMean[3] = {0.485f, 0.456f, 0.406f};
constexpr float kStd[3] = {0.229f, 0.224f, 0.225f};

// (3, 1, 1) filled on the device itself: no host-to-device copy (a pageable one would make the
// host wait for the stream).
torch::Tensor per_channel(const float (&values)[3], const torch::TensorOptions& options) {
  auto t = torch::empty({3, 1, 1}, options);
  for (int64_t c = 0; c < 3; ++c) t[c].fill_(values[c]);
  return t;
}

}  // namespace

torch::Tensor normalize_on_device(const torch::Tensor& rgb, const torch::Device& device, const torch::Tensor& valid) {
  TORCH_CHECK(rgb.dim() >= 3 && rgb.size(-1) == 3 && rgb.scalar_type() == torch::kUInt8,
              "normalize_images: expected (..., H, W, 3) uint8, got ", rgb.sizes(), " ", rgb.scalar_type());
  TORCH_CHECK(!valid.defined() || (valid.scalar_type() == torch::kBool && valid.dim() == rgb.dim() - 3 &&
                                   valid.sizes() == rgb.sizes().slice(0, rgb.dim() - 3)),
              "normalize_images: valid must be bool ", rgb.sizes().slice(0, rgb.dim() - 3), ", got ", valid.sizes());
  const auto f = torch::TensorOptions().dtype(torch::kFloat32).device(device);
  // One float tensor, written once by the layout + dtype copy and then normalised in place: at
  // training sizes a batch's frames are GBs, so no full-size temporaries.
  const auto chw = rgb.to(device, /*non_blocking=*/true).movedim(-1, -3);  // (..., 3, H, W) uint8 view
  auto out = torch::empty(chw.sizes(), f);
  out.copy_(chw);
  // A 0-dim tensor on the device, not a Scalar: with a CPU scalar CUDA computes x * (1/255),
  // which differs from the CPU's x / 255 in the last bit for some pixel values.
  out.div_(torch::full({}, 255.0f, f)).sub_(per_channel(kMean, f)).div_(per_channel(kStd, f));
  if (valid.defined()) {
    std::vector<int64_t> shape(valid.sizes().begin(), valid.sizes().end());
    shape.insert(shape.end(), {1, 1, 1});
    out.masked_fill_(valid.to(device, /*non_blocking=*/true).logical_not().view(shape), 0.0f);
  }
  return out;
}

torch::Tensor normalize_images(const torch::Tensor& rgb) { return normalize_on_device(rgb, rgb.device()); }

torch::Tensor denormalize_images(const torch::Tensor& images) {
  const auto f = images.options().dtype(torch::kFloat32);
  auto x = (images * per_channel(kStd, f) + per_channel(kMean, f)) * 255.0f;
  return x.round().clamp(0, 255).to(torch::kUInt8).movedim(-3, -1).contiguous();
}

}  // namespace chimera::data
