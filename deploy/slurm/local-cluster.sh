#!/usr/bin/env bash
# A one-node Slurm on this machine, for tests: `start` installs munge and slurm-wlm from
# Debian's packages when missing, writes a localhost configuration under $GSIS_SLURM_DIR
# (default /tmp/gsis-slurm), starts munged (unless one runs already), slurmctld and slurmd,
# and waits until the node is idle; `stop` ends exactly the daemons that `start` started
# (their PIDs are in $GSIS_SLURM_DIR/pids). Use the cluster with
#   export SLURM_CONF=$GSIS_SLURM_DIR/slurm.conf
# (`start` prints it). It never touches /etc/slurm; it creates /etc/munge/munge.key only if
# there is none (munged needs it there).
set -euo pipefail

DIR="${GSIS_SLURM_DIR:-/tmp/gsis-slurm}"
CONF="$DIR/slurm.conf"
PIDS="$DIR/pids"

need_root() {
  if [ "$(id -u)" -ne 0 ]; then
    echo "local-cluster.sh: $1 needs root (daemons run as root here)" >&2
    exit 2
  fi
}

install_if_missing() {
  if command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v munged >/dev/null \
    && command -v sbatch >/dev/null; then
    return
  fi
  need_root "installing slurm-wlm and munge"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq slurm-wlm munge >/dev/null
}

write_conf() {
  local cpus mem
  cpus="$(nproc)"
  mem="$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)"
  mkdir -p "$DIR/spool" "$DIR/state" "$DIR/log"
  cat >"$CONF" <<CONF
# Written by deploy/slurm/local-cluster.sh: one node, this machine, for tests.
ClusterName=gsis-local
SlurmctldHost=localhost(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort=${GSIS_SLURMCTLD_PORT:-6817}
SlurmdPort=${GSIS_SLURMD_PORT:-6818}
AuthType=auth/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
InactiveLimit=0
KillWait=5
MinJobAge=300
SlurmctldTimeout=30
SlurmdTimeout=30
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
}

start() {
  install_if_missing
  need_root "start"
  mkdir -p "$DIR"
  if [ -s "$PIDS" ]; then
    # A record of daemons that no longer run (the machine was restarted, the session that
    # started them ended) is stale: start afresh. Live ones are left alone.
    while read -r name pid; do
      if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null && [ "$(cat /proc/"$pid"/comm 2>/dev/null)" = "$name" ]; then
        echo "local-cluster.sh: already started ($name $pid, $PIDS); run stop first" >&2
        exit 1
      fi
    done <"$PIDS"
    : >"$PIDS"
  fi
  write_conf
  : >"$PIDS"
  if [ ! -s /etc/munge/munge.key ]; then
    mkdir -p /etc/munge
    if command -v mungekey >/dev/null; then mungekey --create --keyfile=/etc/munge/munge.key; else
      dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none; fi
    chown munge:munge /etc/munge/munge.key 2>/dev/null || true
    chmod 400 /etc/munge/munge.key
  fi
  if ! munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
    mkdir -p /run/munge /var/log/munge /var/lib/munge
    chown munge:munge /run/munge /var/log/munge /var/lib/munge 2>/dev/null || true
    if id munge >/dev/null 2>&1; then
      runuser -u munge -- /usr/sbin/munged --force
    else
      /usr/sbin/munged --force
    fi
    sleep 0.5
    echo "munged $(cat /run/munge/munged.pid)" >>"$PIDS"
  fi
  SLURM_CONF="$CONF" /usr/sbin/slurmctld -f "$CONF"
  SLURM_CONF="$CONF" /usr/sbin/slurmd -f "$CONF" -N localhost
  for _ in $(seq 1 100); do
    [ -s "$DIR/slurmctld.pid" ] && [ -s "$DIR/slurmd.pid" ] && break
    sleep 0.1
  done
  echo "slurmctld $(cat "$DIR/slurmctld.pid")" >>"$PIDS"
  echo "slurmd $(cat "$DIR/slurmd.pid")" >>"$PIDS"
  for _ in $(seq 1 150); do
    if SLURM_CONF="$CONF" sinfo -h -o '%T' 2>/dev/null | grep -qx 'idle'; then
      echo "export SLURM_CONF=$CONF"
      return 0
    fi
    SLURM_CONF="$CONF" scontrol update nodename=localhost state=resume >/dev/null 2>&1 || true
    sleep 0.2
  done
  echo "local-cluster.sh: the node did not become idle; logs in $DIR/log" >&2
  stop || true
  exit 1
}

stop() {
  [ -s "$PIDS" ] || { echo "local-cluster.sh: nothing started ($PIDS is empty)"; return 0; }
  # slurmd before slurmctld before munged: the reverse of their start.
  tac "$PIDS" | while read -r name pid; do
    if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null && [ "$(cat /proc/"$pid"/comm 2>/dev/null)" = "$name" ]; then
      kill "$pid"
      for _ in $(seq 1 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    fi
  done
  : >"$PIDS"
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  *) echo "usage: $0 start|stop   (GSIS_SLURM_DIR, default /tmp/gsis-slurm)" >&2; exit 2 ;;
esac
