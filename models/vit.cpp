#include "models/vit.h"

#include "models/activation_checkpoint.h"
#include "models/init.h"
#include "models/vit_weights.h"

namespace chimera::models {

ViTImpl::ViTImpl(const ViTOptions& o) : options(o) {
  TORCH_CHECK(o.embed_dim > 0 && o.depth > 0 && o.heads > 0 && o.embed_dim % o.heads == 0,
              "ViT: heads (", o.heads, ") must divide embed_dim (", o.embed_dim, "), depth > 0");
  TORCH_CHECK(o.patch_size > 0 && o.pos_grid > 0, "ViT: patch_size and pos_grid must be > 0");
  TORCH_CHECK(o.image_size > 0 && o.image_size % o.patch_size == 0, "ViT: image_size (", o.image_size,
              ") must be a positive multiple of patch_size (", o.patch_size, ")");
  const int64_t d = o.embed_dim;
  cls_token_ = register_parameter("cls_token", torch::zeros({1, 1, d}));
  pos_embed_ = register_parameter("pos_embed", torch::zeros({1, 1 + o.pos_grid * o.pos_grid, d}));
  if (o.mask_token) mask_token_ = register_parameter("mask_token", torch::zeros({1, d}));
  {
    torch::NoGradGuard no_grad;
    cls_token_.normal_(0.0, 1e-6);
    trunc_normal_(pos_embed_);
  }
  patch_proj_ = torch::nn::Conv2d(
      torch::nn::Conv2dOptions(3, d, o.patch_size).stride(o.patch_size).bias(true));
  register_module("patch_embed", torch::nn::ModuleDict(
                                     std::vector<std::pair<std::string, std::shared_ptr<Module>>>{
                                         {"proj", patch_proj_.ptr()}}));
  blocks_ = register_module("blocks", torch::nn::ModuleList());
  for (int64_t i = 0; i < o.depth; ++i) {
    blocks_->push_back(TransformerBlock(
        TransformerBlockOptions{d, o.heads, o.mlp_ratio, o.layerscale_init, o.ln_eps}));
  }
  norm_ = register_module("norm", make_layer_norm(d, o.ln_eps));
}

torch::Tensor ViTImpl::resized_pos_embed(int64_t gh, int64_t gw) const {
  const int64_t g = options.pos_grid, d = options.embed_dim;
  if (gh == g && gw == g) return pos_embed_;
  auto cls_pos = pos_embed_.narrow(1, 0, 1);                                    // (1, 1, D)
  auto grid = pos_embed_.narrow(1, 1, g * g).reshape({1, g, g, d}).permute({0, 3, 1, 2});  // (1, D, g, g)
  auto opts = torch::nn::functional::InterpolateFuncOptions().mode(torch::kBicubic).align_corners(false);
  if (options.pos_interp_offset > 0) {
    opts.scale_factor(std::vector<double>{(static_cast<double>(gh) + options.pos_interp_offset) / g,
                                          (static_cast<double>(gw) + options.pos_interp_offset) / g})
        .recompute_scale_factor(false);  // use the scale factor as given, like DINOv2 (and no warning)
  } else {
    opts.size(std::vector<int64_t>{gh, gw});
  }
  auto resized = torch::nn::functional::interpolate(grid.to(torch::kFloat), opts);
  TORCH_CHECK(resized.size(2) == gh && resized.size(3) == gw, "ViT: positional embedding resized to ",
              resized.sizes(), ", expected grid ", gh, "x", gw);
  resized = resized.to(pos_embed_.dtype()).permute({0, 2, 3, 1}).reshape({1, gh * gw, d});
  return torch::cat({cls_pos, resized}, 1);
}

torch::Tensor ViTImpl::forward_features(const torch::Tensor& images, const torch::Tensor& mask) {
  TORCH_CHECK(images.dim() == 4 && images.size(1) == 3, "ViT: images must be (N, 3, H, W), got ",
              images.sizes());
  const int64_t p = options.patch_size;
  TORCH_CHECK(images.size(2) % p == 0 && images.size(3) % p == 0, "ViT: image size ", images.size(2), "x",
              images.size(3), " is not a multiple of the patch size ", p);
  c10::optional<torch::NoGradGuard> no_grad;
  if (frozen_) no_grad.emplace();
  const int64_t n = images.size(0);
  if (mask.defined()) {
    const int64_t patches = (images.size(2) / p) * (images.size(3) / p);
    TORCH_CHECK(mask_token_.defined(), "ViT: a patch mask needs options.mask_token");
    TORCH_CHECK(mask.dim() == 2 && mask.size(0) == n && mask.size(1) == patches, "ViT: mask must be (N=", n,
                ", P=", patches, "), got ", mask.sizes());
  }
  if (checkpoint_chunk_ <= 0) return features(images, mask);
  const auto params = parameters();
  if (!checkpoint_active({images}, params)) return features(images, mask);
  // Whole-ViT chunks rather than per block: the same one extra forward, but only the output
  // (N, 1 + P, D) is stored instead of every block's input, and backward holds one chunk's
  // activations at a time.
  std::vector<torch::Tensor> chunks;
  for (int64_t start = 0; start < n; start += checkpoint_chunk_) {
    const int64_t len = std::min(checkpoint_chunk_, n - start);
    std::vector<torch::Tensor> inputs{images.narrow(0, start, len)};
    if (mask.defined()) inputs.push_back(mask.narrow(0, start, len));
    chunks.push_back(checkpoint1(
        [this](const std::vector<torch::Tensor>& x) { return features(x[0], x.size() > 1 ? x[1] : torch::Tensor()); },
        inputs, params));
  }
  return chunks.size() == 1 ? chunks.front() : torch::cat(chunks, 0);
}

torch::Tensor ViTImpl::features(const torch::Tensor& images, const torch::Tensor& mask) {
  const int64_t p = options.patch_size;
  const int64_t n = images.size(0), gh = images.size(2) / p, gw = images.size(3) / p;
  auto x = patch_proj_(images).flatten(2).transpose(1, 2);  // (N, P, D)
  if (mask.defined()) {
    x = torch::where(mask.unsqueeze(-1).to(torch::kBool), mask_token_.to(x.dtype()).unsqueeze(0), x);
  }
  x = torch::cat({cls_token_.expand({n, -1, -1}).to(x.dtype()), x}, 1);  // (N, 1 + P, D)
  const bool cached = pos_cache_.defined() && gh == options.grid() && gw == options.grid();
  x = x + (cached ? pos_cache_ : resized_pos_embed(gh, gw)).to(x.dtype());
  for (const auto& block : *blocks_) x = block->as<TransformerBlock>()->forward(x);
  return norm_(x);
}

torch::Tensor ViTImpl::forward(const torch::Tensor& images, const torch::Tensor& mask) {
  auto x = forward_features(images, mask);
  return x.narrow(1, 1, x.size(1) - 1);
}

void ViTImpl::cache_resized_pos_embed() {
  torch::NoGradGuard no_grad;
  pos_cache_ = resized_pos_embed(options.grid(), options.grid()).clone();
}

void ViTImpl::refresh_resized_pos_embed() {
  if (!pos_cache_.defined()) return;
  torch::NoGradGuard no_grad;
  pos_cache_.copy_(resized_pos_embed(options.grid(), options.grid()));
}

void ViTImpl::set_activation_checkpointing(int64_t chunk) {
  TORCH_CHECK(chunk >= 0, "ViT: activation checkpoint chunk must be >= 0, got ", chunk);
  checkpoint_chunk_ = chunk;
}

void ViTImpl::set_frozen(bool frozen) {
  frozen_ = frozen;
  for (auto& p : parameters()) p.set_requires_grad(!frozen);
}

void ViTImpl::load_weights(const std::string& path) { load_vit_weights(*this, path); }

}  // namespace chimera::models
