#!/usr/bin/env bash
# GPU call (issue 29): Table 1's students and baselines side by side from the finished pose teacher.
# data (same bytes as the teacher's), cache (stride 1), then chimera + kinaema + the five recurrent
# baselines + the History Transformer until LIMIT; each run packed so the next call resumes it.
# .gpu/teacher-state.tar.gz: the teacher (pose/teacher, pose/steps.env); .gpu/state/*.tar: runs to resume.
set -uo pipefail
OUT=${OUT:?}
T0=$SECONDS
SRC=/tmp/src
rm -rf $SRC && mkdir -p $SRC && tar -xzf .gpu/src.tar.gz -C $SRC && cp -r .bundle $SRC/ || exit 1
mkdir -p /tmp/chimera-gpu && tar -xzf .gpu/chimera.tar.gz -C /tmp/chimera-gpu || exit 1
R=/tmp/chimera-repro
mkdir -p $R/logs /tmp/ts && tar -xzf docs/results/2026-12-22-teacher-pose-final/teacher-state.tar.gz -C /tmp/ts && mv /tmp/ts/pose/teacher $R/teacher
for t in .gpu/state/*.tar.gz; do [ -f "$t" ] && tar -xzf "$t" -C $R; done
[ -f $R/steps.env ] || { cat /tmp/ts/pose/steps.env; printf 'STUDENT_STEPS=%d\nSTUDENT_BATCH=128\n' ${STUDENT_STEPS:-2000}; } >$R/steps.env
cat $R/steps.env
cd $SRC || exit 1
source scripts/offline_prefix.sh .bundle /tmp/chimera-prefix >/dev/null
export CHIMERA=/tmp/chimera-gpu/chimera REPRO_ROOT=$R REPRO_STUDENT_BATCH=128 REPRO_VAL_POINTS=10 OMP_NUM_THREADS=2
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 NCCL_NVLS_ENABLE=0
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee $R/logs/device.txt
scripts/repro.sh data cache || { echo "data/cache failed"; }
grep -h "data sha256" $R/logs/simulate-*.log
grep -h "targets" $R/logs/cache.log | tail -2
left=$(( ${TRAIN_END_S:-545} - (SECONDS - T0) ))
minutes=$(awk -v s=$left 'BEGIN { printf "%.2f", (s - 25) / 60 }')
echo "t=$((SECONDS - T0)) s: training for $minutes min"
# a step past max_minutes must not cost the packing below: SIGTERM checkpoints and stops (exit 75)
(sleep $((left - 5)); pkill -TERM -f "$CHIMERA (distill|train-teacher)") &
watchdog=$!
REPRO_OVERRIDES="${REPRO_OVERRIDES:-} train.max_minutes=$minutes data.loader_threads=2 data.prefetch_batches=4" \
  scripts/repro.sh "${STAGES:-chimera+kinaema+gru+lru+xlstm+moog+ema+history}"
echo "t=$((SECONDS - T0)) s: training done"
kill $watchdog 2>/dev/null
for r in chimera kinaema history gru lru xlstm moog ema; do
  [ -d $R/$r ] && { grep -h "step [0-9]*/\|finished\|stopped" $R/logs/$r.log | tail -2; tail -1 $R/$r/validation.jsonl 2>/dev/null; }
done
if [ -n "${EVAL:-}" ]; then
  timeout $(( 585 - (SECONDS - T0) )) scripts/repro.sh eval eval-train-motion >$OUT/eval.log 2>&1
  echo "eval rc=$? t=$((SECONDS - T0)) s"
  for d in eval eval-train-motion; do cat $R/$d/prior_baseline.md 2>/dev/null; done
  python3 scripts/table1.py --protocol test-shift=$R/eval --protocol train-motion=$R/eval-train-motion \
    --json $R/eval/table1.json --markdown $R/eval/table1.md && cat $R/eval/table1.md
fi
cd $R || exit 1
for g in chimera kinaema history ema "gru lru" "xlstm moog"; do
  dirs=$(for d in $g; do [ -d $d ] && echo $d; done)
  [ -n "$dirs" ] && tar -czf "$OUT/${g// /-}.tar.gz" $dirs
done
tar -czf $OUT/meta.tar.gz --exclude='*/predictions.h5' logs steps.env $(ls -d eval eval-train-motion 2>/dev/null)
ls -la $OUT
