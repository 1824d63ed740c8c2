#pragma once
// The Kinaema student: its own observation encoder, the recurrent memory and a pose decoder.
// Submodules: obs_encoder, memory (Kinaema), decoder (PoseDecoder with its own goal ViT).
//
// A training step typically runs
//   obs = encode_frames(images (B, T, 3, H, W), odometry (B, T, 7))    // (B, T, obs_dim), one ViT batch
//   m = init_memory(B)                                                 // (B, S, E)
//   for t: m = update(m, obs.select(1, t))                             // (B, S, E), O(1) in t
//   pose = decode(m, goal_images (B, Q, 3, H, W))                      // (B, Q, 12)
// and may encode goal images once with encode_goals and reuse them via decode_tokens.
#include <torch/torch.h>

#include "models/kinaema.h"
#include "models/observation_encoder.h"
#include "models/pose_decoder.h"

namespace chimera::models {

struct StudentModelOptions {
  ObservationEncoderOptions obs;
  KinaemaOptions memory;     // memory.obs_dim must equal obs.out_dim()
  PoseDecoderOptions decoder;  // decoder.memory_dim must equal memory.dim
};

class StudentModelImpl : public torch::nn::Module {
 public:
  explicit StudentModelImpl(const StudentModelOptions& options);

  // images (B, T, 3, H, W), odometry (B, T, 7) -> (B, T, obs_dim)
  torch::Tensor encode_frames(const torch::Tensor& images, const torch::Tensor& odometry) {
    return obs_encoder_->encode_sequence(images, odometry);
  }
  torch::Tensor init_memory(int64_t batch) const { return memory_->init_memory(batch); }  // (B, S, E)
  // memory (B, S, E), obs_token (B, obs_dim) -> (B, S, E)
  torch::Tensor update(const torch::Tensor& memory, const torch::Tensor& obs_token) {
    return memory_->update(memory, obs_token);
  }
  // memory (B, S, E), goal_images (B, Q, 3, H, W) -> (B, Q, 12)
  torch::Tensor decode(const torch::Tensor& memory, const torch::Tensor& goal_images) {
    return decoder_->forward(memory, goal_images);
  }
  // goal_images (B, Q, 3, H, W) -> (B, Q, P, D)
  torch::Tensor encode_goals(const torch::Tensor& goal_images) { return decoder_->encode_goals(goal_images); }
  // memory (B, S, E), goal_tokens (B, Q, P, D) -> (B, Q, 12)
  torch::Tensor decode_tokens(const torch::Tensor& memory, const torch::Tensor& goal_tokens) {
    return decoder_->decode_tokens(memory, goal_tokens);
  }

  StudentModelOptions options;
  ObservationEncoder obs_encoder_{nullptr};
  Kinaema memory_{nullptr};
  PoseDecoder decoder_{nullptr};
};
TORCH_MODULE(StudentModel);

}  // namespace chimera::models
