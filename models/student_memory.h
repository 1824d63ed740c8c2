#pragma once
// The student's recurrent memory, whatever its architecture (`model.student.kind`):
//   m   = init_memory(B)                 (B, state...)   the state M_0
//   m   = update(m, õ_t)                 (B, state...)   M_t from M_{t-1} and õ_t only: O(1) in t
//   tok = memory_tokens(m)               (B, S, Em)      what the pose decoder attends to
//                                                        (Em a multiple of the decoder width D;
//                                                        the decoder splits each token into Em/D)
// The state is always ONE tensor whose shape never depends on t, so the training loops
// (detach at bptt points, snapshots, CUDA-graph steps) treat every kind alike. Multi-part
// states are packed into one flat tensor; each kind documents its views.
//
// Kinds (Table 1 of the paper; default sizes = the paper's memory sizes):
//   kinaema  (B, S, E)       20 x 3072            = 61,440 values    models/memories/kinaema.h
//   gru      (B, H)          3072                 =  3,072           models/memories/gru_memory.h
//   lru      (B, 2N) re|im   N = 1536 complex     =  3,072           models/memories/lru_memory.h
//   xlstm    (B, C|n|m)      4 heads x 768 x 768  = 2,359,296 (C) + 3,072 (n) + 4 (m)
//                                                                    models/memories/xlstm_memory.h
//   moog     (B, S, E)       1024 x 512           = 524,288          models/memories/moog_memory.h
//   ema      (B, S, E)       20 x 7680            = 153,600          models/memories/ema_memory.h
//
// Slot structure (distillation): kinds whose state is a bank of slots (kinaema, moog, ema)
// expose it as (B, slots, slot_dim) through slot_view(); flat states (gru, lru, xlstm) have
// none. A slot bank with as many slots as the teacher has bottleneck tokens can be distilled
// (per slot, through a learned Linear(slot_dim -> teacher dim) when the widths differ); see
// StudentModelImpl::distill_memory.
#include <torch/torch.h>

#include <memory>
#include <string>
#include <vector>

#include "models/memories/kinaema_options.h"
#include "models/memories/memory_kinds.h"
#include "models/memories/memory_options.h"

namespace chimera::models {

// Kinaema's fields are the base (so `options.memory.slots` etc. keep meaning Kinaema's
// sizes, as `model.student.slots` does); the other kinds have their own sub-structs.
struct StudentMemoryOptions : KinaemaOptions {
  StudentMemoryOptions() = default;
  StudentMemoryOptions(const KinaemaOptions& kinaema) : KinaemaOptions(kinaema) {}  // NOLINT: implicit on purpose

  std::string kind = "kinaema";  // kinaema | gru | lru | xlstm | moog | ema
  int64_t token_dim = 384;       // D, the decoder token width (StudentModel sets it from its decoder)
  // Layout of õ_t = [P patches x patch_dim, odometry odom_dim] (MooG cuts it into P + 1 tokens).
  int64_t obs_patches = 64;
  int64_t obs_patch_dim = 64;
  int64_t obs_odom_dim = 64;
  GruMemoryOptions gru;
  LruMemoryOptions lru;
  XlstmMemoryOptions xlstm;
  MoogMemoryOptions moog;
  EmaMemoryOptions ema;
};

// Shapes of a memory, known from its options alone (nothing is allocated).
struct StudentMemoryShape {
  std::vector<int64_t> state;  // per-sample state shape: init_memory(B) is (B, state...)
  int64_t values = 0;          // values carried from step to step = prod(state)
  int64_t tokens = 0;          // memory_tokens(): (B, tokens, token_dim)
  int64_t token_dim = 0;       //   token_dim is a multiple of the decoder width D
  int64_t slots = 0;           // slot bank (B, slots, slot_dim); 0 = flat state, no slots
  int64_t slot_dim = 0;
};

class StudentMemoryImpl : public torch::nn::Module {
 public:
  ~StudentMemoryImpl() override = default;

  // M_0 for a batch: (B, state...) (may be an expanded view; do not write into it).
  virtual torch::Tensor init_memory(int64_t batch) const = 0;
  // memory (B, state...), obs_token (B, obs_dim) -> (B, state...)
  virtual torch::Tensor update(const torch::Tensor& memory, const torch::Tensor& obs_token) = 0;
  // memory (B, state...) -> (B, tokens, token_dim) for the pose decoder
  virtual torch::Tensor memory_tokens(const torch::Tensor& memory) = 0;
  // A rollout's split of update() into what does not depend on the memory, done for all
  // steps at once before the loop, and the rest, per step:
  //   update(m, õ_t) == update_prepared(m, prepare_observations(õ)[:, t])
  // obs (B, T, obs_dim) -> (B, T, prepared width); the default prepares nothing (identity).
  // Kinaema: the õ half of its correction layer (one matmul for T steps instead of T).
  virtual torch::Tensor prepare_observations(const torch::Tensor& obs) { return obs; }
  // memory (B, state...), prepared (B, prepared width) -> (B, state...)
  virtual torch::Tensor update_prepared(const torch::Tensor& memory, const torch::Tensor& prepared) {
    return update(memory, prepared);
  }
  torch::Tensor forward(const torch::Tensor& memory, const torch::Tensor& obs_token) {
    return update(memory, obs_token);
  }

  const StudentMemoryShape& shape() const { return shape_; }
  int64_t memory_values() const { return shape_.values; }
  // memory (B, state...) -> (B, slots, slot_dim); undefined for flat states.
  torch::Tensor slot_view(const torch::Tensor& memory) const;
  // Checks memory (B, state...) and returns B; `who` names the caller in the message.
  int64_t check_memory(const torch::Tensor& memory, const char* who) const;
  // Checks obs_token (B, obs_dim).
  void check_obs(const torch::Tensor& obs_token, int64_t batch, int64_t obs_dim, const char* who) const;

 protected:
  StudentMemoryShape shape_;
};

// Width of the decoder tokens made from memory tokens of width E: E itself when it is a
// multiple of the decoder width D (the decoder splits it), else D through a learned
// Linear(E -> D) (registered as `to_tokens` by the memories that need it).
inline int64_t mapped_token_dim(int64_t e, int64_t d) { return e % d == 0 ? e : d; }

// The shape of a memory that is a bank of `slots` tokens of width `dim` (Kinaema, MooG, EMA),
// exposed to a decoder of token width `token_dim` (mapped_token_dim).
inline StudentMemoryShape slot_bank_shape(int64_t slots, int64_t dim, int64_t token_dim) {
  StudentMemoryShape s;
  s.state = {slots, dim};
  s.values = slots * dim;
  s.tokens = s.slots = slots;
  s.token_dim = mapped_token_dim(dim, token_dim);
  s.slot_dim = dim;
  return s;
}

}  // namespace chimera::models
