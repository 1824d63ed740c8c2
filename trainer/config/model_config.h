#pragma once
// Model sizes (`model.*`): encoder, student, teacher, decoder. Defaults = paper.
// Each struct lists its fields once in `visit` (YAML read/write, overrides and
// key listing all reuse it) and checks itself in `validate`; cross-area checks
// live in Config::validate (config.cpp).
#include <cstdint>
#include <string>
#include <vector>

#include "models/memories/kinaema_options.h"
#include "models/memories/memory_kinds.h"
#include "models/memories/memory_options.h"
#include "trainer/config/validator.h"

namespace chimera::config {

struct EncoderConfig {
  int64_t embed_dim = 384;
  int64_t depth = 12;
  int64_t heads = 6;
  double mlp_ratio = 4.0;
  int64_t patch_size = 14;
  int64_t pos_grid = 37;  // positional embedding stored at 37x37 (DINOv2), resized to the input grid
  double layerscale_init = 1.0;
  int64_t patch_proj_dim = 64;  // each patch token 384 -> 64
  int64_t odom_dim = 64;        // odometry MLP 7 -> 64
  double odom_scale_m = 0.0;    // > 0: odometry read in units of this step and odom_scale_deg
  double odom_scale_deg = 5.0;
  std::string odom_embed = "mlp";  // mlp (paper) | linear (models/observation_encoder.h)
  std::string weights = "";     // optional DINOv2 state dict (torch.save) for every ViT; see models/vit_weights.h
  bool freeze = false;          // freezes the observation and goal encoders' ViTs

  template <class V>
  void visit(V& v) {
    v.field("embed_dim", embed_dim, "ViT embedding width");
    v.field("depth", depth, "ViT blocks");
    v.field("heads", heads, "ViT attention heads");
    v.field("mlp_ratio", mlp_ratio, "ViT MLP hidden / embed");
    v.field("patch_size", patch_size, "ViT patch size in pixels");
    v.field("pos_grid", pos_grid, "side of the stored positional-embedding grid");
    v.field("layerscale_init", layerscale_init, "LayerScale initial gamma");
    v.field("patch_proj_dim", patch_proj_dim, "per-patch projection width of the observation token");
    v.field("odom_dim", odom_dim, "odometry embedding width");
    v.field("odom_scale_m", odom_scale_m,
            "> 0: the odometry embedding reads translations in this unit (the training step, e.g. 0.10) (0 = raw u_t)");
    v.field("odom_scale_deg", odom_scale_deg, "rotation unit of the normalised odometry (the training turn)");
    v.field("odom_embed", odom_embed, "mlp (the paper's odometry MLP) | linear (one Linear: linear in u_t)");
    v.field("weights", weights, "DINOv2 state dict (torch.save of a plain dict) loaded into every ViT (empty = random init)");
    v.field("freeze", freeze, "freeze every ViT (observation and goal encoders)");
  }
  void validate(const Validator& c) const {
    c.positive("embed_dim", embed_dim);
    c.positive("depth", depth);
    c.positive("heads", heads);
    c.require(heads > 0 && embed_dim % heads == 0, "heads", "must divide encoder.embed_dim", heads);
    c.positive("mlp_ratio", mlp_ratio);
    c.positive("patch_size", patch_size);
    c.positive("pos_grid", pos_grid);
    c.positive("patch_proj_dim", patch_proj_dim);
    c.positive("odom_dim", odom_dim);
    c.non_negative("odom_scale_m", odom_scale_m);
    c.require(odom_scale_deg > 0 && odom_scale_deg < 180, "odom_scale_deg", "must be in (0, 180)", odom_scale_deg);
    c.one_of("odom_embed", odom_embed, {"mlp", "linear"});
  }
};

// `model.student.*`: the kind and Kinaema's sizes (the model's own struct; its keys sit at this level).
struct StudentConfig : models::KinaemaSizes {
  std::string kind = "kinaema";
  // `model.student.<kind>.*`: the other memories' sizes, the models' own option structs.
  models::GruMemoryOptions gru;
  models::LruMemoryOptions lru;
  models::XlstmMemoryOptions xlstm;
  models::MoogMemoryOptions moog;
  models::EmaMemoryOptions ema;

  template <class V>
  void visit(V& v) {
    v.field("kind", kind, "memory architecture: kinaema|moog|lru|ema|xlstm|gru (slots..gru_layers size kinaema)");
    KinaemaSizes::visit(v);
    v.section("gru", gru);
    v.section("lru", lru);
    v.section("xlstm", xlstm);
    v.section("moog", moog);
    v.section("ema", ema);
  }
  void validate(const Validator& c) const {
    c.one_of("kind", kind, models::student_memory_kinds());
    KinaemaSizes::validate(c);
    gru.validate(c.section("gru"));
    lru.validate(c.section("lru"));
    xlstm.validate(c.section("xlstm"));
    moog.validate(c.section("moog"));
    ema.validate(c.section("ema"));
  }
};

struct TeacherConfig {
  bool bottleneck = true;
  int64_t tokens = 20;  // B bottleneck tokens
  int64_t dim = 3072;
  int64_t layers = 7;
  int64_t heads = 24;
  double mlp_ratio = 4.0;
  bool causal = false;
  std::string timestep_index = "absolute";  // absolute | age (models/history_transformer.h)
  // none (paper) | newest: each frame's pose relative to the newest frame, integrated from the
  // odometry, embedded into its token (models/history_transformer.h; a labelled ablation).
  std::string pose_embedding = "none";

  template <class V>
  void visit(V& v) {
    v.field("bottleneck", bottleneck, "LBHT (true) or plain History Transformer (false)");
    v.field("tokens", tokens, "bottleneck tokens B");
    v.field("dim", dim, "token width E");
    v.field("layers", layers, "transformer layers");
    v.field("heads", heads, "attention heads");
    v.field("mlp_ratio", mlp_ratio, "MLP hidden / dim");
    v.field("causal", causal, "causal attention (ablation; the paper's teacher is non-causal)");
    v.field("timestep_index", timestep_index,
            "absolute (frame t of the episode) | age (steps before the newest frame) for the timestep embedding");
    v.field("pose_embedding", pose_embedding,
            "none (paper) | newest: each frame's pose relative to the newest frame, integrated from the odometry, "
            "embedded into its token (ablation)");
  }
  void validate(const Validator& c) const {
    c.positive("tokens", tokens);
    c.positive("dim", dim);
    c.positive("layers", layers);
    c.positive("heads", heads);
    c.require(heads > 0 && dim % heads == 0, "heads", "must divide model.teacher.dim", heads);
    c.positive("mlp_ratio", mlp_ratio);
    c.one_of("timestep_index", timestep_index, {"absolute", "age"});
    c.one_of("pose_embedding", pose_embedding, {"none", "newest"});
  }
};

struct DecoderConfig {
  int64_t dim = 384;  // memory tokens are reshaped to this width (3072 -> 8 x 384)
  int64_t blocks = 4;
  int64_t heads = 6;
  double mlp_ratio = 4.0;
  int64_t head_hidden = 384;  // hidden width of the MLP on CLS
  double mim_mask_ratio = 0.75;
  int64_t mim_blocks = 2;

  template <class V>
  void visit(V& v) {
    v.field("dim", dim, "decoder token width (memory reshaped to it)");
    v.field("blocks", blocks, "self-attention blocks after the cross-attention");
    v.field("heads", heads, "attention heads");
    v.field("mlp_ratio", mlp_ratio, "MLP hidden / dim");
    v.field("head_hidden", head_hidden, "hidden width of the pose MLP on CLS");
    v.field("mim_mask_ratio", mim_mask_ratio, "teacher MIM: fraction of query patches masked");
    v.field("mim_blocks", mim_blocks, "teacher MIM decoder blocks");
  }
  void validate(const Validator& c) const {
    c.positive("dim", dim);
    c.positive("blocks", blocks);
    c.positive("heads", heads);
    c.require(heads > 0 && dim % heads == 0, "heads", "must divide model.decoder.dim", heads);
    c.positive("mlp_ratio", mlp_ratio);
    c.positive("head_hidden", head_hidden);
    c.require(mim_mask_ratio > 0.0 && mim_mask_ratio < 1.0, "mim_mask_ratio", "must be in (0, 1)",
              mim_mask_ratio);
    c.positive("mim_blocks", mim_blocks);
  }
};

struct ModelConfig {
  EncoderConfig encoder;
  StudentConfig student;
  TeacherConfig teacher;
  DecoderConfig decoder;

  template <class V>
  void visit(V& v) {
    v.section("encoder", encoder);
    v.section("student", student);
    v.section("teacher", teacher);
    v.section("decoder", decoder);
  }
  void validate(const Validator& c) const {
    encoder.validate(c.section("encoder"));
    student.validate(c.section("student"));
    teacher.validate(c.section("teacher"));
    decoder.validate(c.section("decoder"));
  }
};

}  // namespace chimera::config
