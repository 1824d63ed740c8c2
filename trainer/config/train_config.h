#pragma once
// Training settings: `train.*` (teacher + shared), `distill.*`, `cache.*`, `optim.*`.
// Each struct lists its fields once in `visit` (YAML read/write, overrides and
// key listing all reuse it) and checks itself in `validate`; cross-area checks
// live in Config::validate (config.cpp).
#include <cstdint>
#include <string>
#include <vector>

#include "trainer/config/validator.h"

namespace chimera::config {

struct TrainConfig {
  int64_t min_len = 50;
  int64_t max_len = 400;
  // Length curriculum for the teacher: the longest T grows linearly from min_len to max_len over
  // the first this many steps (0 = off: T ~ U[min_len, max_len] from the start). From scratch at
  // small sizes the teacher learns to match views and compose odometry on short sequences first
  // (docs/results/2026-12-18-cpu-teacher-checks).
  int64_t length_ramp_steps = 0;
  // Steps at T = min_len before that ramp starts: the skill is learnt on short sequences, then
  // carried to long ones (a T = 25 teacher ramped to 100 beats the prior on new scenes where a
  // ramp from the first step did not: docs/results/2026-12-18-cpu-teacher-checks §5).
  int64_t length_hold_steps = 0;
  int64_t batch_size = 32;  // global, split over ranks
  int64_t epochs = 600;
  int64_t steps = 0;  // > 0 overrides epochs
  int64_t queries = 16;  // query views per sequence (at the end of the prefix)
  // Teacher: each training sequence's timestep indices are shifted by a per-sample offset drawn
  // from [0, this] (0 = off), so indices a longer test sequence reaches have been trained on.
  int64_t timestep_offset_max = 0;
  // Teacher: each frame's odometry is replaced by the identity (no motion reported) with this
  // probability in training, so the model learns to read motion from the images too.
  double odometry_dropout = 0.0;
  // Teacher, a labelled ablation (not the paper's recipe): each training sequence's world is
  // scaled by a per-sample factor drawn log-uniformly from [1/this, this] (1 = off): odometry
  // translations and query positions together, so the odometry path sees step lengths beyond
  // the one trained action. Rotations are left alone (no world scaling changes an angle).
  double translation_scale_max = 1.0;
  double rpe_weight = 1.0;
  double mim_weight = 1.0;
  bool bf16 = true;  // autocast on GPU; ignored on CPU
  int64_t seed = 0;
  int64_t log_every = 10;
  int64_t max_bad_steps = 10;
  double max_minutes = 0.0;  // > 0: checkpoint and exit cleanly before this wall time
  std::string out = "runs/teacher";
  std::string device = "auto";  // auto | cpu | cuda
  // Recompute in backward instead of storing activations (models/activation_checkpoint.h):
  // none | encoder (every ViT) | full (+ teacher blocks, student recurrent update). "full" is what
  // the paper sizes need on 80 GB (the student's rollout above all); same losses and gradients.
  std::string activation_checkpointing = "full";
  int64_t recompute_chunk = 256;  // images per recomputed ViT chunk (backward holds one chunk)
  // Student training: each recurrent update one autograd node replaying CUDA graphs (forward, and
  // recompute + backward; models/training_update_graph.h). auto = on CUDA; on = also on CPU, where
  // the same node runs eagerly (tests); off = the model's own update. Recomputes the update in
  // backward whatever activation_checkpointing says (as "full" does). Its *_CUDA tests pass on
  // an H100 (2026-12-21), where a paper-size student trains 1.2x faster than with off.
  std::string graph_rollout = "auto";
  // SDPA kernels (models/attention.h select_attention_kernels): flash | auto | math. flash (no
  // cuDNN attention) because cuDNN builds a graph per new shape, and training T varies per step.
  std::string attention_kernel = "flash";

  template <class V>
  void visit(V& v) {
    v.field("min_len", min_len, "shortest training sequence T");
    v.field("max_len", max_len, "longest training sequence T");
    v.field("length_ramp_steps", length_ramp_steps,
            "curriculum: the longest T grows from min_len to max_len over this many steps (0 = off)");
    v.field("length_hold_steps", length_hold_steps,
            "curriculum: steps at T = min_len before the length ramp starts (needs length_ramp_steps)");
    v.field("batch_size", batch_size, "global batch (split over ranks)");
    v.field("epochs", epochs, "training epochs");
    v.field("steps", steps, "optimizer steps (> 0 overrides epochs)");
    v.field("queries", queries, "query views per sequence");
    v.field("timestep_offset_max", timestep_offset_max,
            "teacher: per-sample random offset in [0, this] added to the timestep indices in training (0 = off)");
    v.field("odometry_dropout", odometry_dropout,
            "teacher: probability that a training frame's odometry reads as the identity (0 = off)");
    v.field("translation_scale_max", translation_scale_max,
            "teacher ablation: per-sample world scale, log-uniform in [1/this, this], on odometry and query "
            "translations (1 = off)");
    v.field("rpe_weight", rpe_weight, "weight of L_RPE");
    v.field("mim_weight", mim_weight, "weight of L_MIM (teacher)");
    v.field("bf16", bf16, "bf16 autocast on GPU");
    v.field("seed", seed, "global seed");
    v.field("log_every", log_every, "log every k steps");
    v.field("max_bad_steps", max_bad_steps, "stop after this many NaN/Inf steps in a row");
    v.field("max_minutes", max_minutes, "checkpoint and exit before this wall time (0 = off)");
    v.field("out", out, "run directory");
    v.field("device", device, "auto|cpu|cuda");
    v.field("activation_checkpointing", activation_checkpointing,
            "none|encoder|full: recompute in backward instead of storing (encoder = every ViT; full = + teacher "
            "blocks and student recurrent update)");
    v.field("recompute_chunk", recompute_chunk, "images per recomputed ViT chunk (activation_checkpointing != none)");
    v.field("graph_rollout", graph_rollout,
            "auto|on|off: student training's recurrent updates as CUDA graphs, recomputed in backward (auto = on "
            "CUDA; on = also on CPU, eagerly)");
    v.field("attention_kernel", attention_kernel,
            "flash|auto|math: SDPA kernels (flash = flash / memory-efficient, no cuDNN: it rebuilds per shape; auto "
            "= PyTorch's order; math = unfused reference)");
  }
  void validate(const Validator& c) const {
    c.positive("min_len", min_len);
    c.require(max_len >= min_len, "max_len", "must be >= train.min_len", max_len);
    c.non_negative("length_ramp_steps", length_ramp_steps);
    c.non_negative("length_hold_steps", length_hold_steps);
    c.require(length_hold_steps == 0 || length_ramp_steps > 0, "length_hold_steps",
              "needs train.length_ramp_steps > 0 (it delays that ramp)", length_hold_steps);
    c.positive("batch_size", batch_size);
    c.positive("epochs", epochs);
    c.non_negative("steps", steps);
    c.positive("queries", queries);
    c.non_negative("timestep_offset_max", timestep_offset_max);
    c.require(odometry_dropout >= 0 && odometry_dropout < 1, "odometry_dropout", "must be in [0, 1)", odometry_dropout);
    c.require(translation_scale_max >= 1, "translation_scale_max", "must be >= 1 (1 = off)", translation_scale_max);
    c.non_negative("rpe_weight", rpe_weight);
    c.non_negative("mim_weight", mim_weight);
    c.positive("log_every", log_every);
    c.positive("max_bad_steps", max_bad_steps);
    c.non_negative("max_minutes", max_minutes);
    c.one_of("device", device, {"auto", "cpu", "cuda"});
    c.one_of("activation_checkpointing", activation_checkpointing, {"none", "encoder", "full"});
    c.positive("recompute_chunk", recompute_chunk);
    c.one_of("graph_rollout", graph_rollout, {"auto", "on", "off"});
    c.one_of("attention_kernel", attention_kernel, {"flash", "auto", "math"});
  }
};

struct DistillConfig {
  int64_t min_len = 50;
  int64_t max_len = 200;
  int64_t segments = 4;  // N
  double weight = 0.001;  // lambda
  int64_t bptt = 0;  // detach memory every bptt steps; 0 = segment length
  int64_t queries = 0;  // queries per segment; 0 = all 2 e_n (observed + alternative)
  // What L_dist compares with B̃: `auto` = the memory slots (through a learned Linear only when
  // their width differs from the teacher's), `linear` = always through a learned Linear (paper
  // §3: "a linear layer on M_t could be added"), so slots in (-1, 1) can meet any target range.
  std::string memory_map = "auto";
  // L_RPE of a segment end: `mean` over its queries, or `sum` over them (the paper's Σ_i), either
  // way a mean over the batch. With `sum`, λ balances the two terms as the paper's λ does when
  // both sum: λ_paper x 61 440 / (tokens x dim) per value of L_dist (README.md, "Distillation").
  std::string rpe_reduction = "mean";
  std::string teacher = "cache";  // cache | live
  std::string teacher_checkpoint = "";
  std::string cache = "";
  int64_t epochs = 400;
  std::string out = "runs/student";

  template <class V>
  void visit(V& v) {
    v.field("min_len", min_len, "shortest student sequence T");
    v.field("max_len", max_len, "longest student sequence T");
    v.field("segments", segments, "distillation segments N");
    v.field("weight", weight, "lambda of L_dist (0 = Kinaema baseline)");
    v.field("bptt", bptt, "detach memory every bptt steps (0 = segment length)");
    v.field("queries", queries, "queries per segment (0 = all observed + alternative)");
    v.field("memory_map", memory_map, "auto|linear: slots as they are (mapped only on a width change) or a learned Linear");
    v.field("rpe_reduction", rpe_reduction, "mean|sum: L_RPE per segment end over its queries (sum = the paper's)");
    v.field("teacher", teacher, "cache|live: where the targets come from");
    v.field("teacher_checkpoint", teacher_checkpoint, "frozen teacher checkpoint");
    v.field("cache", cache, "teacher-target cache directory (empty = cache.out)");
    v.field("epochs", epochs, "training epochs");
    v.field("out", out, "run directory");
  }
  void validate(const Validator& c) const {
    c.positive("min_len", min_len);
    c.require(max_len >= min_len, "max_len", "must be >= distill.min_len", max_len);
    c.positive("segments", segments);
    c.require(segments <= min_len, "segments", "must be <= distill.min_len", segments);
    c.non_negative("weight", weight);
    c.non_negative("bptt", bptt);
    c.non_negative("queries", queries);
    c.one_of("teacher", teacher, {"cache", "live"});
    c.one_of("memory_map", memory_map, {"auto", "linear"});
    c.one_of("rpe_reduction", rpe_reduction, {"mean", "sum"});
    c.positive("epochs", epochs);
  }
};

// `chimera pretrain-encoder` (trainer/pretrain_stage.h): the ViT alone, masked-image modelling
// on training frames; train.steps, train.batch_size (sequences), optim.* and the train.* run
// settings apply as in every stage.
struct PretrainConfig {
  int64_t frames = 8;        // frames per sampled sequence (batch = train.batch_size x frames images)
  double mask_ratio = 0.6;   // fraction of each image's patches replaced by the mask token
  int64_t epochs = 100;
  std::string out = "runs/encoder";  // run directory; the weights end in <out>/encoder.pt

  template <class V>
  void visit(V& v) {
    v.field("frames", frames, "frames per sampled sequence (a step sees train.batch_size x frames images)");
    v.field("mask_ratio", mask_ratio, "fraction of patches masked per image");
    v.field("epochs", epochs, "training epochs (train.steps > 0 overrides)");
    v.field("out", out, "run directory; the ViT weights are written to <out>/encoder.pt");
  }
  void validate(const Validator& c) const {
    c.positive("frames", frames);
    c.require(mask_ratio > 0 && mask_ratio < 1, "mask_ratio", "must be in (0, 1)", mask_ratio);
    c.positive("epochs", epochs);
  }
};

struct CacheConfig {
  std::string out = "runs/cache";
  int64_t stride = 5;  // segment lengths (and so every segment end) are multiples of the stride
  std::string dtype = "float16";  // float32 | float16 | bfloat16
  int64_t compression = 0;
  int64_t prefix_batch = 8;  // prefixes per teacher forward
  int64_t commit_episodes = 16;  // episodes per committed chunk (what a killed build loses at most)

  template <class V>
  void visit(V& v) {
    v.field("out", out, "cache directory (build-cache writes it; distill reads it unless distill.cache is set)");
    v.field("stride", stride, "segment-end grid");
    v.field("dtype", dtype, "float32|float16|bfloat16 storage type");
    v.field("compression", compression, "gzip level (0 = none)");
    v.field("prefix_batch", prefix_batch, "prefixes per teacher forward");
    v.field("commit_episodes", commit_episodes, "episodes per committed chunk of a build (resume granularity)");
  }
  void validate(const Validator& c) const {
    c.positive("stride", stride);
    c.one_of("dtype", dtype, {"float32", "float16", "bfloat16"});
    c.in_range<int64_t>("compression", compression, 0, 9);
    c.positive("prefix_batch", prefix_batch);
    c.positive("commit_episodes", commit_episodes);
    c.require(!out.empty(), "out", "must not be empty", out);
  }
};

struct OptimConfig {
  double lr = 1.5e-4;
  double min_lr = 1e-8;
  double beta1 = 0.9;
  double beta2 = 0.99;
  double eps = 1e-15;
  double weight_decay = 0.05;
  double warmup_epochs = 40;
  double clip_norm = 1.0;

  template <class V>
  void visit(V& v) {
    v.field("lr", lr, "peak learning rate");
    v.field("min_lr", min_lr, "final learning rate of the cosine");
    v.field("beta1", beta1, "AdamW beta1");
    v.field("beta2", beta2, "AdamW beta2");
    v.field("eps", eps, "AdamW epsilon");
    v.field("weight_decay", weight_decay, "AdamW decoupled weight decay");
    v.field("warmup_epochs", warmup_epochs, "linear warm-up length in epochs");
    v.field("clip_norm", clip_norm, "global gradient-norm clip (0 = off)");
  }
  void validate(const Validator& c) const {
    c.positive("lr", lr);
    c.non_negative("min_lr", min_lr);
    c.require(min_lr <= lr, "min_lr", "must be <= optim.lr", min_lr);
    c.require(beta1 >= 0 && beta1 < 1, "beta1", "must be in [0, 1)", beta1);
    c.require(beta2 >= 0 && beta2 < 1, "beta2", "must be in [0, 1)", beta2);
    c.positive("eps", eps);
    c.non_negative("weight_decay", weight_decay);
    c.non_negative("warmup_epochs", warmup_epochs);
    c.non_negative("clip_norm", clip_norm);
  }
};

}  // namespace chimera::config
