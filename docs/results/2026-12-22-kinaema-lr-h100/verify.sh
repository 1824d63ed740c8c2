#!/usr/bin/env bash
# GPU check of the stale bf16 weight copy fix: the CUDA tests of the training rollout, then
# Kinaema at repro size for 40 steps with train.graph_rollout=auto (graphs, bf16 weight copy) and
# off (autocast on the masters), same seed: their losses must track.
set -uo pipefail
OUT=${OUT:?}
T0=$SECONDS
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 NCCL_NVLS_ENABLE=0 OMP_NUM_THREADS=2
source scripts/offline_prefix.sh .bundle /tmp/chimera-prefix >/dev/null
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee $OUT/device.txt
cmake -S . -B build-gpu -G Ninja -DCMAKE_BUILD_TYPE=Release >$OUT/configure.log 2>&1 || { tail $OUT/configure.log; exit 1; }
cmake --build build-gpu -j "$(env -u OMP_NUM_THREADS nproc)" --target chimera chimera_models_tests chimera_trainer_tests >$OUT/build.log 2>&1 || { grep -m3 -A5 error $OUT/build.log; exit 1; }
echo "t=$((SECONDS - T0)) s: built"
build-gpu/tests/chimera_models_tests --gtest_filter='TrainingUpdateGraph*:StudentRollout*' 2>&1 | grep -E "^\[ +(OK|FAILED|PASSED|SKIPPED) |Failure|max \|diff" | head -30
build-gpu/tests/chimera_trainer_tests --gtest_filter='FusedAdamW*' 2>&1 | tail -1
B=build-gpu/chimera C=configs/repro-h100.yaml D=runs/verify
$B simulate --config $C data.episodes=256 data.split=train data.out=$D/train.h5 >$OUT/sim.log 2>&1
$B simulate --config $C data.episodes=32 data.split=val data.out=$D/val.h5 >>$OUT/sim.log 2>&1
echo "t=$((SECONDS - T0)) s: data"
for mode in auto off; do
  $B distill --config $C data.train=$D/train.h5 distill.weight=0 train.batch_size=32 train.steps=${STEPS:-40} \
    train.log_every=5 optim.lr=1e-3 optim.warmup_epochs=0.5 train.graph_rollout=$mode distill.out=$D/$mode \
    validation.data=$D/val.h5 validation.every_steps=20 data.loader_threads=2 >$OUT/distill-$mode.log 2>&1 &
done
wait
echo "t=$((SECONDS - T0)) s: distill"
for mode in auto off; do echo "== $mode"; grep -E "step +[0-9]+/|validation @" $OUT/distill-$mode.log | cut -c1-150; done
