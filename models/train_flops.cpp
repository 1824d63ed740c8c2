#include "models/train_flops.h"

#include "models/model_stats.h"

namespace chimera::models {

double teacher_train_flops(const TeacherModelOptions& o, int64_t frames, int64_t queries) {
  const int64_t memory_tokens = o.transformer.bottleneck ? o.transformer.tokens : frames;
  const double forward = static_cast<double>(frames) * observation_encoder_flops(o.obs) +
                         history_transformer_flops(o.transformer, frames) +
                         pose_decoder_flops(o.decoder, memory_tokens, queries) +
                         static_cast<double>(queries) * vit_flops(o.decoder.goal_encoder) +
                         mim_head_flops(o.mim, o.decoder.goal_encoder.num_patches(), memory_tokens, queries);
  return 3.0 * forward;
}

double student_train_flops(const StudentModelOptions& o, int64_t frames, int64_t segments, int64_t queries) {
  const double per_frame = observation_encoder_flops(o.obs) + student_memory_update_flops(o.memory);
  const double per_segment = student_memory_readout_flops(o.memory) + pose_decoder_flops(o.decoder, o.memory.slots, 0);
  const double per_query = pose_decoder_query_flops(o.decoder, o.memory.slots);
  return 3.0 * (static_cast<double>(frames) * per_frame + static_cast<double>(segments) * per_segment +
                static_cast<double>(queries) * per_query);
}

double encoder_pretrain_flops(const ViTOptions& vit) {
  const double head =
      2.0 * static_cast<double>(vit.num_patches() * vit.embed_dim * vit.patch_size * vit.patch_size * 3);
  return 3.0 * (vit_flops(vit) + head);
}

}  // namespace chimera::models
