#pragma once
// The student: its own observation encoder, a recurrent memory of `options.memory.kind`
// (models/student_memory.h: kinaema, gru, lru, xlstm, moog, ema) and a pose decoder.
// Submodules: obs_encoder, memory (a StudentMemoryImpl), decoder (PoseDecoder with its own
// goal ViT), [distill_map].
//
// A training step typically runs
//   obs = encode_frames(images (B, T, 3, H, W), odometry (B, T, 7))    // (B, T, obs_dim), one ViT batch
//   m = init_memory(B)                                                 // (B, state...) (kinaema: (B, S, E))
//   for t: m = update(m, obs.select(1, t))                             // same shape, O(1) in t
//   pose = decode(m, goal_images (B, Q, 3, H, W))                      // (B, Q, 12)
// and may encode goal images once with encode_goals and reuse them via decode_tokens.
// The decoder attends to memory_->memory_tokens(m); for Kinaema that is m itself.
#include <torch/torch.h>

#include "models/linear.h"

#include <memory>

#include "models/activation_checkpoint.h"
#include "models/observation_encoder.h"
#include "models/pose_decoder.h"
#include "models/student_memory.h"

namespace chimera::models {

struct StudentModelOptions {
  ObservationEncoderOptions obs;
  // memory.obs_dim must equal obs.out_dim(); memory.token_dim and the õ layout fields
  // (obs_patches, obs_patch_dim, obs_odom_dim) are set from decoder.dim and obs here.
  StudentMemoryOptions memory;
  PoseDecoderOptions decoder;  // decoder.memory_dim must equal the memory's token width
  // > 0 and different from the memory's slot width (or distill_map_always): distill_memory maps
  // every slot through a learned Linear(slot_dim -> distill_dim) ("distill_map"); 0 = no map
  // (slots used as they are).
  int64_t distill_dim = 0;
  // The map even at equal widths: Kinaema's slots lie in (-1, 1) (a gated mix of tanh outputs),
  // the teacher's bottleneck (a LayerNorm output) partly outside; the map lets L_dist reach zero.
  bool distill_map_always = false;
};

class StudentModelImpl : public torch::nn::Module {
 public:
  explicit StudentModelImpl(const StudentModelOptions& options);

  // images (B, T, 3, H, W), odometry (B, T, 7) -> (B, T, obs_dim)
  torch::Tensor encode_frames(const torch::Tensor& images, const torch::Tensor& odometry) {
    return obs_encoder_->encode_sequence(images, odometry);
  }
  torch::Tensor init_memory(int64_t batch) const { return memory_->init_memory(batch); }  // (B, state...)
  // memory (B, state...), obs_token (B, obs_dim) -> (B, state...)
  torch::Tensor update(const torch::Tensor& memory, const torch::Tensor& obs_token);
  // The same update split for a rollout (StudentMemoryImpl::prepare_observations):
  //   obs (B, T, obs_dim) -> prepared (B, T, ·), once; then per step
  //   update_prepared(memory, prepared.select(1, t)) == update(memory, obs.select(1, t)).
  torch::Tensor prepare_observations(const torch::Tensor& obs) { return memory_->prepare_observations(obs); }
  torch::Tensor update_prepared(const torch::Tensor& memory, const torch::Tensor& prepared);
  // memory (B, state...), goal_images (B, Q, 3, H, W) -> (B, Q, 12)
  torch::Tensor decode(const torch::Tensor& memory, const torch::Tensor& goal_images) {
    return decoder_->forward(memory_->memory_tokens(memory), goal_images);
  }
  // goal_images (B, Q, 3, H, W) -> (B, Q, P, D)
  torch::Tensor encode_goals(const torch::Tensor& goal_images) { return decoder_->encode_goals(goal_images); }
  // memory (B, state...), goal_tokens (B, Q, P, D) -> (B, Q, 12)
  torch::Tensor decode_tokens(const torch::Tensor& memory, const torch::Tensor& goal_tokens) {
    return decoder_->decode_tokens(memory_->memory_tokens(memory), goal_tokens);
  }

  // Values of the memory state per sample (Table 1's "Mem size").
  int64_t memory_values() const { return memory_->memory_values(); }
  const StudentMemoryShape& memory_shape() const { return memory_->shape(); }
  // True when the memory is a bank of `teacher_tokens` slots, i.e. distill_memory gives the
  // teacher's bottleneck shape (the slots through distill_map when it exists).
  bool distillable(int64_t teacher_tokens) const;
  // memory (B, state...) -> (B, slots, distill_dim or slot_dim), what L_dist compares with B̃.
  torch::Tensor distill_memory(const torch::Tensor& memory);

  // Recompute instead of store (training only; results unchanged): `encoder` = both ViTs in
  // chunks, `sequence` = each recurrent update, whatever the memory kind. Default: all off.
  void set_activation_checkpointing(const ActivationCheckpointing& setting);

  StudentModelOptions options;
  ObservationEncoder obs_encoder_{nullptr};
  std::shared_ptr<StudentMemoryImpl> memory_;
  PoseDecoder decoder_{nullptr};
  Linear distill_map_{nullptr};  // slot_dim -> distill_dim, see StudentModelOptions

 private:
  bool checkpoint_update_ = false;
};
TORCH_MODULE(StudentModel);

}  // namespace chimera::models
