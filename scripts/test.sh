#!/usr/bin/env bash
# Runs the whole test suite (GoogleTest units, multi-rank tests under mpirun,
# Python/h5py and CLI end-to-end tests) against the build in build/.
# Tests that need an external tool (prometheus, promtool) skip without it, saying why;
# CHIMERA_REQUIRE_TOOLS=1 (the default when CI=true, and .ci/run sets it) makes that a failure.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
if [ "${CI:-}" = "true" ]; then export CHIMERA_REQUIRE_TOOLS=${CHIMERA_REQUIRE_TOOLS:-1}; fi
ctest --test-dir "$BUILD_DIR" --output-on-failure -j "$(nproc)" "$@"
