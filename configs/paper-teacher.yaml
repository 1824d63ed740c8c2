# LBHT teacher at the paper's sizes (appendix B/C): 7 layers, 24 heads, E=3072,
# B=20 bottleneck tokens, T ~ U[50, 400], batch 32, 600 epochs, L_RPE + L_MIM.
# Every value not listed is the default, which is the paper's.
data:
  train: datasets/train.h5
  val: datasets/val.h5
  test: datasets/test.h5
model:
  teacher:
    bottleneck: true
    tokens: 20
    dim: 3072
    layers: 7
    heads: 24
    causal: false
train:
  min_len: 50
  max_len: 400
  batch_size: 32
  epochs: 600
  # Every ViT recomputed in backward (B*T frames do not fit 80 GB otherwise); the 7 blocks
  # over T+20 tokens keep their activations (~9 GB at batch 32, T=400): "full" would recompute
  # them too for ~+25% transformer FLOPs.
  activation_checkpointing: encoder
  # 1024 frames per recomputed ViT chunk, not the default 256: bigger kernels, 50 -> 13 chunks
  # per step at T=400. One H200, batch 32, T=400: 1342 ms vs 1653 ms per step, peak 27.3 vs 24.1 GB
  # (docs/perf/2026-12-20-h200-bench). No checkpointing runs out of memory even on 141 GB.
  recompute_chunk: 1024
  out: runs/paper-teacher
optim:
  lr: 1.5e-4
  min_lr: 1.0e-8
  warmup_epochs: 40
