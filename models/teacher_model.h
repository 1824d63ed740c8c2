#pragma once
// The teacher: its own observation encoder, the LBHT (or History Transformer), the pose
// decoder and the MIM head. Submodules: obs_encoder, transformer, decoder, mim_head.
// The MIM head reads the decoder's goal encoder run with patches masked (its mask_token).
//
// Encoding frames is separate from running the transformer, so the cache builder encodes an
// episode once and runs many prefixes:
//   obs  = encode_frames(images (B, T, 3, H, W), odometry (B, T, 7))      // (B, T, obs_dim)
//   bt   = bottleneck(obs.expand/repeat per prefix, lengths (B))           // (B, S, E) = B̃
// Training:
//   mem  = memory(obs, lengths)                                           // MemoryTokens
//   pose = decode(mem, goal_images (B, Q, 3, H, W))                       // (B, Q, 12)
//   mask = random_patch_mask(B*Q, P, mim_mask_ratio).view({B, Q, P})
//   pred = mim(mem, goal_images, mask)                                    // (B, Q, P, p*p*3)
//   loss = rpe_loss(pose, target) + mim_loss(pred, goal_images, mask, p)
#include <torch/torch.h>

#include "models/activation_checkpoint.h"
#include "models/history_transformer.h"
#include "models/mim_head.h"
#include "models/observation_encoder.h"
#include "models/pose_decoder.h"

namespace chimera::models {

struct TeacherModelOptions {
  ObservationEncoderOptions obs;
  HistoryTransformerOptions transformer;  // transformer.obs_dim must equal obs.out_dim()
  PoseDecoderOptions decoder;             // decoder.goal_encoder.mask_token must be true (MIM)
  MimHeadOptions mim;
  double mim_mask_ratio = 0.75;
};

class TeacherModelImpl : public torch::nn::Module {
 public:
  explicit TeacherModelImpl(const TeacherModelOptions& options);

  // images (B, T, 3, H, W), odometry (B, T, 7) -> (B, T, obs_dim): õ_t, and with
  // transformer.pose_embedding each frame's pose in the first frame, integrated from the odometry
  // (float32; odometry[:, 0] is the identity), as the last kFramePoseChannels channels.
  torch::Tensor encode_frames(const torch::Tensor& images, const torch::Tensor& odometry);
  // obs (B, T, obs_dim), lengths (B) -> B̃ (B, S, E)   (LBHT only)
  torch::Tensor bottleneck(const torch::Tensor& obs, const torch::Tensor& lengths = {}) {
    return transformer_->bottleneck(obs, lengths);
  }
  // obs (B, T, obs_dim), lengths (B), step_offsets (B) (training's random timestep offsets)
  // -> what the decoders attend to
  MemoryTokens memory(const torch::Tensor& obs, const torch::Tensor& lengths = {},
                      const torch::Tensor& step_offsets = {}) {
    return transformer_->memory(obs, lengths, step_offsets);
  }
  // memory, goal_images (B, Q, 3, H, W) -> (B, Q, 12)
  torch::Tensor decode(const MemoryTokens& memory, const torch::Tensor& goal_images) {
    return decoder_->forward(memory.tokens, goal_images, memory.valid);
  }
  // memory, goal_images (B, Q, 3, H, W), mask (B, Q, P) bool true = masked -> (B, Q, P, p*p*3)
  torch::Tensor mim(const MemoryTokens& memory, const torch::Tensor& goal_images, const torch::Tensor& mask);
  // A fresh random MIM mask for goal_images (B, Q, 3, H, W): (B, Q, P) bool
  torch::Tensor mim_mask(const torch::Tensor& goal_images) const;

  // Recompute instead of store (training only; results unchanged): `encoder` = both ViTs in
  // chunks, `sequence` = every transformer block over the T + S tokens. Default: all off.
  void set_activation_checkpointing(const ActivationCheckpointing& setting);

  TeacherModelOptions options;
  ObservationEncoder obs_encoder_{nullptr};
  HistoryTransformer transformer_{nullptr};
  PoseDecoder decoder_{nullptr};
  MimHead mim_head_{nullptr};
};
TORCH_MODULE(TeacherModel);

}  // namespace chimera::models
