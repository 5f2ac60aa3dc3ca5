#!/usr/bin/env bash
# A private single-node SLURM cluster for the tests (Debian's slurm-wlm and munge): munged,
# slurmctld and slurmd on this machine, every file in DIR, its own ports, nothing in /etc touched.
#
#   cluster.sh start DIR   starts it and waits until the node is idle; prints SLURM_CONF=DIR/slurm.conf
#   cluster.sh stop DIR    stops the three daemons (DIR is left for the caller to remove)
#
# Clients find it through SLURM_CONF=DIR/slurm.conf. Run as root (the daemons' user is root).
set -euo pipefail
action=${1:-} dir=${2:-}
[[ -n "$dir" && ( "$action" == start || "$action" == stop ) ]] || { echo "usage: cluster.sh start|stop DIR" >&2; exit 2; }
dir=$(cd "$dir" && pwd)

stop() {
  for pidfile in slurmd.pid slurmctld.pid munged.pid; do
    if [[ -f "$dir/$pidfile" ]]; then
      kill "$(cat "$dir/$pidfile")" 2>/dev/null || true
    fi
  done
  for pidfile in slurmd.pid slurmctld.pid munged.pid; do
    for _ in $(seq 50); do
      [[ -f "$dir/$pidfile" ]] && kill -0 "$(cat "$dir/$pidfile")" 2>/dev/null || break
      sleep 0.1
    done
    rm -f "$dir/$pidfile"
  done
}

if [[ "$action" == stop ]]; then
  stop
  exit 0
fi

for tool in munged slurmctld slurmd sinfo sbatch; do
  command -v "$tool" >/dev/null || { echo "cluster.sh: $tool not found (apt-get install slurm-wlm munge)" >&2; exit 1; }
done
chmod 700 "$dir"
mkdir -p "$dir/state" "$dir/spool" "$dir/log"
head -c 1024 /dev/urandom > "$dir/munge.key"
chmod 600 "$dir/munge.key"
munged --force --key-file="$dir/munge.key" --socket="$dir/munge.socket" --pid-file="$dir/munged.pid" \
  --log-file="$dir/log/munged.log" --seed-file="$dir/munged.seed"

host=$(hostname)
# Ports from the directory's name, so that two clusters on one machine do not meet.
port=$((20000 + $(printf '%s' "$dir" | cksum | cut -d' ' -f1) % 20000))
cat > "$dir/slurm.conf" <<EOF
ClusterName=printvol-test
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$dir/munge.socket
CredType=cred/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/builtin
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
SlurmctldPort=$port
SlurmdPort=$((port + 1))
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
NodeName=$host CPUs=$(nproc) RealMemory=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 512 )) State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$dir/slurm.conf"
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 100); do
  if [[ "$(sinfo -h -o %t 2>/dev/null)" == idle ]]; then
    echo "SLURM_CONF=$SLURM_CONF"
    exit 0
  fi
  sleep 0.2
done
echo "cluster.sh: the node did not come up within 20 s; logs in $dir/log" >&2
sinfo >&2 || true
tail -n 20 "$dir/log/slurmctld.log" "$dir/log/slurmd.log" >&2 || true
stop
exit 1
