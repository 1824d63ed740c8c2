#!/usr/bin/env bash
# Per-rank wrapper: `mpirun ... launch/rank.sh CMD ARGS...` or `srun ... launch/rank.sh CMD ARGS...`.
#
# For one rank it
#   1. resolves who it is from the launcher's environment (OMPI_COMM_WORLD_* wins over SLURM_*,
#      the same order as launch/world_info.h),
#   2. prints one line with host, rank, local rank and GPUs, so the job log shows what the
#      launcher actually allocated before any model is built,
#   3. refuses a wrong layout with a clear message and exit code 2 (DESIGN.md §8: usage/config):
#        - world size != CHIMERA_EXPECT_WORLD_SIZE (the sbatch scripts set it to SLURM_NTASKS,
#          launch/mpirun.sh to -np), or != SLURM_NTASKS when mpirun runs inside an allocation;
#        - more ranks on this host than GPUs visible to them (two ranks on one GPU), unless SLURM
#          binds one GPU per task (--gpus-per-task / --gpu-bind), where each rank sees its own;
#   4. copies stdout+stderr into CHIMERA_LOG_DIR/rank-<R>.log when CHIMERA_LOG_DIR is set
#      (before step 2, so the world line and any refusal are in the rank's log), and
#   5. sets OMP_NUM_THREADS when it is unset (the host's cores shared among its ranks), and
#   6. exec's the command, so signals from srun/mpirun (USR1, TERM) reach Chimera itself, with
#      SIGUSR1 *ignored*: a preemption signal that comes while the task is still starting (this
#      script, the exec, loading LibTorch) is dropped instead of killing it; Chimera catches
#      SIGUSR1 from its first instruction on (launch/signals.h) and the sbatch script sends it
#      again while the step runs. A payload that is a shell script must reset the disposition
#      first (bash cannot trap a signal ignored on entry): `exec env --default-signal=USR1 "$0" "$@"`
#      (tests/slurm/fake_chimera.sh does).
# Chimera repeats checks 3 after MPI_Init (it also catches "N singletons": srun with the wrong
# --mpi plugin, where every process believes it is rank 0 of 1).
#
# Environment read here:
#   CHIMERA_EXPECT_WORLD_SIZE  ranks the job was sized for (unset: no check)
#   CHIMERA_LOG_DIR            directory for per-rank logs (unset: no per-rank file)
#   CHIMERA_SKIP_GPU_CHECK=1   skip the one-rank-per-GPU check (e.g. MPS on purpose)
#   CHIMERA_GPUS_PER_TASK_BOUND=1  each task is bound to its own GPU by the scheduler
#   CUDA_VISIBLE_DEVICES, SLURM_GPUS_PER_TASK, SLURM_STEP_GPUS, SLURM_JOB_GPUS: GPUs seen
set -euo pipefail
# SIGUSR1 ignored from here through the exec (step 6); inherited by the command.
trap '' USR1

if [ $# -eq 0 ]; then
  echo "usage: $0 COMMAND [ARGS...]   (run under mpirun or srun)" >&2
  exit 2
fi

die_layout() {
  echo "chimera launch: refusing layout on $(hostname -s) rank ${rank}: $*" >&2
  exit 2
}

# -- who am I ---------------------------------------------------------------------------------
launcher=single
rank=0 size=1 local_rank=0 local_size=1
if [ -n "${OMPI_COMM_WORLD_SIZE:-}" ]; then
  launcher=mpirun
  rank=${OMPI_COMM_WORLD_RANK:?}
  size=${OMPI_COMM_WORLD_SIZE}
  local_rank=${OMPI_COMM_WORLD_LOCAL_RANK:-0}
  local_size=${OMPI_COMM_WORLD_LOCAL_SIZE:-1}
elif [ -n "${SLURM_STEP_ID:-}" ] && [ -n "${SLURM_PROCID:-}" ]; then
  launcher=srun
  rank=${SLURM_PROCID}
  size=${SLURM_STEP_NUM_TASKS:-${SLURM_NTASKS:-1}}
  local_rank=${SLURM_LOCALID:-0}
  # SLURM_STEP_TASKS_PER_NODE looks like "2(x3),1": tasks of node 0,1,2 = 2, node 3 = 1.
  local_size=1
  node=0
  IFS=',' read -r -a groups <<<"${SLURM_STEP_TASKS_PER_NODE:-${SLURM_TASKS_PER_NODE:-1}}"
  for g in "${groups[@]}"; do
    n=${g%%(*}
    reps=1
    if [[ $g == *"(x"* ]]; then reps=${g##*(x}; reps=${reps%)}; fi
    if [ "${SLURM_NODEID:-0}" -lt $((node + reps)) ]; then local_size=$n; break; fi
    node=$((node + reps))
  done
fi

# -- GPUs this rank can see ------------------------------------------------------------------
gpus=""
if [ -n "${CUDA_VISIBLE_DEVICES:-}" ] && [ "${CUDA_VISIBLE_DEVICES}" != "-1" ] \
   && [ "${CUDA_VISIBLE_DEVICES}" != "NoDevFiles" ]; then
  gpus=${CUDA_VISIBLE_DEVICES}
elif command -v nvidia-smi >/dev/null 2>&1; then
  gpus=$(nvidia-smi --query-gpu=index --format=csv,noheader 2>/dev/null | paste -sd, - || true)
fi
n_gpus=0
if [ -n "$gpus" ]; then
  IFS=',' read -r -a gpu_list <<<"$gpus"
  n_gpus=${#gpu_list[@]}
fi

# -- per-rank log (before anything is printed, so the world line and refusals land in it) -----
if [ -n "${CHIMERA_LOG_DIR:-}" ]; then
  mkdir -p "$CHIMERA_LOG_DIR"
  # Process substitution keeps this PID for the payload (exec below), so signals go to it.
  # srun and slurmstepd signal every process of a task: tee ignores USR1/TERM/INT/HUP (and
  # ends at EOF when the payload exits), else it would die first and the payload would get
  # SIGPIPE while writing its preemption checkpoint message.
  exec > >(trap '' USR1 TERM INT HUP; exec tee -a "${CHIMERA_LOG_DIR}/rank-${rank}.log") 2>&1
fi

# -- CPU threads ------------------------------------------------------------------------------
# Ranks of one host share its cores: each one's intra-op pool sized for all of them makes their
# spinning threads starve each other (30x slower steps seen on 2 cores). As torchrun does, an
# unset OMP_NUM_THREADS becomes the cores this rank may use divided by the ranks sharing them;
# a rank the launcher bound to its own cores (fewer than the host's) shares them with no one.
if [ -z "${OMP_NUM_THREADS:-}" ]; then
  cpus=$(nproc)
  sharing=$local_size
  [ "$cpus" -lt "$(nproc --all)" ] && sharing=1
  OMP_NUM_THREADS=$((cpus / sharing))
  [ "$OMP_NUM_THREADS" -lt 1 ] && OMP_NUM_THREADS=1
  export OMP_NUM_THREADS
fi

echo "chimera world: launcher=${launcher} host=$(hostname -s) rank=${rank}/${size}" \
  "local_rank=${local_rank}/${local_size} gpus=${gpus:-none} omp_threads=${OMP_NUM_THREADS}" \
  "slurm_job=${SLURM_JOB_ID:-none} slurm_ntasks=${SLURM_NTASKS:-none}" \
  "restart=${SLURM_RESTART_COUNT:-0}"

# -- layout checks ----------------------------------------------------------------------------
if [ "$rank" -ge "$size" ] || [ "$local_rank" -ge "$local_size" ]; then
  die_layout "rank ${rank}/${size}, local rank ${local_rank}/${local_size} is out of range"
fi
if [ -n "${CHIMERA_EXPECT_WORLD_SIZE:-}" ] && [ "$size" -ne "$CHIMERA_EXPECT_WORLD_SIZE" ]; then
  die_layout "world size ${size} (${launcher}) != ${CHIMERA_EXPECT_WORLD_SIZE} tasks the job" \
    "was sized for (SLURM_NTASKS / -np); fix --ntasks or -np so both agree"
fi
if [ "$launcher" = mpirun ] && [ -n "${SLURM_JOB_ID:-}" ] && [ -n "${SLURM_NTASKS:-}" ] \
   && [ "$size" -ne "$SLURM_NTASKS" ]; then
  die_layout "mpirun started ${size} ranks but the SLURM allocation has SLURM_NTASKS=${SLURM_NTASKS}"
fi
if [ "${CHIMERA_SKIP_GPU_CHECK:-0}" != 1 ] && [ "$n_gpus" -gt 0 ] && [ "$local_size" -gt "$n_gpus" ]; then
  # One visible GPU per rank is fine when the scheduler gave every task its own device.
  if [ "$n_gpus" -eq 1 ] && { [ -n "${SLURM_GPUS_PER_TASK:-}" ] || [ "${CHIMERA_GPUS_PER_TASK_BOUND:-0}" = 1 ]; }; then
    :
  else
    die_layout "${local_size} ranks on this host but only ${n_gpus} GPU(s) visible (${gpus}):" \
      "two ranks would share a GPU; start one rank per GPU (--ntasks-per-node / ppr:N:node)"
  fi
fi

exec "$@"
