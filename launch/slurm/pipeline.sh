#!/usr/bin/env bash
# Submits the whole Chimera pipeline as SLURM jobs chained by dependencies:
#   train-teacher  ->(afterok)->  build-cache  ->(afterok)->  distill (one job, or an array: --lambdas, --seeds)
#   [--kinaema: the Kinaema baseline, distill.weight=0, needs no teacher: starts at once]
#   [--eval: eval of the teacher and every student after all of them ->(afterok)]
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
#   --lambdas L1,L2,...   the Chimera student once per λ (distill.weight), as one job array, task i
#                         in DIR/chimera-L_i (default: one student at the config's λ in DIR/student)
#   --seeds S1,S2,...     every student (and the Kinaema baseline) once per seed (train.seed), in
#                         FOLDER-seed-S; with --lambdas one task per (λ, seed)
#   --kinaema             also the Kinaema baseline (distill.weight=0) in DIR/kinaema[-seed-S]
#   --eval                an eval job once every student job is done: eval.checkpoints = the
#                         teacher and every student, eval.out = DIR/eval
#   --sbatch "ARGS"       sbatch options for every job, split on spaces (e.g. "--nodes=4 -p gpu")
#   --teacher-sbatch / --cache-sbatch / --student-sbatch / --kinaema-sbatch / --eval-sbatch "ARGS"
#                         options for one job only
#   --test-only           `sbatch --test-only` every job (validates, submits nothing; no chain)
#   --dry-run             print the sbatch commands only
# Arguments after -- are passed to every stage (key=value overrides).
# Prints "teacher=ID cache=ID student=ID [kinaema=ID] [eval=ID]" on the last line; array tasks
# read their arguments from DIR/arrays/<job>.txt (launch/slurm/common.sh, CHIMERA_ARRAY_FILE).
# Environment: as for the sbatch scripts (launch/slurm/common.sh), e.g. CHIMERA_BIN, CHIMERA_LAUNCHER.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
home=$(cd "$here/../.." && pwd)

run_dir=runs/pipeline
teacher_config=configs/paper-teacher.yaml
student_config=configs/paper-student.yaml
common_sbatch="" teacher_sbatch="" cache_sbatch="" student_sbatch="" kinaema_sbatch="" eval_sbatch=""
test_only=0 dry_run=0 lambdas="" seeds="" kinaema=0 evaluate=0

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
    --kinaema-sbatch) kinaema_sbatch=$2; shift 2 ;;
    --eval-sbatch) eval_sbatch=$2; shift 2 ;;
    --lambdas) lambdas=$2; shift 2 ;;
    --seeds) seeds=$2; shift 2 ;;
    --kinaema) kinaema=1; shift ;;
    --eval) evaluate=1; shift ;;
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

# submit DEPENDENCY SBATCH_ARGS SCRIPT ARGS... -> prints the job id (or a placeholder).
# DEPENDENCY: job ids joined by ':' (all must end COMPLETED). ARRAY_FILE (a variable): submit
# as a job array, one task per line of that file.
ARRAY_FILE=""
submit() {
  local dep=$1 args=$2 script=$3
  shift 3
  local cmd=(sbatch --parsable)
  if [ -n "$ARRAY_FILE" ]; then
    cmd+=(--array="0-$(($(wc -l <"$ARRAY_FILE") - 1))" --export="ALL,CHIMERA_ARRAY_FILE=$ARRAY_FILE")
  fi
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
# The students: one job, or one array task per (λ, seed), each with its own folder.
IFS=, read -r -a lambda_list <<<"$lambdas"
IFS=, read -r -a seed_list <<<"$seeds"
[ ${#seed_list[@]} -eq 0 ] && seed_list=("")
student_dirs=() student_lines=() kinaema_dirs=() kinaema_lines=()
for seed in "${seed_list[@]}"; do
  suffix=${seed:+-seed-$seed} seed_key=${seed:+train.seed=$seed}
  if [ ${#lambda_list[@]} -eq 0 ]; then
    student_dirs+=("$student_out$suffix")
    student_lines+=("distill.out=$student_out$suffix $seed_key")
  fi
  for lambda in "${lambda_list[@]}"; do
    student_dirs+=("$run_dir/chimera-$lambda$suffix")
    student_lines+=("distill.weight=$lambda distill.out=$run_dir/chimera-$lambda$suffix $seed_key")
  done
  kinaema_dirs+=("$run_dir/kinaema$suffix")
  kinaema_lines+=("distill.out=$run_dir/kinaema$suffix $seed_key")
done
mkdir -p "$run_dir/arrays"
# submit_students NAME DEPENDENCY SBATCH_ARGS LINES...: one job, or an array over the lines. Order
# of the words: student_keys, the line (one job), the user's keys after -- (they win), forced_keys
# (Kinaema's λ = 0 wins over a λ meant for the students); an array task's line comes after all.
# Called as $(submit_students ...): its ARRAY_FILE stays in that subshell.
submit_students() {
  local name=$1 dep=$2 args=$3 words=()
  shift 3
  if [ $# -gt 1 ]; then
    ARRAY_FILE=$run_dir/arrays/$name.txt
    printf '%s\n' "$@" >"$ARRAY_FILE"
  else
    read -r -a words <<<"$1"
  fi
  submit "$dep" "$args" distill.sbatch --config "$student_config" "${student_keys[@]}" "${words[@]}" \
    "${extra[@]}" "${forced_keys[@]}"
}
student_keys=("distill.teacher_checkpoint=$teacher_ckpt" "distill.cache=$cache_out")
forced_keys=()
student=$(submit_students student "$(chain "$cache")" "$student_sbatch" "${student_lines[@]}")
echo "pipeline: distill job ${student} (after ${cache}) -> ${student_dirs[*]}" >&2
summary="teacher=${teacher} cache=${cache} student=${student}"
after_students=$(chain "$student")
kinaema_job=""
if [ "$kinaema" = 1 ]; then
  student_keys=()  # no teacher, no cache
  forced_keys=(distill.weight=0)
  kinaema_job=$(submit_students kinaema "" "$kinaema_sbatch" "${kinaema_lines[@]}")
  echo "pipeline: Kinaema job ${kinaema_job} -> ${kinaema_dirs[*]}" >&2
  summary+=" kinaema=${kinaema_job}"
  after_students=${after_students:+$after_students:}$(chain "$kinaema_job")
  student_dirs+=("${kinaema_dirs[@]}")
fi
if [ "$evaluate" = 1 ]; then
  checkpoints=$(IFS=,; echo "$teacher_ckpt,${student_dirs[*]}")
  eval_job=$(submit "$after_students" "$eval_sbatch" eval.sbatch --config "$student_config" "${extra[@]}" \
    "eval.checkpoints=[$checkpoints]" "eval.out=$run_dir/eval")
  echo "pipeline: eval job ${eval_job} (after ${student}${kinaema_job:+ and $kinaema_job}) -> $run_dir/eval" >&2
  summary+=" eval=${eval_job}"
fi
echo "$summary"
