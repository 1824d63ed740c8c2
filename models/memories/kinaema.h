#pragma once
// Kinaema recurrent memory (the student's update function), DESIGN.md §4:
//   M^c_b   = correction([M_{t-1,b} + e_b, õ_t])            (E + obs_dim -> E per slot)
//   M~      = norm(blocks(M^c))                             (pre-LN self-attention over the B slots)
//   M_{t,b} = gate(input = M~_b, hidden = M_{t-1,b})       (stack of GRU cells shared by all slots)
// Parameters: memory0 (S, E) = M_0, slot_embed (S, E) = e_b, correction, blocks.{i}, norm, gate.
// The update costs O(1) in t: it sees only M_{t-1} and õ_t. One of the student memories
// (models/student_memory.h): memory_tokens is the identity.
#include <torch/torch.h>

#include "models/linear.h"

#include "models/gru_gate.h"
#include "models/memories/kinaema_options.h"
#include "models/student_memory.h"
#include "models/transformer_block.h"

namespace chimera::models {

class KinaemaImpl : public StudentMemoryImpl {
 public:
  explicit KinaemaImpl(const KinaemaOptions& options);
  static StudentMemoryShape shape_of(const KinaemaOptions& options);

  // The learned M_0 for a batch: (B, S, E) (an expanded view; do not write into it).
  torch::Tensor init_memory(int64_t batch) const override;
  // memory (B, S, E), obs_token (B, obs_dim) -> (B, S, E)
  // = update_projected(memory, project_observations(obs_token)).
  torch::Tensor update(const torch::Tensor& memory, const torch::Tensor& obs_token) override;
  // The memory-independent half of the correction layer, W_o õ + bias: (..., obs_dim) -> (..., E).
  // Linear in õ alone, so a rollout can compute it for all T steps in one matmul before its loop.
  torch::Tensor project_observations(const torch::Tensor& obs_token);
  // The update from that projection: memory (B, S, E), obs_proj (B, E) -> (B, S, E).
  torch::Tensor update_projected(const torch::Tensor& memory, const torch::Tensor& obs_proj);
  // StudentMemoryImpl's split: project_observations and update_projected.
  torch::Tensor prepare_observations(const torch::Tensor& obs) override { return project_observations(obs); }
  torch::Tensor update_prepared(const torch::Tensor& memory, const torch::Tensor& prepared) override {
    return update_projected(memory, prepared);
  }
  // The memory itself: (B, S, E) (the decoder splits each slot into E / D tokens).
  torch::Tensor memory_tokens(const torch::Tensor& memory) override { return memory; }

  KinaemaOptions options;
  torch::Tensor memory0_;     // (S, E)
  torch::Tensor slot_embed_;  // (S, E)
  Linear correction_{nullptr};  // (E + obs_dim) -> E; input laid out [memory slot, õ_t]
  torch::nn::ModuleList blocks_{nullptr};
  torch::nn::LayerNorm norm_{nullptr};
  GruGate gate_{nullptr};
};
TORCH_MODULE(Kinaema);

}  // namespace chimera::models
