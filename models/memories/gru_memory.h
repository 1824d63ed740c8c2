#pragma once
// GRU student memory (Cho et al. 2014; Table 1 "GRU", 3.1k values): the hidden state of one
// GRU cell is the whole memory.
//   state     (B, H)                      H = gru.hidden (paper: 3072)
//   M_0       learned h0 (H)
//   update    M_t = GRUCell(input = õ_t, hidden = M_{t-1})   (O(1) in t)
//   tokens    (B, 1, H) when H is a multiple of D (the decoder splits it into H / D tokens),
//             else (B, 1, D) = to_tokens(M_t)
// Parameters: h0, cell (GRUCell obs_dim -> H), [to_tokens].
#include "models/linear.h"
#include "models/student_memory.h"

namespace chimera::models {

class GruMemoryImpl : public StudentMemoryImpl {
 public:
  explicit GruMemoryImpl(const StudentMemoryOptions& options);
  static StudentMemoryShape shape_of(const StudentMemoryOptions& options);

  torch::Tensor init_memory(int64_t batch) const override;                                     // (B, H)
  torch::Tensor update(const torch::Tensor& memory, const torch::Tensor& obs_token) override;  // (B, H)
  torch::Tensor memory_tokens(const torch::Tensor& memory) override;                           // (B, 1, Em)

  StudentMemoryOptions options;
  torch::Tensor h0_;                      // (H)
  torch::nn::GRUCell cell_{nullptr};      // obs_dim -> H
  Linear to_tokens_{nullptr};  // H -> D, only when H % D != 0
};
TORCH_MODULE(GruMemory);

}  // namespace chimera::models
