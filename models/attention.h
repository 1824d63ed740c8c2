#pragma once
// The one attention function of Chimera: every transformer in models/ goes
// through `attention`, which calls at::scaled_dot_product_attention (flash /
// memory-efficient kernels on GPU, fused CPU kernel otherwise).
//
// Shapes:  q (N, H, Lq, Dh)   k, v (N, H, Lk, Dh)   ->   (N, H, Lq, Dh)
//          out = softmax(q k^T / sqrt(Dh) + mask) v
#include <torch/torch.h>

namespace chimera::models {

// Which keys each query may attend to; the parts combine with AND.
// Every query row must keep at least one key (else the softmax is 0/0).
struct AttentionMask {
  torch::Tensor key_valid;  // (N, Lk) bool, true = the key takes part (key padding); undefined = all
  torch::Tensor allowed;    // (N or 1, Lq, Lk) bool, true = may attend; undefined = no constraint
  bool causal = false;      // query i sees keys j <= i (top-left aligned, like SDPA's is_causal)

  bool empty() const { return !key_valid.defined() && !allowed.defined() && !causal; }
};

// softmax(q k^T / sqrt(Dh)) v through at::scaled_dot_product_attention with `mask` applied.
torch::Tensor attention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                        const AttentionMask& mask = {}, double dropout_p = 0.0);

// The boolean mask `attention` passes to SDPA: (N or 1, 1, Lq, Lk), true = attend;
// undefined when `mask` is empty. Exposed for tests and reference implementations.
torch::Tensor combined_attention_mask(const AttentionMask& mask, int64_t lq, int64_t lk,
                                      const torch::Device& device);

// The SDPA kernels `attention` may use, for the whole process (at::globalContext's switches;
// config key train.attention_kernel):
//   "flash": flash attention where it applies (bf16/fp16 on GPU, no mask or a causal one), else
//            the memory-efficient kernel, else math. cuDNN's kernel is off: it builds a cuDNN graph
//            for every new input shape (hundreds of ms each), and variable T (the teacher's
//            T ~ U[min_len, max_len], eval's prefixes) makes most steps a new shape.
//   "auto":  PyTorch's own order (cuDNN first on Hopper in PyTorch 2.11).
//   "math":  the unfused reference kernel only (numerics checks; slow).
void select_attention_kernels(const std::string& choice);

}  // namespace chimera::models
