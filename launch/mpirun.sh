#!/usr/bin/env bash
# Starts a Chimera stage with OpenMPI's mpirun: one process per GPU, on one or several hosts.
#
#   launch/mpirun.sh [OPTIONS] [--] STAGE [CHIMERA ARGS...]
#
#   launch/mpirun.sh -n 8 -- train-teacher --config configs/paper-teacher.yaml
#   launch/mpirun.sh --hostfile hosts.txt --ppn 8 -- distill --config configs/paper-student.yaml
#   launch/mpirun.sh -H node1:8,node2:8 --ppn 8 -- train-teacher --config c.yaml train.epochs=3
#
# Options (each also settable by the environment variable in brackets):
#   -n, --np N          total ranks [CHIMERA_NP]; default: ppn x hosts, or SLURM_NTASKS inside an
#                       allocation, or 1
#   --ppn N             ranks per host = GPUs per host [CHIMERA_PPN]; default: GPUs seen by
#                       nvidia-smi on this host, else 1 (CPU); mapped with --map-by ppr:N:node
#   --hostfile FILE     OpenMPI hostfile ("node1 slots=8" per line) [CHIMERA_HOSTFILE]
#   -H, --hosts LIST    host list "node1:8,node2:8" [CHIMERA_HOSTS]
#   --bind-to WHAT      core|socket|numa|none [CHIMERA_BIND_TO]; default socket: a GPU rank's data
#                       loader threads stay on the socket next to its GPU without being pinned to
#                       one core
#   --oversubscribe     allow more ranks than cores (CPU tests on small machines)
#   --dry-run           print the mpirun command instead of running it [CHIMERA_DRY_RUN=1]
# Other environment:
#   CHIMERA_BIN         the chimera binary (default: <repo>/build/chimera); tests point it at a
#                       stand-in payload with the same command line
#   CHIMERA_MPIRUN      mpirun to use (default: mpirun on PATH)
#   CHIMERA_MPIRUN_ARGS extra mpirun arguments, split on spaces (e.g. "--mca btl_tcp_if_include eth0")
#   CHIMERA_LOG_DIR     per-rank logs rank-<R>.log (default: logs/mpirun-<timestamp>; "" = none)
#   CHIMERA_MPI_KILL_TIMEOUT_S  OpenMPI's odls_base_sigkill_timeout (its default: 1 s): when mpirun
#                       ends a job (it got SIGTERM, or a rank exited non-zero, e.g. 75 a moment
#                       before the others) it sends SIGCONT, waits T, SIGTERM, waits T, SIGKILL.
#                       Raise it (e.g. 15) so that a SIGTERM'd job has time to write its
#                       checkpoint; every exit 75 then takes about 2 T longer
#
# Exported to every rank with -x (mpirun does not forward the environment to remote hosts):
#   CHIMERA_*, NCCL_*, CUDA_*, UCX_*, OMP_NUM_THREADS, LD_LIBRARY_PATH, PATH.
# The NCCL/OpenMPI settings that matter on a cluster:
#   NCCL_SOCKET_IFNAME  interface for NCCL's bootstrap and socket transport (e.g. ib0, eth0);
#                       a wrong guess (docker0, lo) hangs the first all-reduce across hosts
#   NCCL_IB_HCA         InfiniBand adapters to use (e.g. mlx5_0,mlx5_1)
#   NCCL_NVLS_ENABLE    NVLink SHARP / multicast; this script defaults it to 0 because it needs
#                       a fabric manager with multicast set up and fails at init otherwise
#   NCCL_DEBUG=INFO     prints the transport NCCL chose per ring (IB, socket, P2P)
#   OMPI_MCA_btl        OpenMPI byte-transfer layers for the CPU collectives, e.g. "self,vader,tcp"
#                       (OMPI_MCA_* are read by mpirun itself and forwarded to every rank)
#   OMPI_MCA_btl_tcp_if_include  the interface for MPI's TCP traffic (same rule as NCCL's)
#   OMPI_MCA_plm_rsh_agent  how mpirun starts its daemon on the other hosts (default ssh; the
#                       multi-node test uses tests/multinode/enter_host.sh, see CLUSTER.md)
# Running as root (containers): --allow-run-as-root is added when uid is 0.
# Signals: SIGUSR1 to mpirun (this script exec's it) is forwarded to every rank at once: the
# graceful stop (checkpoint, exit 75). SIGTERM makes mpirun end the job (SIGTERM to the ranks
# after CHIMERA_MPI_KILL_TIMEOUT_S, SIGKILL after twice that): the ranks checkpoint if they have
# the time, and mpirun exits 1, not 75. Prefer SIGUSR1.
# Exit code: mpirun's, i.e. Chimera's; 75 = checkpointed after SIGUSR1/SIGTERM or
# train.max_minutes, restart with checkpoint.resume=auto.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
repo=$(dirname "$here")

np=${CHIMERA_NP:-}
ppn=${CHIMERA_PPN:-}
hostfile=${CHIMERA_HOSTFILE:-}
hosts=${CHIMERA_HOSTS:-}
bind_to=${CHIMERA_BIND_TO:-socket}
oversubscribe=0
dry_run=${CHIMERA_DRY_RUN:-0}

usage() { sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit "${1:-0}"; }

while [ $# -gt 0 ]; do
  case $1 in
    -n|-np|--np) np=$2; shift 2 ;;
    --ppn) ppn=$2; shift 2 ;;
    --hostfile) hostfile=$2; shift 2 ;;
    -H|--hosts) hosts=$2; shift 2 ;;
    --bind-to) bind_to=$2; shift 2 ;;
    --oversubscribe) oversubscribe=1; shift ;;
    --dry-run) dry_run=1; shift ;;
    -h|--help) usage 0 ;;
    --) shift; break ;;
    -*) echo "mpirun.sh: unknown option $1 (put chimera's own options after --)" >&2; usage 2 ;;
    *) break ;;
  esac
done
[ $# -gt 0 ] || { echo "mpirun.sh: missing the chimera stage (train-teacher, distill, ...)" >&2; usage 2; }

bin=${CHIMERA_BIN:-$repo/build/chimera}
if [ ! -x "$bin" ]; then
  echo "mpirun.sh: chimera binary '$bin' not found or not executable (build it, or set CHIMERA_BIN)" >&2
  exit 2
fi

# Ranks per host: one per GPU.
if [ -z "$ppn" ]; then
  ppn=1
  if command -v nvidia-smi >/dev/null 2>&1; then
    g=$(nvidia-smi -L 2>/dev/null | grep -c '^GPU' || true)
    [ "${g:-0}" -gt 0 ] && ppn=$g
  fi
fi
n_hosts=1
if [ -n "$hostfile" ]; then
  n_hosts=$(grep -cEv '^[[:space:]]*(#|$)' "$hostfile")
elif [ -n "$hosts" ]; then
  IFS=',' read -r -a host_arr <<<"$hosts"
  n_hosts=${#host_arr[@]}
elif [ -n "${SLURM_JOB_NUM_NODES:-}" ]; then
  n_hosts=$SLURM_JOB_NUM_NODES  # mpirun reads the allocation itself (ras/slurm)
fi
if [ -z "$np" ]; then
  if [ -n "${SLURM_NTASKS:-}" ] && [ -z "$hostfile$hosts" ]; then np=$SLURM_NTASKS; else np=$((ppn * n_hosts)); fi
fi

cmd=("${CHIMERA_MPIRUN:-mpirun}" -np "$np" --map-by "ppr:${ppn}:node" --bind-to "$bind_to")
[ -n "$hostfile" ] && cmd+=(--hostfile "$hostfile")
[ -n "$hosts" ] && cmd+=(-H "$hosts")
[ "$oversubscribe" = 1 ] && cmd+=(--oversubscribe)
[ "$(id -u)" -eq 0 ] && cmd+=(--allow-run-as-root)
# Report where each rank was bound: the first thing to look at when a job is slow.
cmd+=(--report-bindings)
[ -n "${CHIMERA_MPI_KILL_TIMEOUT_S:-}" ] && cmd+=(--mca odls_base_sigkill_timeout "$CHIMERA_MPI_KILL_TIMEOUT_S")

export NCCL_NVLS_ENABLE=${NCCL_NVLS_ENABLE:-0}
export CHIMERA_EXPECT_WORLD_SIZE=$np
export CHIMERA_LOG_DIR=${CHIMERA_LOG_DIR-logs/mpirun-$(date +%Y%m%d-%H%M%S)}
while IFS='=' read -r name _; do
  case $name in
    CHIMERA_*|NCCL_*|CUDA_*|UCX_*|OMP_NUM_THREADS|LD_LIBRARY_PATH|PATH) cmd+=(-x "$name") ;;
  esac
done < <(env)

if [ -n "${CHIMERA_MPIRUN_ARGS:-}" ]; then
  read -r -a extra <<<"$CHIMERA_MPIRUN_ARGS"
  cmd+=("${extra[@]}")
fi
cmd+=("$here/rank.sh" "$bin" "$@")

echo "mpirun.sh: ${np} ranks, ${ppn} per host on ${n_hosts} host(s), bind-to ${bind_to}," \
  "logs ${CHIMERA_LOG_DIR:-(none)}" >&2
if [ "$dry_run" = 1 ]; then
  printf '%q ' "${cmd[@]}"; echo
  exit 0
fi
# exec: mpirun receives SIGUSR1/SIGTERM directly and forwards them to every rank.
exec "${cmd[@]}"
