#pragma once
// Linear Recurrent Unit student memory (Orvieto et al. 2023; Table 1 "LRU", 3.1k values):
// a complex diagonal linear recurrence whose state is the memory.
//   λ_j  = exp(-exp(ν_j) + i exp(θ_j))        (|λ_j| = exp(-exp(ν_j)) < 1 for any ν: stable)
//   γ_j  = exp(γlog_j)                        (init sqrt(1 - |λ_j|^2): input normalisation)
//   x_t  = λ ⊙ x_{t-1} + γ ⊙ (B õ_t)          B complex (N, obs_dim)        O(1) in t
//   y_t  = Re(C x_t)                          C complex (readout, N): the decoder's view
// Init (the paper's "ring init"): |λ|^2 uniform in [r_min^2, r_max^2], arg λ uniform in
// [0, max_phase]; B ~ (N(0,1) + i N(0,1)) / sqrt(2 obs_dim), C ~ (N(0,1) + i N(0,1)) / sqrt(N).
// The LRU layer's skip term D ⊙ u_t is left out: the decoder may read M_t only (a readout of
// õ_t would hand the current observation to the queries outside the memory).
//   state     (B, 2N) = [Re x (N), Im x (N)]: memory.view({B, 2, N}).select(1, 0) is Re x
//   M_0       zeros
//   tokens    (B, 1, readout) when readout is a multiple of D, else (B, 1, D) = to_tokens(y)
// Parameters: nu_log (N), theta_log (N), gamma_log (N), B (2N, obs_dim) rows [Re B; Im B],
// C (readout, 2N) columns [Re C, -Im C] (so y = C [Re x; Im x]), [to_tokens].
#include "models/linear.h"
#include "models/student_memory.h"

namespace chimera::models {

class LruMemoryImpl : public StudentMemoryImpl {
 public:
  explicit LruMemoryImpl(const StudentMemoryOptions& options);
  static StudentMemoryShape shape_of(const StudentMemoryOptions& options);

  torch::Tensor init_memory(int64_t batch) const override;                                     // (B, 2N)
  torch::Tensor update(const torch::Tensor& memory, const torch::Tensor& obs_token) override;  // (B, 2N)
  torch::Tensor memory_tokens(const torch::Tensor& memory) override;                           // (B, 1, Em)

  // The eigenvalues: (N) real and imaginary parts, and their moduli.
  torch::Tensor lambda_real() const;
  torch::Tensor lambda_imag() const;
  torch::Tensor lambda_modulus() const;

  StudentMemoryOptions options;
  torch::Tensor nu_log_, theta_log_, gamma_log_;  // (N)
  torch::Tensor b_;                               // (2N, obs_dim)
  torch::Tensor c_;                               // (readout, 2N)
  Linear to_tokens_{nullptr};          // readout -> D, only when readout % D != 0
};
TORCH_MODULE(LruMemory);

}  // namespace chimera::models
