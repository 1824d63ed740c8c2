#!/usr/bin/env bash
# Runs the whole test suite (GoogleTest units, multi-rank tests under mpirun,
# Python/h5py and CLI end-to-end tests) against the build in build/.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
ctest --test-dir "$BUILD_DIR" --output-on-failure -j "$(nproc)" "$@"
