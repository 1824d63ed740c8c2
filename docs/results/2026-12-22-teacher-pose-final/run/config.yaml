data:
  train: /work/main/runs/gpu-repro/data/train.h5
  val: datasets/repro/val.h5
  test: /work/main/runs/gpu-repro/data/test.h5
  split: train
  out: ""
  episodes: 2000
  episode_length: 400
  alt_per_episode: 100
  alt_radius_m: 1.0
  forward_m: 0.1
  turn_deg: 5.0
  odometry_noise: 0.0
  odometry_error:
    scale_std: 0.02
    turn_scale_std: 0.02
    yaw_drift_std: 0.005
    rot_per_rad: 0.03
    rot_per_m: 0.005
    trans_per_m: 0.03
    trans_per_rad: 0.005
  image_size: 56
  hfov_deg: 90.0
  camera_height_m: 1.25
  agent_radius_m: 0.15
  seed: 0
  threads: 0
  compression: 0
  loader_threads: 6
  prefetch_batches: 6
  chunk_cache_mb: 64
  uneven: pad
model:
  encoder:
    embed_dim: 64
    depth: 2
    heads: 2
    mlp_ratio: 4.0
    patch_size: 14
    pos_grid: 4
    layerscale_init: 1.0
    patch_proj_dim: 8
    odom_dim: 16
    odom_scale_m: 0.1
    odom_scale_deg: 5.0
    odom_embed: mlp
    weights: ""
    freeze: false
  student:
    kind: kinaema
    slots: 20
    dim: 128
    layers: 2
    heads: 4
    mlp_ratio: 4.0
    gru_layers: 2
    gru:
      hidden: 128
    lru:
      state: 64
      readout: 128
      r_min: 0.9
      r_max: 0.999
      max_phase: 6.283185307179586
    xlstm:
      heads: 4
      head_dim: 160
      readout_queries: 20
      forget_gate: sigmoid
    moog:
      tokens: 340
      dim: 64
      heads: 2
      layers: 1
      mlp_ratio: 4.0
    ema:
      slots: 20
      dim: 256
  teacher:
    bottleneck: true
    tokens: 20
    dim: 128
    layers: 4
    heads: 4
    mlp_ratio: 4.0
    causal: false
    timestep_index: age
    pose_embedding: newest
  decoder:
    dim: 64
    blocks: 1
    heads: 2
    mlp_ratio: 4.0
    head_hidden: 64
    mim_mask_ratio: 0.75
    mim_blocks: 1
train:
  min_len: 25
  max_len: 400
  length_ramp_steps: 2600
  length_hold_steps: 1950
  batch_size: 32
  epochs: 100
  steps: 12000
  queries: 16
  timestep_offset_max: 400
  odometry_dropout: 0.0
  translation_scale_max: 1.0
  rpe_weight: 1.0
  mim_weight: 1.0
  bf16: true
  seed: 0
  log_every: 50
  max_bad_steps: 10
  max_minutes: 4.0
  out: /work/main/runs/gpu-repro/teacher
  device: auto
  activation_checkpointing: none
  recompute_chunk: 256
  graph_rollout: auto
  attention_kernel: flash
distill:
  min_len: 50
  max_len: 200
  segments: 4
  weight: 0.024
  bptt: 0
  queries: 0
  memory_map: linear
  rpe_reduction: sum
  teacher: cache
  teacher_checkpoint: runs/repro/teacher
  cache: runs/repro/cache
  epochs: 100
  out: runs/repro/chimera
pretrain:
  frames: 8
  mask_ratio: 0.6
  epochs: 100
  out: runs/encoder
cache:
  out: runs/repro/cache
  stride: 1
  dtype: float16
  compression: 0
  prefix_batch: 32
  commit_episodes: 16
optim:
  lr: 0.001
  min_lr: 1.0e-06
  beta1: 0.9
  beta2: 0.99
  eps: 1.0e-15
  weight_decay: 0.05
  warmup_epochs: 2.0
  clip_norm: 1.0
checkpoint:
  every_steps: 250
  keep: 1
  async: false
  resume: auto
distributed:
  backend: auto
  timeout_s: 600.0
  bucket_mb: 25.0
  first_bucket_mb: 1.0
monitoring:
  enabled: false
  bind: 127.0.0.1
  port: 9400
  next_free_port: false
  advertise_host: ""
  sd_file: ""
  pushgateway: ""
  push_every_s: 0.0
  push_timeout_s: 10.0
  job: chimera
  peak_flops: 0.0
eval:
  checkpoints: []
  split: test
  seq_lens: [200, 800]
  queries: alt
  episodes: 0
  save_predictions: false
  out: runs/repro/eval
  precision: auto
validation:
  every_steps: 750
  data: /work/main/runs/gpu-repro/data/val-curve.h5
  episodes: 32
  seq_len: 0
  metric: rpe_loss
  patience: 0
  min_delta: 0.0
