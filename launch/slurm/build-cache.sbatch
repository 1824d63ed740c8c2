#!/usr/bin/env bash
# Chimera `build-cache` as a SLURM batch job; one task per GPU, any number of nodes.
#
#   mkdir -p logs
#   sbatch launch/slurm/build-cache.sbatch --config configs/paper-teacher.yaml [key=value ...]
#   sbatch --nodes=4 --time=12:00:00 launch/slurm/build-cache.sbatch --config configs/paper-teacher.yaml
#
# Everything after the script name goes to `chimera build-cache`. The #SBATCH lines below are
# defaults; options given to sbatch on its command line win over them. What the job does on
# start, on SIGUSR1 and on exit code 75 (requeue): see launch/slurm/common.sh.
#SBATCH --job-name=chimera-cache
#SBATCH --nodes=1
#SBATCH --ntasks-per-node=8
#SBATCH --gpus-per-node=8
#SBATCH --cpus-per-task=8
#SBATCH --time=04:00:00
# SIGUSR1 to this batch shell (B:) 120 s before the time limit; forwarded to the step, Chimera
# checkpoints and exits 75, the job requeues itself and resumes (checkpoint.resume=auto).
#SBATCH --signal=B:USR1@120
#SBATCH --requeue
# Requeued runs keep the job id: append to the job's log instead of overwriting it.
#SBATCH --open-mode=append
#SBATCH --output=logs/%x-%j.out
set -euo pipefail
home=${CHIMERA_HOME:-${SLURM_SUBMIT_DIR:-.}}
# shellcheck source=launch/slurm/common.sh
source "$home/launch/slurm/common.sh"
chimera_slurm_stage build-cache "$@"
