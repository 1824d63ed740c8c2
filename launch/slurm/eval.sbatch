#!/usr/bin/env bash
# Chimera `eval` as a SLURM batch job: Table 1 of the checkpoints it is given (eval.checkpoints),
# on one GPU by default (an evaluation is minutes; pass --ntasks-per-node/--gpus-per-node for more).
#
#   mkdir -p logs
#   sbatch launch/slurm/eval.sbatch --config configs/paper-student.yaml "eval.checkpoints=[runs/a,runs/b]" \
#     eval.out=runs/eval
#
# Everything after the script name goes to `chimera eval`. An evaluation keeps no checkpoint, so
# this job is not signalled before its time limit nor requeued: give it the --time it needs.
#SBATCH --job-name=chimera-eval
#SBATCH --nodes=1
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=1
#SBATCH --cpus-per-task=8
#SBATCH --time=02:00:00
#SBATCH --output=logs/%x-%j.out
set -euo pipefail
home=${CHIMERA_HOME:-${SLURM_SUBMIT_DIR:-.}}
# shellcheck source=launch/slurm/common.sh
source "$home/launch/slurm/common.sh"
CHIMERA_NO_REQUEUE=1 chimera_slurm_stage eval "$@"
