#!/usr/bin/env bash
# Downloads, on a machine with network, the Debian/Ubuntu packages a Chimera build needs
# beyond a CUDA + PyTorch image, so an offline GPU node can build without apt:
#   scripts/offline_bundle.sh [DIR]          # default DIR: .bundle (ignored by git)
# then, on the offline node, from the repository root:
#   source scripts/offline_prefix.sh DIR [PREFIX]
# which unpacks (dpkg -x, no root changes to /) every package the node lacks into PREFIX
# and exports CMAKE_PREFIX_PATH / LD_LIBRARY_PATH for the build.
# The list is the build's libraries (HDF5 C++, yaml-cpp, prometheus-cpp + civetweb,
# GoogleTest, spdlog/fmt, CLI11, nlohmann-json, OpenSSL, curl/zlib headers for
# prometheus-cpp's CMake package). OpenMPI is not bundled: a GPU node's MPI must match
# its interconnect, so use the node's own.
set -euo pipefail
cd "$(dirname "$0")/.."
DIR=${1:-.bundle}
PACKAGES=(
  prometheus-cpp-dev libprometheus-cpp-core1.0 libprometheus-cpp-pull1.0 libprometheus-cpp-push1.0
  civetweb libcivetweb1 libcivetweb-dev
  nlohmann-json3-dev libyaml-cpp-dev libyaml-cpp0.7
  libhdf5-dev libhdf5-103-1 libhdf5-cpp-103-1 libhdf5-hl-100 libhdf5-hl-cpp-100 libsz2 libaec0 libaec-dev
  libgtest-dev libgmock-dev libspdlog-dev libspdlog1.10 libfmt-dev libfmt9 libcli11-dev
  libssl-dev libcurl4-openssl-dev zlib1g-dev
)
mkdir -p "$DIR"
(cd "$DIR" && apt-get download "${PACKAGES[@]}")
echo "offline_bundle: $(find "$DIR" -name '*.deb' | wc -l) packages, $(du -sh "$DIR" | cut -f1) in $DIR"
