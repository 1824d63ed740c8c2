#!/usr/bin/env bash
# Unpacks a bundle made by scripts/offline_bundle.sh into a private prefix and exports
# the paths a Chimera build needs. Source it (it sets variables in your shell):
#   source scripts/offline_prefix.sh BUNDLE_DIR [PREFIX]    # default PREFIX: /tmp/chimera-prefix
# A package is unpacked only when the node has nothing built from the same source package
# (Ubuntu's libhdf5-dev 1.10.10 must not be paired with Debian's libhdf5 1.10.8 runtime,
# and renamed runtime packages such as libhdf5-103-1t64 count as present); the node's own
# libraries win, and nothing is installed into /.
bundle=${1:?usage: source scripts/offline_prefix.sh BUNDLE_DIR [PREFIX]}
prefix=${2:-/tmp/chimera-prefix}
mkdir -p "$prefix"
installed_sources=" $(dpkg-query -W -f='${db:Status-Abbrev} ${source:Package}\n' 2>/dev/null |
  awk '$1 == "ii" {print $2}' | sort -u | tr '\n' ' ') "
for deb in "$bundle"/*.deb; do
  pkg=$(dpkg-deb -f "$deb" Package)
  source_pkg=$(dpkg-deb -f "$deb" Source | cut -d' ' -f1)
  if [[ "$installed_sources" == *" ${source_pkg:-$pkg} "* ]]; then
    continue
  fi
  dpkg -x "$deb" "$prefix"
  echo "offline_prefix: unpacked $pkg"
done
arch_dir=$(gcc -print-multiarch 2>/dev/null || echo x86_64-linux-gnu)
export CMAKE_PREFIX_PATH="$prefix/usr${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
export LD_LIBRARY_PATH="$prefix/usr/lib/$arch_dir${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export CPATH="$prefix/usr/include${CPATH:+:$CPATH}"
export PATH="$prefix/usr/bin:$PATH"
