#include "models/self_attention.h"

#include "models/init.h"

namespace chimera::models {

SelfAttentionImpl::SelfAttentionImpl(const SelfAttentionOptions& o) : options(o) {
  TORCH_CHECK(o.dim > 0 && o.heads > 0 && o.dim % o.heads == 0, "SelfAttention: heads (", o.heads,
              ") must divide dim (", o.dim, ")");
  qkv_ = register_module("qkv", make_linear(o.dim, 3 * o.dim, o.qkv_bias));
  proj_ = register_module("proj", make_linear(o.dim, o.dim));
}

torch::Tensor SelfAttentionImpl::forward(const torch::Tensor& x, const AttentionMask& mask) {
  TORCH_CHECK(x.dim() == 3 && x.size(2) == options.dim, "SelfAttention: expected (N, L, ", options.dim,
              "), got ", x.sizes());
  const int64_t n = x.size(0), l = x.size(1), h = options.heads, dh = options.dim / options.heads;
  // (N, L, 3D) -> (3, N, H, L, Dh)
  auto qkv = qkv_(x).view({n, l, 3, h, dh}).permute({2, 0, 3, 1, 4});
  auto out = attention(qkv[0], qkv[1], qkv[2], mask);           // (N, H, L, Dh)
  return proj_(out.transpose(1, 2).reshape({n, l, options.dim}));  // (N, L, D)
}

}  // namespace chimera::models
