#include "models/encoder_pretrainer.h"

#include "models/init.h"
#include "models/losses.h"

namespace chimera::models {

EncoderPretrainerImpl::EncoderPretrainerImpl(ViTOptions vit) {
  vit.mask_token = true;
  vit_ = register_module("vit", ViT(vit));
  head_ = register_module("head", make_linear(vit.embed_dim, vit.patch_size * vit.patch_size * 3));
}

torch::Tensor EncoderPretrainerImpl::forward(const torch::Tensor& images, const torch::Tensor& mask) {
  // The ViT checks the mask's shape.
  TORCH_CHECK(mask.defined(), "EncoderPretrainer: a patch mask (N, P) is required");
  return head_(vit_(images, mask));
}

torch::Tensor EncoderPretrainerImpl::loss(const torch::Tensor& images, const torch::Tensor& mask) {
  return mim_loss(forward(images, mask).to(torch::kFloat32), images, mask, vit_->options.patch_size);
}

}  // namespace chimera::models
