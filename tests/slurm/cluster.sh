#!/usr/bin/env bash
# A throw-away one-node SLURM on loopback, for the tests and for trying the sbatch scripts by hand:
#
#   tests/slurm/cluster.sh up DIR      # munged + slurmctld + slurmd, all state under DIR
#   source DIR/env                     # SLURM_CONF=DIR/slurm.conf for sbatch/squeue/scontrol
#   tests/slurm/cluster.sh down DIR    # cancels every job of this cluster, stops the daemons
#
# Needs root (SlurmUser=root) and Debian's slurmctld, slurmd, slurm-client and munge packages
# (scripts/setup.sh installs them). Nothing outside DIR is touched: the munge key and socket,
# the state, spool and log directories and the pid files all live in DIR, and the daemons
# listen on CHIMERA_SLURMCTLD_PORT / CHIMERA_SLURMD_PORT (defaults 16817 / 16818), so two
# clusters (two test files run in parallel by ctest) can run side by side on different ports.
# No slurmdbd, no cgroups (proctrack/linuxproc, task/none): they need systemd / a writable
# cgroup tree, which containers often lack. `up` waits until `sinfo` shows the node idle;
# on failure it prints the daemon logs and exits 1.
#
# Several nodes (tests/python/test_multinode.py, network namespaces as hosts):
#   CHIMERA_SLURM_NODES="a=10.0.0.1 b=10.0.0.2"   NAME=ADDR per node (default localhost=127.0.0.1);
#                      the first one also runs slurmctld (SlurmctldHost, NodeAddr = ADDR)
#   CHIMERA_SLURM_ENTER=PROG   runs a command on a node as `PROG NODE 'COMMAND'` (ssh-like: the
#                      command is one shell string), e.g. tests/multinode/enter_host.sh; the
#                      daemons start through it and the client commands here (sinfo, scancel)
#                      run on the first node. One munged (its socket is a file) serves every node.
set -euo pipefail

cmd=${1:?usage: cluster.sh up|down DIR}
dir=${2:?usage: cluster.sh up|down DIR}
mkdir -p "$dir"
dir=$(cd "$dir" && pwd)
export SLURM_CONF=$dir/slurm.conf
read -r -a nodes <<<"${CHIMERA_SLURM_NODES:-localhost=127.0.0.1}"
head_node=${nodes[0]%%=*}

# on_node NODE CMD...: CMD on that node (here, without CHIMERA_SLURM_ENTER). A daemon started as
# `on_node NODE exec DAEMON ...` keeps the pid of this call (the agent exec's all the way).
on_node() {
  local node=$1
  shift
  if [ -n "${CHIMERA_SLURM_ENTER:-}" ]; then
    "$CHIMERA_SLURM_ENTER" "$node" "$(printf '%q ' "$@")"
  else
    [ "$1" = exec ] && shift
    "$@"
  fi
}
client() { on_node "$head_node" "$@"; }

logs() {
  local f
  for f in "$dir"/log/*; do
    [ -f "$f" ] || continue
    echo "---- $f (last 30 lines)"
    tail -n 30 "$f"
  done
}

stop_pid_file() {  # stop_pid_file FILE: TERM, then KILL after 5 s; only the pid we recorded
  local f=$1 pid i
  [ -f "$f" ] || return 0
  pid=$(cat "$f")
  if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then
    kill "$pid" 2>/dev/null || true
    for ((i = 0; i < 50; i++)); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$pid" 2>/dev/null || true
  fi
  rm -f "$f"
}

down() {
  if [ -f "$dir/slurmctld.pid" ] && kill -0 "$(cat "$dir/slurmctld.pid")" 2>/dev/null; then
    # Cancel this cluster's jobs first: their slurmstepd processes outlive slurmd otherwise.
    client scancel --full --quiet --user="$(id -un)" 2>/dev/null || true
    local i
    for ((i = 0; i < 50; i++)); do
      [ -z "$(client squeue -h -o %i 2>/dev/null || true)" ] && break
      sleep 0.2
    done
  fi
  local f
  for f in "$dir"/slurmd-*.pid; do stop_pid_file "$f"; done
  stop_pid_file "$dir/slurmctld.pid"
  stop_pid_file "$dir/munged.pid"
}

up() {
  local b
  for b in munged slurmctld slurmd sbatch scontrol sinfo; do
    command -v "$b" >/dev/null || { echo "cluster.sh: $b not found (run scripts/setup.sh)" >&2; exit 1; }
  done
  [ "$(id -u)" -eq 0 ] || { echo "cluster.sh: needs root (SlurmUser=root)" >&2; exit 1; }
  local ctld_port=${CHIMERA_SLURMCTLD_PORT:-16817} slurmd_port=${CHIMERA_SLURMD_PORT:-16818}
  local cpus
  cpus=$(nproc)
  [ "$cpus" -lt 2 ] && cpus=2  # 2-task jobs must fit; config_overrides below makes slurmd accept it
  mkdir -p "$dir/munge" "$dir/munge/key" "$dir/state" "$dir/spool" "$dir/log" "$dir/tmp"
  # munged insists on a private key directory and a reachable socket directory.
  chmod 755 "$dir" "$dir/munge"
  chmod 700 "$dir/munge/key"
  if [ ! -f "$dir/munge/key/munge.key" ]; then
    dd if=/dev/urandom of="$dir/munge/key/munge.key" bs=1024 count=1 status=none
    chmod 400 "$dir/munge/key/munge.key"
  fi
  # --force: munged refuses some sandbox setups (root-owned /tmp paths, group-writable parents).
  munged --force --key-file="$dir/munge/key/munge.key" --socket="$dir/munge/socket" \
    --pid-file="$dir/munged.pid" --seed-file="$dir/munge/seed" --log-file="$dir/log/munged.log" \
    </dev/null >>"$dir/log/munged.out" 2>&1

  # Job ids name per-step files outside the spool (PMIx's /tmp/spmix_appdir_<uid>_<job>.<step>):
  # two clusters side by side must not hand out the same ids, and PMIx's directory goes in DIR.
  local first_job_id=$(( (RANDOM * 32768 + RANDOM) % 900000 + 1000 ))
  # PMIx's client directory goes under TmpFS, one per node (%n): nodes that share this file
  # system would otherwise collide on spmix_appdir_<uid>_<job>.<step> ("File exists").
  : >"$dir/mpi.conf"
  local node_lines="" names="" n
  for n in "${nodes[@]}"; do
    node_lines+="NodeName=${n%%=*} NodeAddr=${n#*=} CPUs=$cpus State=UNKNOWN"$'\n'
    names+=${names:+,}${n%%=*}
  done
  cat >"$SLURM_CONF" <<EOF
# Generated by tests/slurm/cluster.sh: ${#nodes[@]} node(s) (${names}), everything under $dir.
ClusterName=chimera-test
SlurmctldHost=${head_node}(${nodes[0]#*=})
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$dir/munge/socket
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool/%n
TmpFS=$dir/tmp/%n
FirstJobId=$first_job_id
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd-%n.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd-%n.log
SlurmctldDebug=info
SlurmdDebug=info
SlurmdParameters=config_overrides
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MailProg=/bin/true
ReturnToService=2
SchedulerType=sched/backfill
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
MinJobAge=600
JobRequeue=1
${node_lines}PartitionName=debug Nodes=${names} Default=YES MaxTime=INFINITE State=UP
EOF

  # -D: stay in the foreground (so the pid we record is the daemon); -i: ignore old state.
  on_node "$head_node" exec slurmctld -D -i </dev/null >>"$dir/log/slurmctld.out" 2>&1 &
  echo $! >"$dir/slurmctld.pid"
  for n in "${nodes[@]}"; do
    n=${n%%=*}
    mkdir -p "$dir/spool/$n" "$dir/tmp/$n"
    on_node "$n" exec slurmd -D -N "$n" </dev/null >>"$dir/log/slurmd-$n.out" 2>&1 &
    echo $! >"$dir/slurmd-$n.pid"
  done

  local i state=""
  for ((i = 0; i < 150; i++)); do
    # The nodes' distinct states, e.g. "idle" once every node is idle.
    state=$(client sinfo -h -N -o %t 2>/dev/null | sort -u | paste -sd' ' - || true)
    case $state in
      idle) break ;;
      *down*|*drain*|*drng*) client scontrol update nodename="$names" state=resume >/dev/null 2>&1 || true ;;
    esac
    sleep 0.2
  done
  if [ "$state" != idle ]; then
    echo "cluster.sh: nodes ${names} not all idle after 30 s (sinfo states '${state:-none}')" >&2
    logs >&2
    down
    exit 1
  fi
  echo "export SLURM_CONF=$SLURM_CONF" >"$dir/env"
  echo "cluster.sh: SLURM up on ${names} (slurmctld :$ctld_port, slurmd :$slurmd_port); source $dir/env"
}

case $cmd in
  up) up ;;
  down) down ;;
  logs) logs ;;
  *) echo "usage: cluster.sh up|down|logs DIR" >&2; exit 2 ;;
esac
