#!/usr/bin/env bash
# GPU call (issues 28, 29): finish the build (.gpu/build.sh); finish the teacher's 12 000-step
# schedule; meanwhile Kinaema at the paper's batch 32 and 10 % warm-up at each learning rate of LRS,
# one root per rate (runs/gpu-repro-LR; data, teacher and steps.env shared). Everything packed into OUT.
set -uo pipefail
OUT=${OUT:?}
T0=$SECONDS
END=${TRAIN_END_S:-560}
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 NCCL_NVLS_ENABLE=0 OMP_NUM_THREADS=2
source scripts/offline_prefix.sh .bundle /tmp/chimera-prefix >/dev/null
bash .gpu/build.sh || exit 1
echo "t=$((SECONDS - T0)) s: binary ready"
export CHIMERA=$PWD/build-gpu/chimera REPRO_VAL_POINTS=30
R=$PWD/runs/gpu-repro
mkdir -p $R/logs /tmp/ts
tar -xzf docs/results/2026-12-22-teacher-pose-final/teacher-state.tar.gz -C /tmp/ts
[ -d $R/teacher ] || mv /tmp/ts/pose/teacher $R/teacher
[ -f $R/steps.env ] || { cat /tmp/ts/pose/steps.env; printf 'STUDENT_STEPS=%d\nSTUDENT_BATCH=32\n' ${STUDENT_STEPS:-6000}; } >$R/steps.env
cat $R/steps.env
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee $R/logs/device.txt
REPRO_ROOT=$R scripts/repro.sh data || echo "data failed"
grep -h "data sha256" $R/logs/simulate-*.log
# a step past the end must not cost the packing below: SIGTERM checkpoints and stops (exit 75)
(sleep $((END - (SECONDS - T0))); pkill -TERM -f "$CHIMERA (distill|train-teacher)") &
watchdog=$!
minutes=$(awk -v s=$((END - 10 - (SECONDS - T0))) 'BEGIN { printf "%.2f", s / 60 }')
pids=()
for lr in ${LRS:-1.5e-4 4e-4 1e-3}; do
  root=$PWD/runs/gpu-repro-$lr
  mkdir -p $root/logs
  for d in data teacher steps.env; do ln -sfn $R/$d $root/$d; done
  REPRO_ROOT=$root REPRO_OVERRIDES="optim.lr=$lr optim.warmup_epochs=9.52 data.loader_threads=2 data.prefetch_batches=4 train.max_minutes=$minutes" \
    scripts/repro.sh kinaema >$root/logs/stage.log 2>&1 &
  pids+=($!)
done
if [ -z "${SKIP_TEACHER:-}" ]; then
  REPRO_ROOT=$R REPRO_VAL_POINTS=16 REPRO_OVERRIDES="train.max_minutes=4" scripts/repro.sh teacher
  echo "t=$((SECONDS - T0)) s: teacher done"; tail -2 $R/teacher/validation.jsonl
  tar -czf $OUT/teacher-state.tar.gz -C $R --exclude=teacher/.lock teacher logs/teacher.log steps.env
fi
wait "${pids[@]}"
echo "t=$((SECONDS - T0)) s: students done"
kill $watchdog 2>/dev/null
cd runs || exit 1
for lr in ${LRS:-1.5e-4 4e-4 1e-3}; do
  echo "== kinaema lr $lr"; grep -h "step [0-9]*/\|finished\|stopped" gpu-repro-$lr/logs/kinaema.log | tail -3
  cat gpu-repro-$lr/kinaema/validation.jsonl 2>/dev/null | cut -c1-140
done
tar -czf $OUT/students.tar.gz --exclude='*/.lock' gpu-repro-*/kinaema
tar -czf $OUT/meta.tar.gz gpu-repro*/logs gpu-repro/steps.env
ls -la $OUT
echo "t=$((SECONDS - T0)) s: end"
