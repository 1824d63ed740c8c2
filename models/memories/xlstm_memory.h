#pragma once
// xLSTM student memory: one multi-head mLSTM cell (Beck et al. 2024; Table 1 "xLSTM",
// 2,359.3k values = 4 heads x 768 x 768 matrix memory).
// Per head, with k scaled by 1/sqrt(d) and u = LayerNorm(õ_t):
//   k, v = W_k u, W_v u;   i~ = w_i u + b_i (exponential input gate i = exp(i~));
//   f~ = w_f u + b_f, log f = logsigmoid(f~) (or f~ with xlstm.forget_gate = exp: f = exp(f~))
//   stabiliser  m_t = max(log f + m_{t-1}, i~)
//               i'  = exp(i~ - m_t),  f' = exp(log f + m_{t-1} - m_t)
//   covariance  C_t = f' C_{t-1} + i' v k^T        (d_v x d_k)
//   normaliser  n_t = f' n_{t-1} + i' k
// The stabilised C_t, n_t are the unstabilised ones times exp(-m_t), so a read
//   h = C q / max(|n^T q|, exp(-m))    equals the paper's    C q / max(|n^T q|, 1)
// on the unstabilised states, without overflowing. The decoder reads the memory with R
// learned queries per head: tokens (B, H*R, d) = out_norm(h) [-> to_tokens when d % D != 0].
//   state  (B, H*d*d + H*d + H), packed [C (H, d_v, d_k) | n (H, d_k) | m (H)]; views in
//          XlstmState / unpack(). M_0 = zeros.
// Parameters: norm, kv (obs_dim -> 2 H d), igate, fgate (obs_dim -> H), queries (H, R, d),
// out_norm, [to_tokens].
#include "models/linear.h"
#include "models/student_memory.h"

namespace chimera::models {

// Views of the packed state (no copies).
struct XlstmState {
  torch::Tensor c;  // (B, H, d_v, d_k)
  torch::Tensor n;  // (B, H, d_k)
  torch::Tensor m;  // (B, H)
};

// What one observation contributes, before the gates are applied.
struct XlstmInputs {
  torch::Tensor k, v;          // (B, H, d) each (k already scaled by 1/sqrt(d))
  torch::Tensor i_pre, f_pre;  // (B, H) pre-activations i~, f~
};

class XlstmMemoryImpl : public StudentMemoryImpl {
 public:
  explicit XlstmMemoryImpl(const StudentMemoryOptions& options);
  static StudentMemoryShape shape_of(const StudentMemoryOptions& options);

  torch::Tensor init_memory(int64_t batch) const override;                                     // (B, V)
  torch::Tensor update(const torch::Tensor& memory, const torch::Tensor& obs_token) override;  // (B, V)
  torch::Tensor memory_tokens(const torch::Tensor& memory) override;                           // (B, H*R, Em)

  XlstmState unpack(const torch::Tensor& memory) const;
  torch::Tensor pack(const XlstmState& state) const;  // -> (B, V)
  XlstmInputs inputs(const torch::Tensor& obs_token);
  // The raw read h = C q / max(|n^T q|, exp(-m)) with the learned queries: (B, H, R, d_v).
  torch::Tensor read(const torch::Tensor& memory) const;

  StudentMemoryOptions options;
  torch::nn::LayerNorm norm_{nullptr};
  Linear kv_{nullptr}, igate_{nullptr}, fgate_{nullptr};
  torch::Tensor queries_;  // (H, R, d)
  torch::nn::LayerNorm out_norm_{nullptr};
  Linear to_tokens_{nullptr};  // d -> D, only when d % D != 0
};
TORCH_MODULE(XlstmMemory);

}  // namespace chimera::models
