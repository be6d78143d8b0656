#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for the test suite and for trying hydra/launcher=slurm.
#
#   scripts/local_slurm.sh up      # install (as root, when missing), configure, start, wait until idle
#   eval "$(scripts/local_slurm.sh env)"   # SLURM_CONF for sbatch, squeue, ... and the launcher
#   scripts/local_slurm.sh down    # stop the daemons by their own pids
#
# Everything lives in one scratch directory ($LOCAL_SLURM_DIR, default /tmp/absmask-slurm): the
# config, state, spool, logs, pid files and munge's socket. Debian's slurmctld, slurmd, munge and
# slurm-client packages (Slurm 22.05); the daemons run as root with process tracking by
# /proc (no cgroups), one node with this machine's cores and most of its memory, no accounting.
# Every wait has a fixed timeout; when something fails the daemons' logs are printed.
set -euo pipefail

DIR="${LOCAL_SLURM_DIR:-/tmp/absmask-slurm}"
CONF="$DIR/slurm.conf"
TIMEOUT="${LOCAL_SLURM_TIMEOUT:-60}"

logs() {
  for f in "$DIR"/log/*.log; do
    [ -f "$f" ] && { echo "----- $f (last 40 lines)" >&2; tail -n 40 "$f" >&2; }
  done
}

fail() {
  echo "local_slurm: $*" >&2
  logs
  exit 1
}

install() {
  local missing=()
  for cmd in slurmctld slurmd munged sbatch; do
    command -v "$cmd" >/dev/null 2>&1 || missing+=("$cmd")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  if [ "$(id -u)" != 0 ]; then
    echo "local_slurm: missing ${missing[*]}; as root, apt-get install slurmctld slurmd munge slurm-client" >&2
    exit 1
  fi
  echo "local_slurm: installing slurmctld slurmd munge slurm-client" >&2
  DEBIAN_FRONTEND=noninteractive apt-get update -q >/dev/null
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurmctld slurmd munge slurm-client >/dev/null
}

write_conf() {
  local host cpus mem_mb
  host="$(hostname -s)"
  cpus="$(nproc)"
  mem_mb=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 * 9 / 10 ))
  mkdir -p "$DIR"/{state,spool,log,run}
  cat > "$CONF" <<EOF
ClusterName=absmask
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$DIR/run/munge.socket
CredType=cred/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/run/slurmctld.pid
SlurmdPidFile=$DIR/run/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
SchedulerType=sched/backfill
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
JobAcctGatherType=jobacct_gather/none
MpiDefault=none
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
MinJobAge=600
KillWait=30
NodeName=$host CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
EOF
}

wait_for() {  # wait_for <description> <command...>
  local what="$1"; shift
  local deadline=$(( SECONDS + TIMEOUT ))
  until "$@" >/dev/null 2>&1; do
    [ $SECONDS -ge $deadline ] && fail "timed out after ${TIMEOUT}s waiting for $what"
    sleep 0.5
  done
}

running() { [ -f "$1" ] && kill -0 "$(cat "$1" 2>/dev/null)" 2>/dev/null; }

node_idle() { sinfo -h -o %T 2>/dev/null | grep -qx idle; }

up() {
  install
  if running "$DIR/run/slurmctld.pid"; then
    echo "local_slurm: already up ($CONF)" >&2
    return 0
  fi
  write_conf
  export SLURM_CONF="$CONF"
  munged --force -S "$DIR/run/munge.socket" --key-file /etc/munge/munge.key \
    --pid-file "$DIR/run/munged.pid" --log-file "$DIR/log/munged.log" --seed-file "$DIR/run/munge.seed" \
    || fail "munged did not start"
  wait_for "munged's socket" test -S "$DIR/run/munge.socket"
  slurmctld -f "$CONF" || fail "slurmctld did not start"
  wait_for "slurmctld" scontrol ping
  slurmd -f "$CONF" || fail "slurmd did not start"
  wait_for "the node to be idle" node_idle
  echo "local_slurm: up ($CONF); eval \"\$($0 env)\" to use it" >&2
}

down() {
  for daemon in slurmd slurmctld munged; do
    local pidfile="$DIR/run/$daemon.pid"
    if running "$pidfile"; then
      kill "$(cat "$pidfile")" 2>/dev/null || true
      local deadline=$(( SECONDS + TIMEOUT ))
      while running "$pidfile"; do
        [ $SECONDS -ge $deadline ] && { kill -9 "$(cat "$pidfile")" 2>/dev/null || true; break; }
        sleep 0.2
      done
    fi
    rm -f "$pidfile"
  done
  echo "local_slurm: down" >&2
}

case "${1:-}" in
  up) up ;;
  down) down ;;
  env) echo "export SLURM_CONF=$CONF" ;;
  logs) logs ;;
  *) echo "usage: $0 up|down|env|logs" >&2; exit 2 ;;
esac
