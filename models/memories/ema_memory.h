#pragma once
// EMA student memory (Table 1 "EMA", 153.6k values = 20 slots x 7680): each slot is an
// exponential moving average of its own projection of the observation token, with a learned
// per-slot decay.
//   a      = sigmoid(decay_logit)   (S), init log-spaced time constants 1/(1-a) in [2, 1000]
//   M_t    = a ⊙ M_{t-1} + (1 - a) ⊙ proj(õ_t).view(S, E)          O(1) in t
//   state  (B, S, E); M_0 = learned memory0 (S, E)
//   tokens (B, S, E) when E is a multiple of D (the decoder splits each slot into E / D),
//          else (B, S, D) = to_tokens(M_t)
// Parameters: memory0, decay_logit (S), proj (obs_dim -> S*E), [to_tokens].
#include "models/linear.h"
#include "models/student_memory.h"

namespace chimera::models {

class EmaMemoryImpl : public StudentMemoryImpl {
 public:
  explicit EmaMemoryImpl(const StudentMemoryOptions& options);
  static StudentMemoryShape shape_of(const StudentMemoryOptions& options);

  torch::Tensor init_memory(int64_t batch) const override;                                     // (B, S, E)
  torch::Tensor update(const torch::Tensor& memory, const torch::Tensor& obs_token) override;  // (B, S, E)
  torch::Tensor memory_tokens(const torch::Tensor& memory) override;                           // (B, S, Em)
  torch::Tensor decay() const { return torch::sigmoid(decay_logit_); }                         // (S)

  StudentMemoryOptions options;
  torch::Tensor memory0_;                 // (S, E)
  torch::Tensor decay_logit_;             // (S)
  Linear proj_{nullptr};       // obs_dim -> S*E
  Linear to_tokens_{nullptr};  // E -> D, only when E % D != 0
};
TORCH_MODULE(EmaMemory);

}  // namespace chimera::models
