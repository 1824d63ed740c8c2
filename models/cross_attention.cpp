#include "models/cross_attention.h"

#include "models/init.h"

namespace chimera::models {

CrossAttentionImpl::CrossAttentionImpl(const CrossAttentionOptions& o) : options(o) {
  if (options.kv_dim == 0) options.kv_dim = options.dim;
  TORCH_CHECK(o.dim > 0 && o.heads > 0 && o.dim % o.heads == 0, "CrossAttention: heads (", o.heads,
              ") must divide dim (", o.dim, ")");
  TORCH_CHECK(options.kv_dim > 0, "CrossAttention: kv_dim must be > 0, got ", options.kv_dim);
  q_ = register_module("q", make_linear(o.dim, o.dim));
  kv_ = register_module("kv", make_linear(options.kv_dim, 2 * o.dim));
  proj_ = register_module("proj", make_linear(o.dim, o.dim));
}

torch::Tensor CrossAttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& memory,
                                          const torch::Tensor& key_valid) {
  TORCH_CHECK(x.dim() == 3 && x.size(2) == options.dim, "CrossAttention: x must be (N, Lq, ", options.dim,
              "), got ", x.sizes());
  TORCH_CHECK(memory.dim() == 3 && memory.size(0) == x.size(0) && memory.size(2) == options.kv_dim,
              "CrossAttention: memory must be (N=", x.size(0), ", Lk, ", options.kv_dim, "), got ",
              memory.sizes());
  const int64_t n = x.size(0), lq = x.size(1), lk = memory.size(1);
  const int64_t h = options.heads, dh = options.dim / options.heads;
  auto q = q_(x).view({n, lq, h, dh}).transpose(1, 2);                       // (N, H, Lq, Dh)
  auto kv = kv_(memory).view({n, lk, 2, h, dh}).permute({2, 0, 3, 1, 4});  // (2, N, H, Lk, Dh)
  AttentionMask mask;
  mask.key_valid = key_valid;
  auto out = attention(q, kv[0], kv[1], mask);  // (N, H, Lq, Dh)
  return proj_(out.transpose(1, 2).reshape({n, lq, options.dim}));
}

}  // namespace chimera::models
