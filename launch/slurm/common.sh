#!/usr/bin/env bash
# Shared body of the Chimera sbatch scripts (train-teacher.sbatch, build-cache.sbatch,
# distill.sbatch). Sourced, not run: `chimera_slurm_stage STAGE [CHIMERA ARGS...]`.
#
# What one batch job does:
#   1. prints the allocation (job, nodes, tasks per node, GPUs, restart count, time left) and
#      refuses a layout that puts two ranks on one GPU (exit 2, never requeued);
#   2. starts one job step over all SLURM_NTASKS tasks, through srun (default) or mpirun, each
#      task wrapped by launch/rank.sh (world line, layout checks, per-rank log), running
#        $CHIMERA_BIN STAGE checkpoint.resume=auto train.max_minutes=M ARGS...
#      resume=auto makes a requeued job continue from its run directory's latest checkpoint
#      (a first start has none and starts fresh); M is the job's remaining --time minus
#      CHIMERA_TIME_MARGIN_S, so Chimera checkpoints and exits before SLURM kills it. ARGS come
#      last and win (a user's train.max_minutes=... overrides ours);
#   3. on SIGUSR1 (from `#SBATCH --signal=B:USR1@120`, or `scancel --signal=USR1 --batch`),
#      forwards the signal to the step (srun and mpirun both pass USR1 on to every task), also
#      when it came before the step started, and repeats it while the step runs (see "signals"
#      below); Chimera checkpoints at the next step boundary and exits 75;
#   4. when the step exits 75 (EX_TEMPFAIL: checkpointed, not finished; after a signal or
#      train.max_minutes), requeues itself with `scontrol requeue` (needs `--requeue`) and the
#      job starts again under the same job id, SLURM_RESTART_COUNT + 1. Any other code is the
#      job's exit code. A job that got SIGTERM (scancel, time limit, preemption) is never
#      requeued by this script.
#
# Environment (all optional; sbatch exports the submitting shell's environment by default):
#   CHIMERA_HOME           repository checkout on a shared file system (default: SLURM_SUBMIT_DIR)
#   CHIMERA_BIN            chimera binary (default: $CHIMERA_HOME/build/chimera)
#   CHIMERA_LAUNCHER       srun | mpirun (default srun)
#   CHIMERA_SRUN_MPI       srun --mpi plugin (default pmix; Debian/Ubuntu OpenMPI is built
#                          with PMIx; pmi2 needs OpenMPI built --with-pmi)
#   CHIMERA_SRUN_ARGS      extra srun arguments, split on spaces
#   CHIMERA_MPIRUN_ARGS    extra mpirun arguments (see launch/mpirun.sh)
#   CHIMERA_LOG_ROOT       where per-rank logs go: ROOT/<job name>-<job id>/rank-<R>.log (default logs)
#   CHIMERA_TIME_MARGIN_S  seconds kept free before the time limit (default 300: the USR1 lead of
#                          120 s plus the time a large checkpoint takes to write)
#   CHIMERA_NO_REQUEUE=1   report exit 75 instead of requeueing
#   CHIMERA_REQUEUE_CODE   the requeue exit code (default 75, Chimera's EX_TEMPFAIL)
#   CHIMERA_ARRAY_FILE     for a job array: line i holds array task i's extra key=value words
#                          (launch/slurm/pipeline.sh writes it for its λ and seed sweeps)
#   CHIMERA_SIGNAL_DELAY_S  forward SIGUSR1 once the launcher has run this long (default 3)
#   CHIMERA_SIGNAL_REPEAT_S  send SIGUSR1 to the step again every this many seconds (default 20)
# NCCL_* / OMPI_* settings: see launch/mpirun.sh; srun passes the whole environment to tasks.

CHIMERA_REQUEUE_CODE=${CHIMERA_REQUEUE_CODE:-75}

# The sbatch script runs from a spool copy, so $0 says nothing about where the repo is.
chimera_slurm_home() {
  local home=${CHIMERA_HOME:-${SLURM_SUBMIT_DIR:-$PWD}}
  if [ ! -x "$home/launch/rank.sh" ]; then
    echo "chimera sbatch: $home is not a Chimera checkout (no launch/rank.sh); set CHIMERA_HOME" >&2
    return 2
  fi
  echo "$home"
}

# Seconds left to this job (squeue's %L: [days-]hours:minutes:seconds, minutes:seconds, ...);
# prints nothing when the job has no limit or squeue cannot tell.
chimera_slurm_seconds_left() {
  local left d=0 h=0 m=0 s=0 rest
  left=$(squeue -h -j "$SLURM_JOB_ID" -o %L 2>/dev/null | head -n1 || true)
  case $left in ''|UNLIMITED|NOT_SET|INVALID) return 0 ;; esac
  if [[ $left == *-* ]]; then d=${left%%-*}; rest=${left#*-}; else rest=$left; fi
  IFS=: read -r -a parts <<<"$rest"
  case ${#parts[@]} in
    3) h=${parts[0]}; m=${parts[1]}; s=${parts[2]} ;;
    2) m=${parts[0]}; s=${parts[1]} ;;
    1) s=${parts[0]} ;;
  esac
  echo $(((10#$d * 24 + 10#$h) * 3600 + 10#$m * 60 + 10#$s))
}

# Most tasks SLURM put on one node: "2(x3),1" -> 2.
chimera_slurm_max_tasks_per_node() {
  local spec=${SLURM_TASKS_PER_NODE:-${SLURM_NTASKS:-1}} g n max=0
  IFS=',' read -r -a groups <<<"$spec"
  for g in "${groups[@]}"; do n=${g%%(*}; [ "$n" -gt "$max" ] && max=$n; done
  echo "$max"
}

chimera_slurm_print_allocation() {
  local hosts
  hosts=$(scontrol show hostnames "${SLURM_JOB_NODELIST:-}" 2>/dev/null | paste -sd, - || true)
  echo "chimera sbatch: job ${SLURM_JOB_ID} (${SLURM_JOB_NAME:-}) restart ${SLURM_RESTART_COUNT:-0}"
  echo "chimera sbatch: nodes ${SLURM_JOB_NUM_NODES:-1} [${hosts:-${SLURM_JOB_NODELIST:-?}}]," \
    "tasks ${SLURM_NTASKS:-?} (per node ${SLURM_TASKS_PER_NODE:-?}), cpus/task ${SLURM_CPUS_PER_TASK:-1}," \
    "GPUs on this node ${SLURM_GPUS_ON_NODE:-0} [${SLURM_JOB_GPUS:-${CUDA_VISIBLE_DEVICES:-none}}]"
}

chimera_slurm_check_allocation() {
  local per_node gpus=${SLURM_GPUS_ON_NODE:-0}
  per_node=$(chimera_slurm_max_tasks_per_node)
  if [ "$gpus" -gt 0 ] && [ "$per_node" -gt "$gpus" ] && [ -z "${SLURM_GPUS_PER_TASK:-}" ]; then
    echo "chimera sbatch: refusing layout: ${per_node} tasks on a node with ${gpus} GPU(s);" \
      "two ranks would share a GPU. Use --ntasks-per-node equal to --gpus-per-node." >&2
    return 2
  fi
}

# -- signals ----------------------------------------------------------------------------------
# SIGUSR1 may come at any time: before the step exists (a job that starts, or restarts, with less
# time left than the --signal lead gets it at once), while the tasks are still starting, or twice
# (`scancel --full` signals this shell and every task). The traps are set first thing; the signal
# is forwarded as soon as a step runs and sent again every CHIMERA_SIGNAL_REPEAT_S while the step
# lives. Repeating is harmless (Chimera's second SIGUSR1 changes nothing) and covers a task that
# had not started Chimera yet (launch/rank.sh ignores SIGUSR1 until Chimera catches it, so an early
# signal is lost, never fatal).
_chimera_signals=0      # trapped signals so far (tells an interrupted `wait` from the step's end)
_chimera_usr1=0         # 1 once SIGUSR1 arrived
_chimera_terminated=0   # 1 once SIGTERM arrived
_chimera_step_pid=""
_chimera_step_started=0
_chimera_forwarder=""

# Background loop: SIGUSR1 to the step now (or once the launcher has been running
# CHIMERA_SIGNAL_DELAY_S: srun and mpirun die of a SIGUSR1 that comes before they install their
# handlers), then every CHIMERA_SIGNAL_REPEAT_S, until the step is gone. It ignores SIGUSR1 itself
# (`scancel --full` signals every process of the batch step).
_chimera_start_forwarder() {
  [ -n "$_chimera_step_pid" ] && [ -z "$_chimera_forwarder" ] || return 0
  local pid=$_chimera_step_pid repeat=${CHIMERA_SIGNAL_REPEAT_S:-20} n=0
  local young=$(( ${CHIMERA_SIGNAL_DELAY_S:-3} - (SECONDS - _chimera_step_started) ))
  (
    # Sleeps in the background and waits for them: bash runs the TERM trap (sent when the step
    # has ended) only once the foreground command is done, `wait` returns at once instead.
    nap=""
    trap '' USR1
    trap '[ -n "$nap" ] && kill "$nap" 2>/dev/null; exit 0' TERM
    if [ "$young" -gt 0 ]; then sleep "$young" & nap=$!; wait "$nap" || true; fi
    while kill -0 "$pid" 2>/dev/null; do
      n=$((n + 1))
      echo "chimera sbatch: SIGUSR1 -> step (pid ${pid}, ${n}): checkpoint and exit ${CHIMERA_REQUEUE_CODE}"
      kill -USR1 "$pid" 2>/dev/null || break
      sleep "$repeat" & nap=$!
      wait "$nap" || true
    done
  ) &
  _chimera_forwarder=$!
}

_chimera_on_usr1() {
  _chimera_signals=$((_chimera_signals + 1))
  if [ "$_chimera_usr1" = 0 ]; then
    _chimera_usr1=1
    echo "chimera sbatch: SIGUSR1 (time limit near, or preemption): asking the step to checkpoint"
  fi
  _chimera_start_forwarder
}

_chimera_on_term() {
  _chimera_signals=$((_chimera_signals + 1))
  _chimera_terminated=1
  echo "chimera sbatch: SIGTERM (cancelled, preempted or out of time): the step checkpoints, no requeue"
}

chimera_slurm_stage() {
  # Before anything else (see above): an untrapped SIGUSR1 would end this shell.
  trap _chimera_on_usr1 USR1
  # SIGTERM (scancel, preemption, time limit) reaches every task directly from SLURM (and srun
  # forwards its own: Chimera takes a second SIGTERM calmly); this shell stays alive to report the
  # step's exit code instead of dying before it. A job that got SIGTERM is never requeued by this
  # script: `scancel` means stop (scontrol would otherwise requeue a cancelled job), and
  # preemption with PreemptMode=REQUEUE is requeued by SLURM itself.
  trap _chimera_on_term TERM
  local stage=$1
  shift
  local home bin launcher left margin minutes rc seen
  home=$(chimera_slurm_home) || exit 2
  bin=${CHIMERA_BIN:-$home/build/chimera}
  launcher=${CHIMERA_LAUNCHER:-srun}
  [ -x "$bin" ] || { echo "chimera sbatch: chimera binary '$bin' not executable; set CHIMERA_BIN" >&2; exit 2; }

  chimera_slurm_print_allocation
  chimera_slurm_check_allocation || exit 2

  local overrides=(checkpoint.resume=auto)
  left=$(chimera_slurm_seconds_left)
  margin=${CHIMERA_TIME_MARGIN_S:-300}
  if [ -n "$left" ]; then
    # At least 6 s, so a job started with less time than the margin still checkpoints once.
    minutes=$(awk -v l="$left" -v m="$margin" 'BEGIN { x = (l - m) / 60; if (x < 0.1) x = 0.1; printf "%.2f", x }')
    overrides+=("train.max_minutes=$minutes")
    echo "chimera sbatch: ${left} s left, train.max_minutes=${minutes} (margin ${margin} s)"
  fi

  export CHIMERA_EXPECT_WORLD_SIZE=${SLURM_NTASKS:-1}
  export CHIMERA_LOG_DIR=${CHIMERA_LOG_ROOT:-logs}/${SLURM_JOB_NAME:-chimera}-${SLURM_JOB_ID}
  export NCCL_NVLS_ENABLE=${NCCL_NVLS_ENABLE:-0}
  mkdir -p "$CHIMERA_LOG_DIR"

  local cmd
  case $launcher in
    srun)
      cmd=(srun --mpi="${CHIMERA_SRUN_MPI:-pmix}" --ntasks="${SLURM_NTASKS:-1}" --label)
      # srun no longer inherits sbatch's --cpus-per-task (SLURM >= 22.05): without it each task
      # is bound to one core, its loader threads included.
      [ -n "${SLURM_CPUS_PER_TASK:-}" ] && cmd+=(--cpus-per-task="$SLURM_CPUS_PER_TASK")
      if [ -n "${CHIMERA_SRUN_ARGS:-}" ]; then
        local extra
        read -r -a extra <<<"$CHIMERA_SRUN_ARGS"
        cmd+=("${extra[@]}")
      fi
      cmd+=("$home/launch/rank.sh" "$bin")
      ;;
    mpirun)
      # mpirun reads the allocation itself (hosts and slots); ranks per node as SLURM placed them.
      export CHIMERA_BIN=$bin
      cmd=("$home/launch/mpirun.sh" --np "${SLURM_NTASKS:-1}" --ppn "$(chimera_slurm_max_tasks_per_node)" --)
      ;;
    *) echo "chimera sbatch: CHIMERA_LAUNCHER must be srun or mpirun, not '$launcher'" >&2; exit 2 ;;
  esac
  # A job array (sbatch --array, launch/slurm/pipeline.sh's λ and seed sweeps): task i adds the
  # key=value words of line i (0-based) of CHIMERA_ARRAY_FILE after the job's own arguments.
  local task_args=()
  if [ -n "${CHIMERA_ARRAY_FILE:-}" ]; then
    local line
    if [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
      echo "chimera sbatch: CHIMERA_ARRAY_FILE is set but this job is not an array task (sbatch --array)" >&2
      exit 2
    fi
    line=$(sed -n "$((SLURM_ARRAY_TASK_ID + 1))p" "$CHIMERA_ARRAY_FILE" 2>/dev/null || true)
    if [ -z "$line" ]; then
      echo "chimera sbatch: $CHIMERA_ARRAY_FILE has no line for array task ${SLURM_ARRAY_TASK_ID}" >&2
      exit 2
    fi
    read -r -a task_args <<<"$line"
    echo "chimera sbatch: array task ${SLURM_ARRAY_TASK_ID} of job ${SLURM_ARRAY_JOB_ID:-?}: ${task_args[*]}"
  fi
  cmd+=("$stage" "${overrides[@]}" "$@" "${task_args[@]}")
  echo "chimera sbatch: $(printf '%q ' "${cmd[@]}")"

  # The step runs in the background so that this shell can take SIGUSR1 while it waits
  # (bash runs a trap only between commands, and `wait` returns early for a trapped signal).
  "${cmd[@]}" &
  _chimera_step_pid=$!
  _chimera_step_started=$SECONDS
  [ "$_chimera_usr1" = 1 ] && _chimera_start_forwarder  # the signal came before the step
  while :; do
    seen=$_chimera_signals
    rc=0
    wait "$_chimera_step_pid" || rc=$?
    # > 128 and a trap ran: `wait` was cut short, the step may still run (bash keeps the exit
    # status of a step that ended meanwhile, so waiting again is always right).
    [ "$rc" -gt 128 ] && [ "$seen" != "$_chimera_signals" ] && continue
    break
  done
  if [ -n "$_chimera_forwarder" ]; then
    kill "$_chimera_forwarder" 2>/dev/null || true
    wait "$_chimera_forwarder" 2>/dev/null || true
  fi
  echo "chimera sbatch: step exited ${rc}"
  # From here on a signal must not cut `scontrol requeue` short.
  trap '' USR1
  trap - TERM

  if [ "$rc" -eq "$CHIMERA_REQUEUE_CODE" ]; then
    if [ "${CHIMERA_NO_REQUEUE:-0}" = 1 ] || [ "$_chimera_terminated" = 1 ]; then
      echo "chimera sbatch: checkpointed; not requeueing (CHIMERA_NO_REQUEUE=1 or SIGTERM)"
      exit "$rc"
    fi
    echo "chimera sbatch: checkpointed; requeueing job ${SLURM_JOB_ID} (it resumes with checkpoint.resume=auto)"
    if scontrol requeue "$SLURM_JOB_ID"; then
      # SLURM now ends this instance of the job; nothing else to do.
      exit 0
    fi
    echo "chimera sbatch: scontrol requeue failed (job cancelled, or submitted with --no-requeue)" >&2
  fi
  exit "$rc"
}
