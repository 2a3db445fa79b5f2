#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, for the Slurm test (tests/slurm.rs) and for
# trying `cb experiment --slurm` by hand. Needs root and Debian's slurmctld, slurmd,
# slurm-client and munge packages (.ci/run installs them).
#
#   tests/slurm/cluster.sh start DIR   # writes DIR/slurm.conf, starts munged, slurmctld, slurmd
#   tests/slurm/cluster.sh stop DIR
#
# Clients then need SLURM_CONF=DIR/slurm.conf. Everything the daemons write stays in DIR.
set -euo pipefail
cmd=${1:?start|stop}
dir=$(realpath -m "${2:?DIR}")
host=$(hostname -s)
case "$cmd" in
start)
  mkdir -p "$dir/state" "$dir/spool" "$dir/munge"
  cpus=$(nproc)
  mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 512 ))
  cat > "$dir/slurm.conf" <<CONF
ClusterName=cb-test
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
SlurmctldPort=16817
SlurmdPort=16818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
MinJobAge=600
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
  # munged: its own socket and pid file in DIR, the package's key.
  munged --force --socket="$dir/munge/munge.socket.2" --pid-file="$dir/munge/munged.pid" \
    --log-file="$dir/munge/munged.log" --seed-file="$dir/munge/munged.seed"
  # Slurm's plugins find munge's socket through the default path: link it there.
  mkdir -p /run/munge
  ln -sf "$dir/munge/munge.socket.2" /run/munge/munge.socket.2
  SLURM_CONF="$dir/slurm.conf" slurmctld -f "$dir/slurm.conf"
  SLURM_CONF="$dir/slurm.conf" slurmd -f "$dir/slurm.conf"
  for _ in $(seq 1 60); do
    if SLURM_CONF="$dir/slurm.conf" sinfo -h -o '%t' 2>/dev/null | grep -qx 'idle'; then
      echo "slurm up: $host, $cpus CPUs, SLURM_CONF=$dir/slurm.conf"
      exit 0
    fi
    sleep 0.5
  done
  echo "slurm did not come up; logs in $dir" >&2
  tail -n 20 "$dir/slurmctld.log" "$dir/slurmd.log" >&2 || true
  exit 1
  ;;
stop)
  # slurmctld and every slurmd of the cluster; then the daemons of DIR, whatever is left.
  SLURM_CONF="$dir/slurm.conf" scontrol shutdown 2>/dev/null || true
  sleep 1
  pkill -f "slurmd -f $dir/slurm.conf" 2>/dev/null || true
  pkill -f "slurmctld -f $dir/slurm.conf" 2>/dev/null || true
  pkill -f "munged --force --socket=$dir/munge/" 2>/dev/null || true
  ;;
*)
  echo "usage: $0 start|stop DIR" >&2
  exit 2
  ;;
esac
