#pragma once
// State dicts as written by Python's torch.save, and loading them into modules.
//
// Export DINOv2 ViT-S/14 weights in Python (a plain dict: an OrderedDict does not load):
//   python -c "import torch; m = torch.hub.load('facebookresearch/dinov2', 'dinov2_vits14'); torch.save({k: v.contiguous() for k, v in m.state_dict().items()}, 'dinov2_vits14.pt')"
// then set `model.encoder.weights: dinov2_vits14.pt` (or call load_vit_weights).
#include <torch/torch.h>

#include <map>
#include <string>
#include <vector>

namespace chimera::models {

class ViTImpl;

using StateDict = std::map<std::string, torch::Tensor>;

// Reads a {str: Tensor} dict saved with torch.save (zip format) or write_state_dict.
// Throws std::runtime_error naming `path` when the file is unreadable or not such a dict.
StateDict read_state_dict(const std::string& path);

// Writes `dict` so that Python's torch.load(path, weights_only=False) returns a {str: Tensor}
// dict (LibTorch's pickler tags the dict type with a global that weights_only=True refuses).
void write_state_dict(const StateDict& dict, const std::string& path);

// Every parameter and buffer of `module` under its dotted name ("blocks.0.attn.qkv.weight").
StateDict module_state_dict(const torch::nn::Module& module);

// Copies `dict` into `module`'s parameters and buffers. Keys listed in `ignore` may be absent
// from the module. Any missing key, unexpected key or shape mismatch throws one
// std::runtime_error that names `source` and every offending key (with both shapes).
void load_state_dict(torch::nn::Module& module, const StateDict& dict, const std::string& source,
                     const std::vector<std::string>& ignore = {});

// Loads a DINOv2-named ViT state dict from `path` into `vit` (DINOv2's `mask_token` is
// ignored when the ViT has none). The stored pos_embed must match the ViT's pos_grid;
// it is resized to the input grid at run time.
void load_vit_weights(ViTImpl& vit, const std::string& path);

}  // namespace chimera::models
