#pragma once
// Model sizes (`model.*`): encoder, student, teacher, decoder. Defaults = paper.
// Each struct lists its fields once in `visit` (YAML read/write, overrides and
// key listing all reuse it) and checks itself in `validate`; cross-area checks
// live in Config::validate (config.cpp).
#include <cstdint>
#include <string>
#include <vector>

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

// `model.student.<kind>.*`: sizes of the alternative student memories (Table 1 baselines;
// defaults give the paper's memory sizes, see models/student_memory.h).
struct GruMemoryConfig {
  int64_t hidden = 3072;
  template <class V>
  void visit(V& v) {
    v.field("hidden", hidden, "gru: hidden state width H (the memory: H values)");
  }
  void validate(const Validator& c) const { c.positive("hidden", hidden); }
};

struct LruMemoryConfig {
  int64_t state = 1536;
  int64_t readout = 3072;
  double r_min = 0.9;
  double r_max = 0.999;
  double max_phase = 6.283185307179586;
  template <class V>
  void visit(V& v) {
    v.field("state", state, "lru: complex state dimensions N (the memory: 2N real values)");
    v.field("readout", readout, "lru: width of the readout Re(C x) the decoder attends to");
    v.field("r_min", r_min, "lru: smallest eigenvalue modulus at init (ring init)");
    v.field("r_max", r_max, "lru: largest eigenvalue modulus at init (< 1)");
    v.field("max_phase", max_phase, "lru: eigenvalue phases drawn in [0, max_phase] at init");
  }
  void validate(const Validator& c) const {
    c.positive("state", state);
    c.positive("readout", readout);
    c.require(r_min >= 0.0 && r_min < 1.0, "r_min", "must be in [0, 1)", r_min);
    c.require(r_max > r_min && r_max < 1.0, "r_max", "must be in (model.student.lru.r_min, 1)", r_max);
    c.positive("max_phase", max_phase);
  }
};

struct XlstmMemoryConfig {
  int64_t heads = 4;
  int64_t head_dim = 768;
  int64_t readout_queries = 20;
  std::string forget_gate = "sigmoid";
  template <class V>
  void visit(V& v) {
    v.field("heads", heads, "xlstm: mLSTM heads H");
    v.field("head_dim", head_dim, "xlstm: d_k = d_v per head (memory: H (d^2 + d + 1) values)");
    v.field("readout_queries", readout_queries, "xlstm: learned queries per head reading C for the decoder");
    v.field("forget_gate", forget_gate, "xlstm: sigmoid|exp forget gate");
  }
  void validate(const Validator& c) const {
    c.positive("heads", heads);
    c.positive("head_dim", head_dim);
    c.positive("readout_queries", readout_queries);
    c.one_of("forget_gate", forget_gate, {"sigmoid", "exp"});
  }
};

struct MoogMemoryConfig {
  int64_t tokens = 1024;
  int64_t dim = 512;
  int64_t heads = 8;
  int64_t layers = 1;
  double mlp_ratio = 4.0;
  template <class V>
  void visit(V& v) {
    v.field("tokens", tokens, "moog: memory tokens S");
    v.field("dim", dim, "moog: token width E");
    v.field("heads", heads, "moog: attention heads (predictor and corrector)");
    v.field("layers", layers, "moog: predictor transformer blocks");
    v.field("mlp_ratio", mlp_ratio, "moog: MLP hidden / dim");
  }
  void validate(const Validator& c) const {
    c.positive("tokens", tokens);
    c.positive("dim", dim);
    c.positive("heads", heads);
    c.require(heads > 0 && dim % heads == 0, "heads", "must divide model.student.moog.dim", heads);
    c.positive("layers", layers);
    c.positive("mlp_ratio", mlp_ratio);
  }
};

struct EmaMemoryConfig {
  int64_t slots = 20;
  int64_t dim = 7680;
  template <class V>
  void visit(V& v) {
    v.field("slots", slots, "ema: memory slots S, each with its own learned decay");
    v.field("dim", dim, "ema: slot width E");
  }
  void validate(const Validator& c) const {
    c.positive("slots", slots);
    c.positive("dim", dim);
  }
};

struct StudentConfig {
  std::string kind = "kinaema";
  int64_t slots = 20;  // B
  int64_t dim = 3072;  // E
  int64_t layers = 3;
  int64_t heads = 24;
  double mlp_ratio = 4.0;
  int64_t gru_layers = 3;
  GruMemoryConfig gru;
  LruMemoryConfig lru;
  XlstmMemoryConfig xlstm;
  MoogMemoryConfig moog;
  EmaMemoryConfig ema;

  template <class V>
  void visit(V& v) {
    v.field("kind", kind, "memory architecture: kinaema|moog|lru|ema|xlstm|gru (slots..gru_layers size kinaema)");
    v.field("slots", slots, "kinaema: memory slots B");
    v.field("dim", dim, "kinaema: slot width E");
    v.field("layers", layers, "kinaema: self-attention layers over the slots");
    v.field("heads", heads, "kinaema: attention heads");
    v.field("mlp_ratio", mlp_ratio, "kinaema: MLP hidden / dim");
    v.field("gru_layers", gru_layers, "kinaema: stacked GRU cells of the shared gate");
    v.section("gru", gru);
    v.section("lru", lru);
    v.section("xlstm", xlstm);
    v.section("moog", moog);
    v.section("ema", ema);
  }
  void validate(const Validator& c) const {
    c.one_of("kind", kind, {"kinaema", "moog", "lru", "ema", "xlstm", "gru"});
    c.positive("slots", slots);
    c.positive("dim", dim);
    c.positive("layers", layers);
    c.positive("heads", heads);
    c.require(heads > 0 && dim % heads == 0, "heads", "must divide model.student.dim", heads);
    c.positive("mlp_ratio", mlp_ratio);
    c.positive("gru_layers", gru_layers);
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
