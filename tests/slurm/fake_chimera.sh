#!/usr/bin/env bash
# Stand-in for `chimera STAGE --config FILE key=value...` in the launch/SLURM tests, until the
# real training stages exist. It behaves like Chimera's training loop is specified to behave
# (DESIGN.md §7, issue 7), and nothing more:
#   - rank from OMPI_COMM_WORLD_RANK or SLURM_PROCID (world size from *_SIZE / SLURM_NTASKS);
#   - runs `train.steps` steps (default 20) of CHIMERA_FAKE_STEP_S seconds (default 0.2);
#   - rank 0 writes a checkpoint OUT/step-NNNNNN/state every `checkpoint.every_steps` (default 5)
#     and moves the OUT/latest pointer last (tmp + rename), OUT = train.out / cache.out /
#     distill.out for train-teacher / build-cache / distill;
#   - SIGUSR1 or SIGTERM sets a flag; at the next step boundary rank 0 checkpoints and every rank
#     exits 75 (EX_TEMPFAIL, the requeue code); a second signal changes nothing;
#   - `train.max_minutes` > 0: same checkpoint-and-exit-75 once that much wall time has passed;
#   - `checkpoint.resume=auto` continues from OUT/latest when there is one.
# Every rank appends what it did to OUT/events.log ("rank=R start step=S world=W ...",
# "rank=R checkpoint step=S reason=...", "rank=R exit=75 step=S", "rank=R done step=S"),
# which is what the tests read. Unknown keys are ignored (the real binary refuses them).
# srun and mpirun signal every process of a rank, so the helpers this script forks (sleep, $(...)
# subshells) may die of SIGUSR1: none of them may take the script down with it under set -e.
set -euo pipefail
# launch/rank.sh starts its command with SIGUSR1 ignored (Chimera catches it itself); bash cannot
# trap a signal that was ignored on entry, so start again with the default disposition.
if [ -z "${FAKE_CHIMERA_SIGNALS_RESET:-}" ]; then
  FAKE_CHIMERA_SIGNALS_RESET=1 exec env --default-signal=USR1 "$0" "$@"
fi

stage=${1:?usage: fake_chimera.sh STAGE [--config FILE] [key=value...]}
shift
declare -A kv=()
config=""
while [ $# -gt 0 ]; do
  case $1 in
    -c|--config) config=$2; shift 2 ;;
    *=*) kv[${1%%=*}]=${1#*=}; shift ;;
    *) echo "fake_chimera: unexpected argument $1" >&2; exit 2 ;;
  esac
done
if [ -n "$config" ] && [ ! -f "$config" ]; then
  echo "fake_chimera: config $config not found" >&2
  exit 2
fi

case $stage in
  train-teacher) out=${kv[train.out]:-runs/fake-teacher} ;;
  build-cache) out=${kv[cache.out]:-runs/fake-cache} ;;
  distill) out=${kv[distill.out]:-runs/fake-student} ;;
  *) echo "fake_chimera: stage $stage is not simulated" >&2; exit 2 ;;
esac
steps=${kv[train.steps]:-20}
every=${kv[checkpoint.every_steps]:-5}
resume=${kv[checkpoint.resume]:-}
max_minutes=${kv[train.max_minutes]:-0}
step_s=${CHIMERA_FAKE_STEP_S:-0.2}
rank=${OMPI_COMM_WORLD_RANK:-${SLURM_PROCID:-0}}
world=${OMPI_COMM_WORLD_SIZE:-${SLURM_NTASKS:-1}}
mkdir -p "$out"

log() {
  echo "rank=$rank t=$(date +%s.%N) $*" >>"$out/events.log"
  echo "fake_chimera: rank=$rank $*"
}

save() {  # save STEP REASON (rank 0 writes, like Chimera's rank-0 file side effects)
  if [ "$rank" -eq 0 ]; then
    local dir
    printf -v dir '%s/step-%06d' "$out" "$1"
    mkdir -p "$dir"
    echo "$1" >"$dir/state"
    printf 'step-%06d\n' "$1" >"$out/latest.tmp"
    mv -f "$out/latest.tmp" "$out/latest"
  else
    # Stand-in for the barrier that ends Chimera's collective save: a rank that exits before
    # rank 0 has finished would make mpirun kill rank 0 mid-save.
    local want i
    printf -v want 'step-%06d' "$1"
    for ((i = 0; i < 100; i++)); do
      [ "$(cat "$out/latest" 2>/dev/null || true)" = "$want" ] && break
      sleep 0.1 || true
    done
  fi
  log "checkpoint step=$1 reason=$2"
}

# Stand-in for the collective save's closing barrier on rank 0: the others must have finished
# their part before rank 0 exits, or mpirun/srun kills them on seeing its exit code first.
wait_for_others() {
  local i r done_ranks
  for ((i = 0; i < 100; i++)); do
    done_ranks=0
    for ((r = 1; r < world; r++)); do
      grep -q "^rank=$r .* checkpoint step=$1 " "$out/events.log" 2>/dev/null && done_ranks=$((done_ranks + 1))
    done
    [ "$done_ranks" -eq $((world - 1)) ] && return 0
    sleep 0.1 || true
  done
}

step=0
if [ "$resume" = auto ] && [ -f "$out/latest" ]; then
  step=$(cat "$out/$(cat "$out/latest")/state")
fi
# Stand-in for Chimera's all-reduce of the stop flag: rank 0 decides the stop step and writes it
# to OUT/stop (tagged with this run), the other ranks stop at that step too.
run_tag="${SLURM_JOB_ID:-none}.${SLURM_RESTART_COUNT:-0}"
[ "$rank" -eq 0 ] && rm -f "$out/stop"
stop_step() { local tag s; [ -f "$out/stop" ] && read -r tag s <"$out/stop" && [ "$tag" = "$run_tag" ] && echo "$s"; }
stop=0
trap 'stop=1' USR1 TERM
log "start step=$step world=$world resume=${resume:-none} max_minutes=$max_minutes" \
  "restart=${SLURM_RESTART_COUNT:-0} job=${SLURM_JOB_ID:-none}"
start=$SECONDS
deadline=$(awk -v m="$max_minutes" 'BEGIN { printf "%d", m * 60 }')

while [ "$step" -lt "$steps" ]; do
  # srun signals every process of the task, so a signal may kill this sleep: not an error.
  sleep "$step_s" || true
  step=$((step + 1))
  reason=""
  if [ "$deadline" -gt 0 ] && [ $((SECONDS - start)) -ge "$deadline" ]; then reason="time"; fi
  if [ "$stop" = 1 ]; then reason=signal; fi
  if [ "$rank" -eq 0 ] && [ -n "$reason" ]; then
    echo "$run_tag $step" >"$out/stop"
    save "$step" "$reason"
    wait_for_others "$step"
    log "exit=75 step=$step"
    exit 75
  fi
  if [ "$rank" -ne 0 ]; then
    s=$(stop_step) || s=""
    if [ -z "$s" ] && [ -n "$reason" ]; then  # signalled: wait for rank 0's decision
      for ((i = 0; i < 100; i++)); do s=$(stop_step) || s=""; [ -n "$s" ] && break; sleep 0.1 || true; done
    fi
    if [ -n "$s" ]; then
      save "$s" "${reason:-signal}"
      log "exit=75 step=$s"
      exit 75
    fi
  fi
  if [ $((step % every)) -eq 0 ] && [ "$step" -lt "$steps" ]; then save "$step" periodic; fi
done
save "$step" final
log "done step=$step"
