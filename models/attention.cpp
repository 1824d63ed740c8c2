#include "models/attention.h"

namespace chimera::models {

torch::Tensor combined_attention_mask(const AttentionMask& mask, int64_t lq, int64_t lk,
                                      const torch::Device& device) {
  torch::Tensor m;
  auto combine = [&m](torch::Tensor part) { m = m.defined() ? torch::logical_and(m, part) : part; };
  if (mask.key_valid.defined()) {
    TORCH_CHECK(mask.key_valid.dim() == 2 && mask.key_valid.size(1) == lk,
                "attention: key_valid must be (N, Lk=", lk, "), got ", mask.key_valid.sizes());
    combine(mask.key_valid.to(device, torch::kBool).view({mask.key_valid.size(0), 1, 1, lk}));
  }
  if (mask.allowed.defined()) {
    TORCH_CHECK(mask.allowed.dim() == 3 && mask.allowed.size(1) == lq && mask.allowed.size(2) == lk,
                "attention: allowed must be (N or 1, Lq=", lq, ", Lk=", lk, "), got ", mask.allowed.sizes());
    combine(mask.allowed.to(device, torch::kBool).unsqueeze(1));
  }
  if (mask.causal) {
    auto opts = torch::TensorOptions().dtype(torch::kBool).device(device);
    combine(torch::ones({lq, lk}, opts).tril().view({1, 1, lq, lk}));
  }
  return m;
}

void select_attention_kernels(const std::string& choice) {
  TORCH_CHECK(choice == "flash" || choice == "auto" || choice == "math",
              "attention kernels must be flash, auto or math, got '", choice, "'");
  auto& context = at::globalContext();
  const bool fused = choice != "math";
  context.setSDPUseFlash(fused);
  context.setSDPUseMemEfficient(fused);
  context.setSDPUseCuDNN(choice == "auto");
  context.setSDPUseMath(true);  // the fallback for inputs no fused kernel takes (e.g. fp32 masks on CPU)
}

torch::Tensor attention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                        const AttentionMask& mask, double dropout_p) {
  TORCH_CHECK(q.dim() == 4 && k.dim() == 4 && v.dim() == 4, "attention: q, k, v must be (N, H, L, Dh), got ",
              q.sizes(), ", ", k.sizes(), ", ", v.sizes());
  TORCH_CHECK(k.sizes() == v.sizes(), "attention: k and v differ: ", k.sizes(), " vs ", v.sizes());
  TORCH_CHECK(q.size(0) == k.size(0) && q.size(1) == k.size(1) && q.size(3) == k.size(3),
              "attention: q ", q.sizes(), " does not match k ", k.sizes());
  if (mask.causal && !mask.key_valid.defined() && !mask.allowed.defined()) {
    // The flash kernel handles causal masks natively.
    return at::scaled_dot_product_attention(q, k, v, {}, dropout_p, /*is_causal=*/true);
  }
  const torch::Tensor m = combined_attention_mask(mask, q.size(2), k.size(2), q.device());
  if (!m.defined()) return at::scaled_dot_product_attention(q, k, v, {}, dropout_p, false);
  return at::scaled_dot_product_attention(q, k, v, m, dropout_p, false);
}

}  // namespace chimera::models
