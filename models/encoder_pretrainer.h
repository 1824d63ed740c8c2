#pragma once
// Self-supervised pre-training of the frame encoder (`chimera pretrain-encoder`): masked-image
// modelling as in SimMIM (Xie et al., CVPR 2022). A random subset of each image's patches is
// replaced by the ViT's mask token; a linear head on the ViT's output tokens predicts the masked
// patches' per-patch-normalised pixels (models/losses.h mim_targets), L2 on masked patches only.
// The objective needs no labels, so it runs on every frame of the training scenes, and it makes
// the ViT model the scenes' geometry and appearance (a masked patch is predicted from its
// surroundings) before the RPE task sees it: our analogue of the paper's DINOv2 initialisation,
// which cannot be downloaded here.
// Submodules: vit (DINOv2 names, with mask_token; vit_weights.h writes it as a state dict that
// model.encoder.weights loads), head (Linear D -> p*p*3).
//   images (N, 3, H, W) ImageNet-normalised, mask (N, P) bool true = masked -> (N, P, p*p*3)
#include <torch/torch.h>

#include "models/linear.h"
#include "models/vit.h"

namespace chimera::models {

class EncoderPretrainerImpl : public torch::nn::Module {
 public:
  explicit EncoderPretrainerImpl(ViTOptions vit);  // mask_token is switched on

  torch::Tensor forward(const torch::Tensor& images, const torch::Tensor& mask);
  // L_MIM of a batch: forward, then mim_loss over the masked patches.
  torch::Tensor loss(const torch::Tensor& images, const torch::Tensor& mask);

  ViT vit_{nullptr};
  Linear head_{nullptr};
};
TORCH_MODULE(EncoderPretrainer);

}  // namespace chimera::models
