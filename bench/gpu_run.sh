#!/usr/bin/env bash
# One GPU-node session in one command: build, run the test suite (the *_CUDA tests run
# there), then the benchmarks with the PyTorch-eager reference, everything logged to OUT.
#   bench/gpu_run.sh OUT [STEP...]   (default STEPs: build tests)
# STEP: build | tests | pack (the chimera binary as OUT/chimera.tar.gz, to reuse on the same
# node) | "bench:<case> [flags...]" (e.g. "bench:student-step --reference --repeats 5") |
# "repro:<stage>..." (scripts/repro.sh in REPRO_ROOT, default /tmp/chimera-repro; its runs are
# packed into OUT afterwards, and unpacked first from REPRO_STATE when that folder is given) |
# "untar:FILE" (a committed state tar, e.g. docs/results/2026-12-22-teacher-pose-final/teacher-state.tar.gz,
# extracted into REPRO_ROOT: a later repro step resumes from it) | "unpack:DIR" (the repro-*.tar that
# an earlier call's repro step packed, carried back in DIR, into REPRO_ROOT, whatever it holds) |
# "ablation:VARIANTS <stage>..." (scripts/teacher_ablation.sh in ABLATION_ROOT, default
# /tmp/chimera-ablation; each variant packed into OUT/NAME.tar.gz, the eval summaries copied to OUT).
# A bundle from scripts/offline_bundle.sh in .bundle is unpacked first (offline nodes).
# BUILD_DIR (default /tmp/chimera-gpu) is reused when it already holds a build; a prebuilt
# binary can be given as CHIMERA_BIN to skip the build; BUILD_TARGET (e.g. "chimera chimera_models_tests") builds only those targets. CTEST_ARGS (e.g. "-R _CUDA") is passed
# to ctest in the tests step. GPU_RUN_BUDGET_S (seconds, default none) starts no step once that
# much time has passed, so the packing below still runs inside a device call's limit.
# At the end the logs, traces and other text files of OUT go into OUT/logs.tar.gz (the device
# tool brings back at most 8 files); the bench JSONs and the packed tars stay beside it.
set -uo pipefail
cd "$(dirname "$0")/.." || exit 1
out=${1:?usage: bench/gpu_run.sh OUT [STEP...]}
shift
mkdir -p "$out"
steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(build tests)
build_dir=${BUILD_DIR:-/tmp/chimera-gpu}
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 NCCL_NVLS_ENABLE=0
# shellcheck disable=SC1091  # the bundle script is ours, sourced for its exports
[ -d .bundle ] && source scripts/offline_prefix.sh .bundle /tmp/chimera-prefix >/dev/null
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/device.txt"
summary=()
started=$(date +%s)
for step in "${steps[@]}"; do
  t0=$(date +%s)
  if [ "${GPU_RUN_BUDGET_S:-0}" -gt 0 ] && [ $((t0 - started)) -ge "${GPU_RUN_BUDGET_S}" ]; then
    summary+=("$(printf '%-28s skipped (GPU_RUN_BUDGET_S)' "$step")")
    continue
  fi
  case "$step" in
    build)
      # shellcheck disable=SC2086  # BUILD_TARGET: several target names, split on purpose
      cmake -S . -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=Release >"$out/configure.log" 2>&1 &&
        # nproc obeys OMP_NUM_THREADS: a caller's OMP_NUM_THREADS=2 made this a 2-job build (> 550 s
      # instead of 155 s on a 16-core H100 node)
      cmake --build "$build_dir" -j "$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc)" \
        ${BUILD_TARGET:+--target $BUILD_TARGET} >"$out/build.log" 2>&1
      rc=$?
      [ $rc -ne 0 ] && grep -m5 -A10 "error" "$out/build.log" "$out/configure.log" | head -60 ;;
    tests)
      # CTEST_ARGS (word-split on purpose) runs a subset, e.g. CTEST_ARGS="-R _CUDA".
      # shellcheck disable=SC2086
      timeout "${TESTS_TIMEOUT_S:-900}" ctest --test-dir "$build_dir" -j 8 --timeout 240 --output-on-failure \
        ${CTEST_ARGS:-} >"$out/ctest.log" 2>&1
      rc=$?
      grep -E "tests passed|\(Failed\)|\(Timeout\)|_CUDA" "$out/ctest.log" | tail -25 ;;
    pack)
      tar -czf "$out/chimera.tar.gz" -C "$build_dir" chimera
      rc=$? ;;
    bench:*)
      read -ra words <<<"${step#bench:}"
      name=${words[0]}
      k=2; base=$name
      while [ -e "$out/bench-$name.json" ]; do name=$base-$k; k=$((k + 1)); done  # a case run twice keeps both
      timeout "${BENCH_TIMEOUT_S:-240}" "${CHIMERA_BIN:-$build_dir/chimera}" bench "${words[@]}" --json \
        >"$out/bench-$name.json" 2>"$out/bench-$name.log"
      rc=$?
      tail -4 "$out/bench-$name.log" ;;
    repro:*)
      read -ra words <<<"${step#repro:}"
      export CHIMERA="${CHIMERA_BIN:-$build_dir/chimera}" REPRO_ROOT="${REPRO_ROOT:-/tmp/chimera-repro}"
      mkdir -p "$REPRO_ROOT"
      [ -n "${REPRO_STATE:-}" ] && [ ! -d "$REPRO_ROOT/teacher" ] && scripts/repro.sh unpack "$REPRO_STATE"
      scripts/repro.sh "${words[@]}"
      rc=$?
      scripts/repro.sh pack "$out" ;;
    unpack:*)
      REPRO_ROOT="${REPRO_ROOT:-/tmp/chimera-repro}" scripts/repro.sh unpack "${step#unpack:}"
      rc=$? ;;
    untar:*)
      mkdir -p "${REPRO_ROOT:-/tmp/chimera-repro}"
      tar -xf "${step#untar:}" -C "${REPRO_ROOT:-/tmp/chimera-repro}"
      rc=$? ;;
    ablation:*)
      read -ra words <<<"${step#ablation:}"
      export CHIMERA="${CHIMERA_BIN:-$build_dir/chimera}"
      ablation_root=${ABLATION_ROOT:-/tmp/chimera-ablation}
      scripts/teacher_ablation.sh "${words[0]}" "$ablation_root" "${words[@]:1}" >>"$out/ablation.log" 2>&1
      rc=$?
      scripts/teacher_ablation.sh "${words[0]}" "$ablation_root" pack "$out" >>"$out/ablation.log" 2>&1
      cp "$ablation_root"/summary-*.md "$out"/ 2>/dev/null
      grep -h "^## \|LBHT" "$ablation_root"/summary-*.md 2>/dev/null
      tail -4 "$out/ablation.log" ;;
    *) echo "gpu_run: unknown step $step"; rc=2 ;;
  esac
  summary+=("$(printf '%-28s rc=%-3s %5ss' "$step" "$rc" "$(( $(date +%s) - t0 ))")")
done
printf '%s\n' "${summary[@]}" | tee "$out/summary.txt"
# Everything but the bench JSONs (top level) and tars (the packed binary, repro's run tars: each its own file
# of < 16 MB) into one archive (profile traces compress ~10x; it must stay under the tool's 16 MB per file).
(cd "$out" && find . -type f ! -regex '\./[^/]*\.json' ! -name '*.tar' ! -name '*.tar.gz' -print0 |
  tar -czf logs.tar.gz --null -T - --remove-files && find . -mindepth 1 -type d -empty -delete)
