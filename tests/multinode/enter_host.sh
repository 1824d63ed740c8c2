#!/usr/bin/env bash
# Stands in for ssh between the network-namespace "hosts" of tests/python/netns_hosts.py:
#
#   enter_host.sh HOST COMMAND...        # as `ssh HOST COMMAND...`: the words are joined and run by sh
#
# mpirun uses it as its remote-start agent (OMPI_MCA_plm_rsh_agent), the tests and
# tests/slurm/cluster.sh to start daemons and clients on a host. HOST is looked up in
# CHIMERA_NETNS_MAP (a file of "HOST NETNS" lines). The command runs in
#   - that network namespace (only its loopback and its link to the other hosts),
#   - a UTS namespace whose host name is HOST (so `hostname` and the logs say where it runs),
#   - a mount namespace where /etc/netns/NETNS/hosts is bind-mounted over /etc/hosts (the host
#     names of every namespace host resolve); nothing else changes: the files are shared, /sys
#     stays the machine's (slurmd needs its /sys/fs/cgroup, which `ip netns exec` would hide).
# Every step exec's, so the pid of this script becomes the command's (daemons are stopped by it).
set -euo pipefail
host=${1:?usage: enter_host.sh HOST COMMAND...}
shift
map=${CHIMERA_NETNS_MAP:?enter_host.sh: CHIMERA_NETNS_MAP (the host -> netns file) is not set}
netns=$(awk -v h="$host" '$1 == h { print $2; exit }' "$map")
[ -n "$netns" ] || { echo "enter_host.sh: no host '$host' in $map" >&2; exit 255; }
# ssh semantics: the remote shell runs the arguments joined by spaces.
exec nsenter --net="/run/netns/$netns" unshare --uts --mount --propagation private -- /bin/sh -c \
  'mount --bind "$1" /etc/hosts && hostname "$0" && exec /bin/sh -c "$2"' \
  "$host" "/etc/netns/$netns/hosts" "$*"
