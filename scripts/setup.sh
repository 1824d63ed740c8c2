#!/usr/bin/env bash
# Sets up everything Chimera needs on a Debian/Ubuntu machine and builds it.
# Idempotent: installs only what is missing, reconfigures only when needed.
#   scripts/setup.sh            # packages + configure + build into build/
#   BUILD_DIR=out scripts/setup.sh
#   CHIMERA_CMAKE_ARGS="-DTorch_DIR=/opt/libtorch/share/cmake/Torch" scripts/setup.sh
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
TORCH_VERSION=2.11.0  # the GPU machine's LibTorch; one code path everywhere

APT_PACKAGES=(
  build-essential cmake ninja-build ccache pkg-config git
  libhdf5-dev libyaml-cpp-dev prometheus-cpp-dev libcivetweb-dev
  libopenmpi-dev openmpi-bin libgtest-dev libgmock-dev
  libspdlog-dev libfmt-dev libcli11-dev libssl-dev nlohmann-json3-dev
  prometheus prometheus-pushgateway shellcheck
  slurmctld slurmd slurm-client munge  # tests/python/test_slurm_*.py: a real one-node SLURM
)
PIP_PACKAGES=(h5py numpy matplotlib pytest pyyaml)

as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  as_root apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

pip_install() {
  python3 -m pip install -q "$@" 2>/dev/null || python3 -m pip install -q --break-system-packages "$@"
}
if ! python3 -c "import torch, sys; sys.exit(0 if torch.__version__.split('+')[0] == '$TORCH_VERSION' else 1)" 2>/dev/null; then
  if [ -z "${CHIMERA_CMAKE_ARGS:-}" ] || [[ "${CHIMERA_CMAKE_ARGS}" != *Torch_DIR* ]]; then
    echo "setup: installing torch==$TORCH_VERSION (LibTorch for the build)"
    pip_install "torch==$TORCH_VERSION"
  fi
fi
python3 -c "import h5py, numpy, matplotlib, pytest, yaml" 2>/dev/null || pip_install "${PIP_PACKAGES[@]}"

launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
# Relative paths in the cache key, so clones in other folders (CI) reuse the cache.
export CCACHE_BASEDIR="$PWD"
export CCACHE_SLOPPINESS=pch_defines,time_macros,include_file_mtime,include_file_ctime
if [ ! -f "$BUILD_DIR/build.ninja" ]; then
  # shellcheck disable=SC2086  # CHIMERA_CMAKE_ARGS is a list of flags on purpose
  cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release "${launcher[@]}" ${CHIMERA_CMAKE_ARGS:-}
fi
cmake --build "$BUILD_DIR" -j "$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc)"
echo "setup: built $BUILD_DIR/chimera"
