#!/usr/bin/env bash
# Sanity check of the whole teacher path (simulator -> loader -> LBHT -> L_RPE -> eval):
# train the teacher on a handful of episodes and evaluate it on those same episodes. A model
# that can learn Mem-RPE memorises them far above the predictors that ignore the observations
# (scripts/prior_baseline.py); one stuck at the prior points at a bug, not at too few steps.
#   scripts/teacher_overfit.sh [OUT] [overrides...]     # OUT default runs/teacher-overfit
# Environment: CHIMERA_BIN (default build/chimera), CONFIG (default configs/repro-h100.yaml),
# EPISODES (4), LENGTH (100, also the training T), STEPS (1500), BATCH (4).
# About 9 minutes on 2 CPU cores with the defaults; writes OUT/summary.md.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${CHIMERA_BIN:-$ROOT/build/chimera}
CONFIG=${CONFIG:-$ROOT/configs/repro-h100.yaml}
EPISODES=${EPISODES:-4} LENGTH=${LENGTH:-100} STEPS=${STEPS:-1500} BATCH=${BATCH:-4}
OUT=${1:-runs/teacher-overfit}
shift || true
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)

"$BIN" simulate --config "$CONFIG" data.episodes="$EPISODES" data.episode_length="$LENGTH" \
  data.alt_per_episode=$((LENGTH / 2)) data.out="$OUT/train.h5" "$@"
"$BIN" train-teacher --config "$CONFIG" data.train="$OUT/train.h5" data.val="$OUT/train.h5" \
  train.batch_size="$BATCH" train.min_len="$LENGTH" train.max_len="$LENGTH" train.steps="$STEPS" \
  train.max_minutes=0 train.out="$OUT/teacher" checkpoint.every_steps=500 "$@" 2>&1 | tee "$OUT/teacher.log"
"$BIN" eval --config "$CONFIG" data.test="$OUT/train.h5" eval.split=test "eval.seq_lens=[$LENGTH]" \
  eval.save_predictions=true "eval.checkpoints=[$OUT/teacher]" eval.out="$OUT/eval" "$@"
{
  echo "Teacher trained $STEPS steps (batch $BATCH, T = $LENGTH) on $EPISODES episodes, evaluated on the same ones:"
  echo
  python3 "$ROOT/scripts/prior_baseline.py" "$OUT/eval/predictions.h5" --markdown
} | tee "$OUT/summary.md"
