#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for the test suite and for trying hydra/launcher=slurm.
#
#   scripts/local_slurm.sh install # only install the packages (as root, when missing)
#   scripts/local_slurm.sh up      # install (as root, when missing), configure, start, wait until idle
#   eval "$(scripts/local_slurm.sh env)"   # SLURM_CONF for sbatch, squeue, ... and the launcher
#   scripts/local_slurm.sh down    # stop the daemons by their own pids
#
# Everything lives in one scratch directory ($LOCAL_SLURM_DIR, default /tmp/absmask-slurm): the
# config, state, spool, logs, pid files, munge's socket and the accounting database. Debian's
# slurmctld, slurmd, slurmdbd, munge, slurm-client and mariadb-server packages (Slurm 22.05); the
# daemons run as root with process tracking by /proc (no cgroups), one node with this machine's
# cores and most of its memory, each daemon on a free port. Accounting (slurmdbd on
# a MariaDB server of its own) is on, as on a real cluster: `sacct` answers, so submitit sees a
# cancelled job end instead of polling a state it cannot read. A requeued job starts again about
# 12 s later (AuthInfo cred_expire=10 and a scheduling pass every 5 s; Slurm's defaults, 120 s and
# 60 s, make it about 2 min). Every wait has a fixed timeout; when something fails the daemons'
# logs are printed.
set -euo pipefail

DIR="${LOCAL_SLURM_DIR:-/tmp/absmask-slurm}"
CONF="$DIR/slurm.conf"
TIMEOUT="${LOCAL_SLURM_TIMEOUT:-60}"
PACKAGES="slurmctld slurmd slurmdbd munge slurm-client mariadb-server"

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
  for cmd in slurmctld slurmd slurmdbd munged sbatch mariadbd mariadb-install-db; do
    command -v "$cmd" >/dev/null 2>&1 || missing+=("$cmd")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  if [ "$(id -u)" != 0 ]; then
    echo "local_slurm: missing ${missing[*]}; as root, apt-get install $PACKAGES" >&2
    exit 1
  fi
  echo "local_slurm: installing $PACKAGES" >&2
  DEBIAN_FRONTEND=noninteractive apt-get update -q >/dev/null
  # shellcheck disable=SC2086
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q $PACKAGES >/dev/null
}

write_conf() {
  local host cpus mem_mb db_port dbd_port ctld_port slurmd_port
  host="$(hostname -s)"
  db_port="$(free_port)"
  dbd_port="$(free_port)"
  ctld_port="$(free_port)"
  slurmd_port="$(free_port)"
  cpus="$(nproc)"
  mem_mb=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 * 9 / 10 ))
  mkdir -p "$DIR"/{state,spool,log,run}
  cat > "$CONF" <<EOF
ClusterName=absmask
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
AuthType=auth/munge
AuthInfo=socket=$DIR/run/munge.socket,cred_expire=10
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
SchedulerParameters=sched_interval=5,bf_interval=5
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=$host
AccountingStoragePort=$dbd_port
AccountingStoragePass=$DIR/run/munge.socket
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
  cat > "$DIR/slurmdbd.conf" <<EOF
AuthType=auth/munge
AuthInfo=socket=$DIR/run/munge.socket
DbdHost=$host
DbdPort=$dbd_port
SlurmUser=root
LogFile=$DIR/log/slurmdbd.log
PidFile=$DIR/run/slurmdbd.pid
StorageType=accounting_storage/mysql
StorageHost=127.0.0.1
StoragePort=$db_port
StorageUser=slurm
StoragePass=slurm
StorageLoc=slurm_acct_db
EOF
  chmod 600 "$DIR/slurmdbd.conf"
  echo "$db_port" > "$DIR/run/db.port"
}

free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }

start_database() {  # MariaDB in the scratch directory, on loopback only, for slurmdbd
  local sock="$DIR/run/mysqld.sock"
  if [ ! -d "$DIR/mysql" ]; then
    mariadb-install-db --user=root --datadir="$DIR/mysql" --auth-root-authentication-method=socket \
      --skip-test-db > "$DIR/log/mariadb-install.log" 2>&1 || fail "mariadb-install-db failed"
  fi
  mariadbd --no-defaults --user=root --datadir="$DIR/mysql" --socket="$sock" \
    --pid-file="$DIR/run/mariadbd.pid" --bind-address=127.0.0.1 --port="$(cat "$DIR/run/db.port")" \
    --skip-name-resolve --log-error="$DIR/log/mariadbd.log" > /dev/null 2>&1 &
  wait_for "MariaDB" mariadb --no-defaults --socket="$sock" -u root -e "select 1"
  mariadb --no-defaults --socket="$sock" -u root -e \
    "CREATE USER IF NOT EXISTS 'slurm'@'127.0.0.1' IDENTIFIED BY 'slurm';
     GRANT ALL ON slurm_acct_db.* TO 'slurm'@'127.0.0.1';" || fail "could not create the slurm database user"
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
  start_database
  slurmdbd || fail "slurmdbd did not start"
  wait_for "slurmdbd" sacctmgr -n list cluster
  slurmctld -f "$CONF" || fail "slurmctld did not start"
  wait_for "slurmctld" scontrol ping
  slurmd -f "$CONF" || fail "slurmd did not start"
  wait_for "the node to be idle" node_idle
  echo "local_slurm: up ($CONF); eval \"\$($0 env)\" to use it" >&2
}

down() {
  for daemon in slurmd slurmctld slurmdbd mariadbd munged; do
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
  install) install ;;
  up) up ;;
  down) down ;;
  env) echo "export SLURM_CONF=$CONF" ;;
  logs) logs ;;
  *) echo "usage: $0 install|up|down|env|logs" >&2; exit 2 ;;
esac
