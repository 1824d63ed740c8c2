# Chimera student (Kinaema architecture) at the paper's sizes: B=20 slots of
# E=3072, 3 self-attention layers, 24 heads, 3-cell shared GRU gate; distilled
# over N=4 segments of T ~ U[50, 200] with lambda = 0.001, 400 epochs.
model:
  student:
    kind: kinaema
    slots: 20
    dim: 3072
    layers: 3
    heads: 24
    gru_layers: 3
distill:
  min_len: 50
  max_len: 200
  segments: 4
  weight: 0.001
  rpe_reduction: sum   # the paper's L_RPE = sum over the 2 e_n queries (distill.queries 0)
  bptt: 0
  teacher: cache
  teacher_checkpoint: runs/paper-teacher
  cache: runs/paper-cache
  epochs: 400
  out: runs/paper-student
train:
  epochs: 400
  # ViTs and every recurrent update recomputed in backward: at batch 32 a 200-step piece of
  # rollout would keep ~70 GB of Kinaema activations, and its 6400 frames' ViT more.
  activation_checkpointing: full
cache:
  # T and the segment ends on multiples of 5: 38 targets of 20 x 3072 per episode (4.7 MB in
  # float16); stride 1 draws any integer T as the paper does, at 188 targets (23 MB) per episode.
  stride: 5
  dtype: float16
  out: runs/paper-cache
