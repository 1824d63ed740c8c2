#include "models/teacher_model.h"

#include <c10/core/impl/LocalDispatchKeySet.h>

#include "models/pose.h"

namespace chimera::models {

TeacherModelImpl::TeacherModelImpl(const TeacherModelOptions& o) : options(o) {
  const int64_t pose_channels = o.transformer.pose_embedding ? kFramePoseChannels : 0;
  TORCH_CHECK(o.transformer.obs_dim == o.obs.out_dim() + pose_channels, "TeacherModel: transformer.obs_dim (",
              o.transformer.obs_dim, ") must equal the observation token width (", o.obs.out_dim(), ") plus ",
              pose_channels, " frame-pose channels");
  TORCH_CHECK(o.decoder.memory_dim == o.transformer.dim && o.mim.memory_dim == o.transformer.dim,
              "TeacherModel: decoder and MIM memory_dim must equal transformer.dim (", o.transformer.dim, ")");
  TORCH_CHECK(o.decoder.goal_encoder.mask_token, "TeacherModel: the goal encoder needs a mask_token for MIM");
  TORCH_CHECK(o.mim.dim == o.decoder.dim && o.mim.patch_size == o.decoder.goal_encoder.patch_size,
              "TeacherModel: MIM head dim/patch_size must match the goal encoder");
  TORCH_CHECK(o.mim_mask_ratio > 0.0 && o.mim_mask_ratio < 1.0, "TeacherModel: mim_mask_ratio must be in (0, 1)");
  obs_encoder_ = register_module("obs_encoder", ObservationEncoder(o.obs));
  transformer_ = register_module("transformer", HistoryTransformer(o.transformer));
  decoder_ = register_module("decoder", PoseDecoder(o.decoder));
  mim_head_ = register_module("mim_head", MimHead(o.mim));
}

torch::Tensor TeacherModelImpl::encode_frames(const torch::Tensor& images, const torch::Tensor& odometry) {
  auto obs = obs_encoder_->encode_sequence(images, odometry);
  if (!options.transformer.pose_embedding) return obs;
  const c10::impl::ExcludeDispatchKeyGuard no_autocast(c10::autocast_dispatch_keyset);  // 800 composed steps in float32
  const auto u = odometry.to(torch::kFloat32);
  const auto poses = integrate_odometry(identity_pose({u.size(0)}, u.options()), u);  // (B, T, 7)
  return torch::cat({obs.to(torch::kFloat32), poses}, 2);
}

torch::Tensor TeacherModelImpl::mim(const MemoryTokens& memory, const torch::Tensor& goal_images,
                                    const torch::Tensor& mask) {
  TORCH_CHECK(goal_images.dim() == 5, "TeacherModel::mim: goal_images must be (B, Q, 3, H, W), got ", goal_images.sizes());
  const int64_t b = goal_images.size(0), q = goal_images.size(1);
  TORCH_CHECK(mask.dim() == 3 && mask.size(0) == b && mask.size(1) == q, "TeacherModel::mim: mask must be (B=", b,
              ", Q=", q, ", P), got ", mask.sizes());
  auto tokens = decoder_->goal_encoder_->forward(goal_images.flatten(0, 1), mask.flatten(0, 1));  // (B*Q, P, D)
  tokens = tokens.view({b, q, tokens.size(1), tokens.size(2)});
  return mim_head_->forward(memory.tokens, tokens, memory.valid);
}

void TeacherModelImpl::set_activation_checkpointing(const ActivationCheckpointing& setting) {
  const int64_t chunk = setting.encoder ? setting.encoder_chunk : 0;
  obs_encoder_->vit_->set_activation_checkpointing(chunk);
  decoder_->goal_encoder_->set_activation_checkpointing(chunk);
  // Per block: each stores its input (B, T + S, E), ~1/16 of what the block would keep.
  for (const auto& block : *transformer_->blocks_) {
    block->as<TransformerBlock>()->set_activation_checkpointing(setting.sequence);
  }
}

torch::Tensor TeacherModelImpl::mim_mask(const torch::Tensor& goal_images) const {
  TORCH_CHECK(goal_images.dim() == 5, "TeacherModel::mim_mask: goal_images must be (B, Q, 3, H, W)");
  const int64_t b = goal_images.size(0), q = goal_images.size(1), p = options.decoder.goal_encoder.patch_size;
  const int64_t patches = (goal_images.size(3) / p) * (goal_images.size(4) / p);
  return random_patch_mask(b * q, patches, options.mim_mask_ratio, goal_images.device()).view({b, q, patches});
}

}  // namespace chimera::models
