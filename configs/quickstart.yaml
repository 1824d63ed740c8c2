# `chimera quickstart`: the whole pipeline (simulate, teacher, Chimera student,
# Kinaema baseline, eval) sized for 2 CPU cores in well under 15 minutes.
# Ratios kept from the paper: teacher deeper than the student (3 vs 1 layers),
# teacher trained on longer sequences (<= 64) than the student (<= 32), N = 4
# segments, lambda = 0.001, test sequences 4x the student's longest, test-shift
# motion (25 cm / 10 deg) on held-out test scenes.
data:
  train: datasets/quickstart/train.h5
  val: datasets/quickstart/val.h5
  test: datasets/quickstart/test.h5
  episodes: 64          # train split; quickstart makes 16 test episodes of 128 steps
  episode_length: 64
  alt_per_episode: 32
  image_size: 56
  loader_threads: 1
  prefetch_batches: 2
model:
  encoder:
    embed_dim: 64
    depth: 2
    heads: 2
    pos_grid: 4
    patch_proj_dim: 8
    odom_dim: 16
  student:
    slots: 8
    dim: 128
    layers: 1
    heads: 4
    gru_layers: 2
  teacher:
    tokens: 8
    dim: 128
    layers: 3
    heads: 4
  decoder:
    dim: 64
    blocks: 1
    heads: 2
    head_hidden: 64
    mim_blocks: 1
train:
  min_len: 16
  max_len: 64
  batch_size: 8
  epochs: 30
  queries: 8
  log_every: 20
  activation_checkpointing: none  # CPU-sized: nothing to save, no recompute
  out: runs/quickstart/teacher
distill:
  min_len: 16
  max_len: 32
  segments: 4
  weight: 0.001
  queries: 8
  teacher: live
  epochs: 30
  out: runs/quickstart/chimera
cache:
  stride: 2
  dtype: float32
optim:
  lr: 1.0e-3
  warmup_epochs: 2
checkpoint:
  every_steps: 100
  keep: 1
monitoring:
  enabled: false
eval:
  seq_lens: [32, 128]
  out: runs/quickstart/eval
