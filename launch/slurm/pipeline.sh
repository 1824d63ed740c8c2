#!/usr/bin/env bash
# Submits the whole Chimera pipeline as three SLURM jobs chained by dependencies:
#   train-teacher  ->(afterok)->  build-cache  ->(afterok)->  distill
# Each job requeues itself on preemption (exit 75) and resumes from its checkpoint; `afterok`
# waits through requeues and only releases the next stage when the previous one COMPLETED.
# If a stage fails, the later ones stay pending with reason DependencyNeverSatisfied
# (and are removed at once with --kill-on-invalid-dep, which this script sets).
#
#   launch/slurm/pipeline.sh [OPTIONS] [-- key=value ...]
#
# Options:
#   --run-dir DIR         where the stages put their outputs (default runs/pipeline):
#                         DIR/teacher (train.out), DIR/cache (cache.out, distill.cache),
#                         DIR/student (distill.out); the teacher checkpoint handed to
#                         build-cache and distill is DIR/teacher (its latest valid checkpoint)
#   --teacher-config F    config of train-teacher and build-cache (default configs/paper-teacher.yaml)
#   --student-config F    config of distill (default configs/paper-student.yaml)
#   --config F            one config for all three stages (e.g. configs/tiny.yaml)
#   --sbatch "ARGS"       sbatch options for every job, split on spaces (e.g. "--nodes=4 -p gpu")
#   --teacher-sbatch / --cache-sbatch / --student-sbatch "ARGS"   options for one job only
#   --test-only           `sbatch --test-only` every job (validates, submits nothing; no chain)
#   --dry-run             print the sbatch commands only
# Arguments after -- are passed to every stage (key=value overrides).
# Prints "teacher=ID cache=ID student=ID" on the last line.
# Environment: as for the sbatch scripts (launch/slurm/common.sh), e.g. CHIMERA_BIN, CHIMERA_LAUNCHER.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
home=$(cd "$here/../.." && pwd)

run_dir=runs/pipeline
teacher_config=configs/paper-teacher.yaml
student_config=configs/paper-student.yaml
common_sbatch="" teacher_sbatch="" cache_sbatch="" student_sbatch=""
test_only=0 dry_run=0

usage() { sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit "${1:-0}"; }
while [ $# -gt 0 ]; do
  case $1 in
    --run-dir) run_dir=$2; shift 2 ;;
    --teacher-config) teacher_config=$2; shift 2 ;;
    --student-config) student_config=$2; shift 2 ;;
    --config) teacher_config=$2; student_config=$2; shift 2 ;;
    --sbatch) common_sbatch=$2; shift 2 ;;
    --teacher-sbatch) teacher_sbatch=$2; shift 2 ;;
    --cache-sbatch) cache_sbatch=$2; shift 2 ;;
    --student-sbatch) student_sbatch=$2; shift 2 ;;
    --test-only) test_only=1; shift ;;
    --dry-run) dry_run=1; shift ;;
    -h|--help) usage 0 ;;
    --) shift; break ;;
    *) echo "pipeline.sh: unknown option $1" >&2; usage 2 ;;
  esac
done
extra=("$@")

# The jobs run in this directory (sbatch's default); relative paths are resolved against it.
mkdir -p logs "$run_dir"
run_dir=$(cd "$run_dir" && pwd)
export CHIMERA_HOME=${CHIMERA_HOME:-$home}

teacher_out=$run_dir/teacher
cache_out=$run_dir/cache
student_out=$run_dir/student
teacher_ckpt=$teacher_out  # a run directory: its latest valid checkpoint

# submit DEPENDENCY SBATCH_ARGS SCRIPT ARGS... -> prints the job id (or a placeholder)
submit() {
  local dep=$1 args=$2 script=$3
  shift 3
  local cmd=(sbatch --parsable)
  local a
  if [ -n "$common_sbatch" ]; then read -r -a a <<<"$common_sbatch"; cmd+=("${a[@]}"); fi
  if [ -n "$args" ]; then read -r -a a <<<"$args"; cmd+=("${a[@]}"); fi
  [ -n "$dep" ] && cmd+=(--dependency="afterok:$dep" --kill-on-invalid-dep=yes)
  [ "$test_only" = 1 ] && cmd+=(--test-only)
  cmd+=("$here/$script" "$@")
  if [ "$dry_run" = 1 ]; then
    printf '%q ' "${cmd[@]}" >&2; echo >&2
    echo "DRYRUN"
    return
  fi
  if [ "$test_only" = 1 ]; then
    "${cmd[@]}" >&2  # --test-only reports on stderr and submits nothing
    echo "TESTONLY"
    return
  fi
  local id
  id=$("${cmd[@]}")
  echo "${id%%;*}"  # --parsable prints "id[;cluster]"
}

# The id to depend on; none when nothing is really submitted.
chain() { if [ "$test_only" = 1 ] || [ "$dry_run" = 1 ]; then echo ""; else echo "$1"; fi; }

teacher=$(submit "" "$teacher_sbatch" train-teacher.sbatch --config "$teacher_config" \
  "train.out=$teacher_out" "${extra[@]}")
echo "pipeline: train-teacher job ${teacher} -> ${teacher_out}" >&2
cache=$(submit "$(chain "$teacher")" "$cache_sbatch" build-cache.sbatch --config "$teacher_config" \
  "distill.teacher_checkpoint=$teacher_ckpt" "cache.out=$cache_out" "${extra[@]}")
echo "pipeline: build-cache job ${cache} (after ${teacher}) -> ${cache_out}" >&2
student=$(submit "$(chain "$cache")" "$student_sbatch" distill.sbatch --config "$student_config" \
  "distill.teacher_checkpoint=$teacher_ckpt" "distill.cache=$cache_out" "distill.out=$student_out" \
  "${extra[@]}")
echo "pipeline: distill job ${student} (after ${cache}) -> ${student_out}" >&2
echo "teacher=${teacher} cache=${cache} student=${student}"
