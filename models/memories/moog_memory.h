#pragma once
// MooG-style student memory (van Steenkiste et al. 2024, "Moving Off-the-Grid"; Table 1
// "MooG", 524.3k values = 1024 tokens x 512): a predict-then-correct memory of tokens.
//   predict   Z~ = blocks(M_{t-1})                       pre-LN self-attention over the S tokens
//   observe   O  = [patch_in(patch_p) ; odom_in(odom)] + obs_pos     õ_t cut into P + 1 tokens
//   correct   Z  = Z~ + cross_attn(norm_query(Z~), norm_obs(O))      residual, no gating
//             M_t = Z + mlp(norm_mlp(Z))                              O(1) in t
//   state     (B, S, E); M_0 = learned memory0 (S, E)
//   tokens    (B, S, E) when E is a multiple of D, else (B, S, D) = to_tokens(M_t)
// Parameters: memory0, blocks.{i}, patch_in (patch_dim -> E), odom_in (odom_dim -> E),
// obs_pos (P + 1, E), norm_query, norm_obs, cross_attn, norm_mlp, mlp, [to_tokens].
#include "models/linear.h"
#include "models/cross_attention.h"
#include "models/mlp.h"
#include "models/student_memory.h"

namespace chimera::models {

class MoogMemoryImpl : public StudentMemoryImpl {
 public:
  explicit MoogMemoryImpl(const StudentMemoryOptions& options);
  static StudentMemoryShape shape_of(const StudentMemoryOptions& options);

  torch::Tensor init_memory(int64_t batch) const override;                                     // (B, S, E)
  torch::Tensor update(const torch::Tensor& memory, const torch::Tensor& obs_token) override;  // (B, S, E)
  torch::Tensor memory_tokens(const torch::Tensor& memory) override;                           // (B, S, Em)
  // õ_t (B, obs_dim) -> its P + 1 tokens (B, P + 1, E).
  torch::Tensor observation_tokens(const torch::Tensor& obs_token);

  StudentMemoryOptions options;
  torch::Tensor memory0_;  // (S, E)
  torch::nn::ModuleList blocks_{nullptr};
  Linear patch_in_{nullptr}, odom_in_{nullptr};
  torch::Tensor obs_pos_;  // (P + 1, E)
  torch::nn::LayerNorm norm_query_{nullptr}, norm_obs_{nullptr}, norm_mlp_{nullptr};
  CrossAttention cross_attn_{nullptr};
  Mlp mlp_{nullptr};
  Linear to_tokens_{nullptr};  // E -> D, only when E % D != 0
};
TORCH_MODULE(MoogMemory);

}  // namespace chimera::models
