#!/usr/bin/env bash
# Teacher variants side by side on one machine, each a scripts/repro.sh root of its own:
#   scripts/teacher_ablation.sh VARIANTS ROOT STAGE...
# VARIANTS is a text file with one variant per line, "NAME KEY=VALUE ..." (# starts a comment;
# configs/teacher-ablation.txt is the issue-28 set): variant NAME runs in ROOT/NAME with its keys
# added to REPRO_OVERRIDES. Variants whose data.* keys agree share one data folder
# (ROOT/data-<hash>), so each data set is simulated once.
# A REPRO_*=VALUE word of a line is an environment variable for that variant's repro.sh (e.g.
# REPRO_ENCODER_STEPS=0: no pre-trained encoder for it while others have one).
# STAGE is a repro.sh stage. Training stages (teacher, history) run for every variant at once, and
# so does a chain "A,B" (each variant runs A then B in its own process: "encoder,teacher" lets one
# variant pre-train its encoder while another already trains); every other stage (data, eval,
# eval-train-motion, teacher-check, pack DIR) runs variant after
# variant, so that variants sharing data never simulate the same file at once. pack DIR packs
# each variant into DIR/NAME.tar.gz (its runs, logs and eval analyses; predictions.h5 and a
# pre-trained encoder's checkpoints left out, its encoder.pt kept).
# ROOT/NAME/steps.env is written once from ABLATION_STEPS (default 3000) with the curriculum
# fractions of repro.sh's calibrate (hold 0.3, ramp 0.4): every variant trains the same steps.
# ROOT/summary.md collects each variant's prior_baseline.md after an eval stage.
set -uo pipefail
cd "$(dirname "$0")/.." || exit 1
variants_file=${1:?usage: scripts/teacher_ablation.sh VARIANTS ROOT STAGE...}
root=${2:?usage: scripts/teacher_ablation.sh VARIANTS ROOT STAGE...}
shift 2
[ -f "$variants_file" ] || { echo "teacher_ablation: no variants file $variants_file" >&2; exit 2; }
mkdir -p "$root"

names=()
declare -A keys
while read -r name rest; do
  [[ -z $name || $name == \#* ]] && continue
  [[ $name =~ ^[A-Za-z0-9_.-]+$ ]] || { echo "teacher_ablation: $variants_file: bad variant name '$name'" >&2; exit 2; }
  names+=("$name")
  keys[$name]=${rest%%#*}
done <"$variants_file"
[ ${#names[@]} -gt 0 ] || { echo "teacher_ablation: $variants_file lists no variant" >&2; exit 2; }

prepare() {  # NAME: its root, its shared data folder and its step schedule
  local name=$1 dir=$root/$1 data_hash steps=${ABLATION_STEPS:-3000}
  mkdir -p "$dir"
  data_hash=$(tr ' ' '\n' <<<"${keys[$name]}" | grep '^data\.' | sort | sha256sum | cut -c1-8)
  mkdir -p "$root/data-$data_hash"
  [ -e "$dir/data" ] || ln -s "../data-$data_hash" "$dir/data"
  [ -f "$dir/steps.env" ] ||
    printf 'TEACHER_STEPS=%d\nTEACHER_HOLD_STEPS=%d\nTEACHER_RAMP_STEPS=%d\n' "$steps" $((steps * 3 / 10)) \
      $((steps * 4 / 10)) >"$dir/steps.env"
}

repro() {  # NAME STAGE...: repro.sh in the variant's root with its keys (REPRO_* words as environment)
  local name=$1 word config_keys=() env=()
  shift
  for word in ${keys[$name]}; do
    if [[ $word =~ ^REPRO_[A-Z_]+= ]]; then env+=("$word"); else config_keys+=("$word"); fi
  done
  env "${env[@]}" REPRO_ROOT="$root/$name" REPRO_OVERRIDES="${config_keys[*]} ${REPRO_OVERRIDES:-}" \
    scripts/repro.sh "$@"
}

summarise() {  # every variant's prior_baseline.md of eval folder $1, one after another
  local dir=$1 name
  for name in "${names[@]}"; do
    [ -f "$root/$name/$dir/prior_baseline.md" ] || continue
    # shellcheck disable=SC2016  # the backticks are markdown
    printf '## %s (%s)\n\nkeys: `%s`\n\n' "$name" "$dir" "${keys[$name]}"
    cat "$root/$name/$dir/prior_baseline.md"
    echo
  done
}

for name in "${names[@]}"; do prepare "$name"; done
rc=0
while [ $# -gt 0 ]; do
  stage=$1
  case "$stage" in
    teacher | history | *,*)
      pids=()
      IFS=, read -ra chain <<<"$stage"
      for name in "${names[@]}"; do repro "$name" "${chain[@]}" & pids+=($!); done
      for pid in "${pids[@]}"; do wait "$pid" || rc=1; done ;;
    pack)
      out=${2:?pack DIR}
      shift
      mkdir -p "$out"
      for name in "${names[@]}"; do
        # the encoder's own checkpoints stay behind (its encoder.pt travels): a pack must stay < 16 MB
        tar -czf "$out/$name.tar.gz" -C "$root" --exclude='*.h5' --exclude=data --exclude="$name/encoder/checkpoints" \
          "$name" || rc=1
      done ;;
    *)
      for name in "${names[@]}"; do repro "$name" "$stage" || rc=1; done
      [[ $stage == eval* ]] && summarise "$stage" >"$root/summary-$stage.md" ;;
  esac
  shift
done
exit $rc
