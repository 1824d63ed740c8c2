# CPU-sized models and data for tests: same architecture as the paper, every
# width and depth shrunk so a forward+backward takes milliseconds.
data:
  train: datasets/tiny/train.h5
  val: datasets/tiny/val.h5
  test: datasets/tiny/test.h5
  episodes: 8
  episode_length: 64
  alt_per_episode: 16
  image_size: 28
  loader_threads: 1
  prefetch_batches: 2
model:
  encoder:
    embed_dim: 32
    depth: 2
    heads: 2
    patch_size: 14
    pos_grid: 4
    patch_proj_dim: 8
    odom_dim: 8
  student:
    slots: 4
    dim: 64
    layers: 1
    heads: 2
    gru_layers: 2
    # the other memory kinds (model.student.kind), shrunk alike
    gru: {hidden: 64}
    lru: {state: 32, readout: 64}
    xlstm: {heads: 2, head_dim: 32, readout_queries: 4}
    moog: {tokens: 8, dim: 48, heads: 2}
    ema: {slots: 4, dim: 96}
  teacher:
    tokens: 4
    dim: 64
    layers: 2
    heads: 2
  decoder:
    dim: 32
    blocks: 1
    heads: 2
    head_hidden: 32
    mim_blocks: 1
train:
  min_len: 8
  max_len: 32
  batch_size: 4
  epochs: 2
  queries: 4
  log_every: 1
  activation_checkpointing: none  # CPU-sized: nothing to save, no recompute
  out: runs/tiny-teacher
distill:
  min_len: 8
  max_len: 24
  segments: 4
  queries: 4
  epochs: 2
  out: runs/tiny-student
cache:
  stride: 2
  dtype: float32
  out: runs/tiny-cache
optim:
  lr: 1.0e-3
  warmup_epochs: 0.5
checkpoint:
  every_steps: 5
  keep: 2
monitoring:
  enabled: false
eval:
  seq_lens: [16, 32]
  out: runs/tiny-eval
