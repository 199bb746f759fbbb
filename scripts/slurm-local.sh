#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for trying `fat batch submit` and for its integration
# test (tests/batch.rs). Debian's packages (slurmctld, slurmd, slurm-client, munge), configured for
# this host (its name from `hostname -s`, its CPUs and memory from `slurmd -C`), run as root with the
# daemons started directly (no systemd: this works in a container).
#
#   scripts/slurm-local.sh install   # apt-get install the packages when they are missing (root)
#   scripts/slurm-local.sh start     # install, configure, start munged, slurmctld, slurmd; wait until idle
#   scripts/slurm-local.sh status    # sinfo
#   scripts/slurm-local.sh stop      # stop the three daemons
#
# It writes /etc/slurm/slurm.conf (only when it is absent or was written by this script), keeps its
# state under /var/spool/slurmctld and /var/spool/slurmd, and logs to /var/log/slurm/.
set -euo pipefail

PACKAGES="slurmctld slurmd slurm-client munge"
CONF=/etc/slurm/slurm.conf
MARK="# written by fat's scripts/slurm-local.sh"

log() { echo "slurm-local: $*" >&2; }

install() {
  local missing=""
  for p in $PACKAGES; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
  done
  if [ -n "$missing" ]; then
    log "installing:$missing"
    local sudo=""
    [ "$(id -u)" != 0 ] && sudo=sudo
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends $missing >/dev/null
  fi
}

configure() {
  if [ -f "$CONF" ] && ! grep -qF "$MARK" "$CONF"; then
    log "$CONF exists and was not written by this script: using it as it is"
    return
  fi
  local host node
  host=$(hostname -s)
  # The node as slurmd detects it (CPUs, sockets, cores, threads), with a modest RealMemory so that
  # the node is never drained for having less memory than configured.
  node=$(slurmd -C | head -n 1 | sed -E 's/RealMemory=[0-9]+/RealMemory=1024/')
  mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm
  cat >"$CONF" <<EOF
$MARK
ClusterName=fat-local
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
MpiDefault=none
ReturnToService=2
MaxArraySize=100001
SlurmctldTimeout=30
SlurmdTimeout=30
KillWait=10
$node State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
  log "wrote $CONF for node $host"
}

running() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

start_munge() {
  if munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
    return
  fi
  mkdir -p /run/munge /var/log/munge /var/lib/munge
  chown munge:munge /run/munge /var/log/munge /var/lib/munge
  chmod 0755 /run/munge
  if [ ! -s /etc/munge/munge.key ]; then
    dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
  fi
  chown munge:munge /etc/munge/munge.key
  chmod 0400 /etc/munge/munge.key
  runuser -u munge -- /usr/sbin/munged
  for _ in $(seq 50); do
    munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1 && return
    sleep 0.1
  done
  log "munged did not start"
  exit 1
}

start() {
  install
  configure
  start_munge
  running /run/slurmctld.pid || slurmctld
  running /run/slurmd.pid || slurmd
  local state=""
  for _ in $(seq 60); do
    state=$(sinfo -h -o %T 2>/dev/null | head -n 1 || true)
    case "$state" in
      idle|mixed|allocated) log "node $(hostname -s) is $state"; return ;;
      down*|drain*) scontrol update nodename="$(hostname -s)" state=resume >/dev/null 2>&1 || true ;;
    esac
    sleep 1
  done
  log "the node did not become idle (state: '${state:-none}'); see /var/log/slurm/"
  exit 1
}

stop() {
  for pidfile in /run/slurmd.pid /run/slurmctld.pid; do
    if running "$pidfile"; then
      kill "$(cat "$pidfile")"
    fi
  done
  if [ -f /run/munge/munged.pid ] && kill -0 "$(cat /run/munge/munged.pid)" 2>/dev/null; then
    kill "$(cat /run/munge/munged.pid)"
  fi
  log "stopped"
}

case "${1:-}" in
  install) install ;;
  start) start ;;
  stop) stop ;;
  status) sinfo ;;
  *) echo "usage: $0 install|start|status|stop" >&2; exit 2 ;;
esac
