# Issue 13: the paper's Table 1 on Chimera's own simulator, sized for one H100 in a few
# chunks of < 10 min (scripts/repro.sh runs the stages; docs/results/ holds the outcome).
# Every checkpoint (weights + AdamW state + RNG) stays under 16 MB so it can move between
# machines: ~1.2M teacher parameters, ~0.9M student parameters.
# Ratios kept from the paper: teacher deeper than the student (4 vs 2 layers), teacher
# trained on longer sequences (T ~ U[25, 400] after its length curriculum) than the student
# (T ~ U[50, 200], any integer), B = 20 bottleneck tokens = 20 memory slots, N = 4 segments,
# the paper's losses and query density, test sequences 4x the student's longest (800),
# test-shift motion (25 cm / 10 deg) on held-out test scenes, batch 32.
data:
  train: datasets/repro/train.h5
  val: datasets/repro/val.h5
  test: datasets/repro/test.h5
  episodes: 2000        # train split; scripts/repro.sh makes 100 test episodes of 800 steps
  episode_length: 400
  alt_per_episode: 100
  image_size: 56
  # The odometry is an estimate (data/odometry_error.h), in training and test alike: ~2-3 % scale
  # and per-step errors, 0.3 deg of heading drift per metre.
  odometry_error:
    scale_std: 0.02
    turn_scale_std: 0.02
    yaw_drift_std: 0.005
    rot_per_rad: 0.03
    rot_per_m: 0.005
    trans_per_m: 0.03
    trans_per_rad: 0.005
  loader_threads: 6
  prefetch_batches: 6
model:
  encoder:
    embed_dim: 64
    depth: 2
    heads: 2
    pos_grid: 4
    patch_proj_dim: 8
    odom_dim: 16
    odom_scale_m: 0.10    # odometry read in units of one training action (10 cm, 5 deg)
    odom_scale_deg: 5
  student:
    slots: 20
    dim: 128
    layers: 2
    heads: 4
    gru_layers: 2
    # Table 1's recurrent baselines (scripts/repro.sh gru|lru|xlstm|moog|ema, trained like Kinaema:
    # L_RPE only), each memory in the same ratio to Kinaema's (20 x 128 = 2 560 values here) as at
    # the paper's sizes (models/student_memory.h): GRU and LRU 1/20, EMA 2x, MooG 8.5x, xLSTM 40x.
    gru:
      hidden: 128
    lru:
      state: 64         # complex: 128 real values
      readout: 128
    ema:
      slots: 20
      dim: 256          # 2x (2.5x at the paper's sizes): keeps its checkpoint < 16 MB
    moog:
      tokens: 340
      dim: 64
      heads: 2
    xlstm:
      heads: 4
      head_dim: 160
  teacher:
    tokens: 20
    dim: 128
    layers: 4
    heads: 4
    # frames indexed by age, with random training offsets (train.timestep_offset_max): the only
    # change that kept the teacher above the prior at T = 800 (docs/results/2026-12-21-teacher-shift-ablation)
    timestep_index: age
    # each frame's pose relative to the newest frame, integrated from the odometry, embedded into
    # its token: a labelled deviation (the paper embeds u_t alone) that took the teacher off the
    # prior under the test shift (docs/results/2026-12-22-teacher-pose-embedding). The students
    # read u_t alone, as the paper's do.
    pose_embedding: newest
  decoder:
    dim: 64
    blocks: 1
    heads: 2
    head_hidden: 64
    mim_blocks: 1
train:
  min_len: 25           # scripts/repro.sh holds T = 25 first, then ramps to 400 (length_hold/ramp_steps)
  max_len: 400
  timestep_offset_max: 400  # indices up to 800 seen in training (test sequences are 800)
  batch_size: 32
  epochs: 100           # scripts/repro.sh sets train.steps from a timed calibration
  queries: 16
  log_every: 50
  max_minutes: 7
  activation_checkpointing: none  # small models: memory is no issue, recompute would cost time
  out: runs/repro/teacher
distill:
  min_len: 50
  max_len: 200
  segments: 4
  # The paper's losses (README.md, "Distillation"): L_RPE summed over all 2 e_n queries of a
  # segment end (queries 0), L_dist summed over the S x E values, so its lambda = 0.001 at
  # 20 x 3072 is 0.001 x 61 440 / (20 x 128) = 0.024 per value here. Sweep it as the paper does
  # (0.0001 ... 0.1 there): scripts/repro.sh chimera+chimera@0.0024+chimera@0.24+kinaema.
  weight: 0.024
  rpe_reduction: sum
  queries: 0
  # L_dist through a learned Linear on every slot: the slots lie in (-1, 1), B~ partly outside
  # (docs/results/2026-12-22-cpu-memory-map: final L_dist 3.6x lower with it).
  memory_map: linear
  teacher: cache
  teacher_checkpoint: runs/repro/teacher
  cache: runs/repro/cache
  epochs: 100
  out: runs/repro/chimera
cache:
  stride: 1             # any integer T, as the paper draws it: 188 targets per episode (1.9 GB in float16)
  dtype: float16
  prefix_batch: 32
  out: runs/repro/cache
optim:
  lr: 1.0e-3
  min_lr: 1.0e-6
  warmup_epochs: 2
checkpoint:
  every_steps: 250
  keep: 1
monitoring:
  enabled: false
eval:
  seq_lens: [200, 800]
  out: runs/repro/eval
