#pragma once
// Tiny model options shared by the models tests (CPU, milliseconds per step).
// 28x28 images, patch 14 -> 4 patches of width 16; õ = 4*4 + 4 = 20; memory 4 slots x 32.
#include <string>

#include "models/memories/memory_factory.h"
#include "models/student_model.h"
#include "models/teacher_model.h"

namespace chimera::models::testing {

inline ViTOptions tiny_vit_options() {
  ViTOptions o;
  o.embed_dim = 16;
  o.depth = 1;
  o.heads = 2;
  o.patch_size = 14;
  o.pos_grid = 3;
  o.image_size = 28;
  return o;
}

inline ObservationEncoderOptions tiny_obs_options() {
  ObservationEncoderOptions o;
  o.vit = tiny_vit_options();
  o.patch_proj_dim = 4;
  o.odom_dim = 4;
  return o;
}

inline PoseDecoderOptions tiny_decoder_options(int64_t memory_dim, bool mask_token = false) {
  PoseDecoderOptions o;
  o.goal_encoder = tiny_vit_options();
  o.goal_encoder.mask_token = mask_token;
  o.memory_dim = memory_dim;
  o.dim = 16;
  o.blocks = 1;
  o.heads = 2;
  o.head_hidden = 16;
  return o;
}

inline KinaemaOptions tiny_kinaema_options() {
  KinaemaOptions o;
  o.obs_dim = tiny_obs_options().out_dim();
  o.slots = 4;
  o.dim = 32;
  o.layers = 1;
  o.heads = 2;
  o.gru_layers = 2;
  return o;
}

inline StudentModelOptions tiny_student_options() {
  StudentModelOptions o;
  o.obs = tiny_obs_options();
  o.memory = tiny_kinaema_options();
  o.decoder = tiny_decoder_options(o.memory.dim);
  return o;
}

// Tiny memory of any kind (models/student_memory.h), decoder width 16. Widths are chosen so
// that some kinds need the `to_tokens` map (xlstm 8, moog 24) and others do not.
inline StudentMemoryOptions tiny_memory_options(const std::string& kind) {
  StudentMemoryOptions o = tiny_kinaema_options();
  o.kind = kind;
  o.token_dim = 16;
  o.obs_patches = 4;
  o.obs_patch_dim = 4;
  o.obs_odom_dim = 4;
  o.gru.hidden = 32;
  o.lru.state = 12;
  o.lru.readout = 32;
  o.xlstm.heads = 2;
  o.xlstm.head_dim = 8;
  o.xlstm.readout_queries = 3;
  o.moog.tokens = 6;
  o.moog.dim = 24;
  o.moog.heads = 2;
  o.moog.layers = 1;
  o.ema.slots = 4;
  o.ema.dim = 32;
  return o;
}

// A tiny student whose memory is `kind` (the decoder's memory width follows the memory).
inline StudentModelOptions tiny_student_options(const std::string& kind) {
  StudentModelOptions o;
  o.obs = tiny_obs_options();
  o.memory = tiny_memory_options(kind);
  o.decoder = tiny_decoder_options(student_memory_shape(o.memory).token_dim);
  return o;
}

inline HistoryTransformerOptions tiny_transformer_options(bool bottleneck = true, bool causal = false) {
  HistoryTransformerOptions o;
  o.obs_dim = tiny_obs_options().out_dim();
  o.dim = 32;
  o.layers = 2;
  o.heads = 2;
  o.bottleneck = bottleneck;
  o.tokens = 4;
  o.causal = causal;
  return o;
}

inline TeacherModelOptions tiny_teacher_options(bool bottleneck = true, bool causal = false) {
  TeacherModelOptions o;
  o.obs = tiny_obs_options();
  o.transformer = tiny_transformer_options(bottleneck, causal);
  o.decoder = tiny_decoder_options(o.transformer.dim, /*mask_token=*/true);
  o.mim.dim = 16;
  o.mim.memory_dim = o.transformer.dim;
  o.mim.heads = 2;
  o.mim.blocks = 1;
  o.mim.patch_size = 14;
  return o;
}

}  // namespace chimera::models::testing
