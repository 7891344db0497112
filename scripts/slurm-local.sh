#!/usr/bin/env bash
# A real single-node Slurm on this machine, for the sweep integration test.
#
#   scripts/slurm-local.sh up     install (Debian packages), configure, start, wait until idle
#   scripts/slurm-local.sh down   stop what `up` started and remove its directory
#
# Everything lives under $GMLG_SLURM_DIR (default /tmp/gmlg-slurm): slurm.conf, state, spool,
# logs, pid files and `env`, a file with `export SLURM_CONF=...` that tests source. Nothing in
# /etc is written, with one exception: munge. Its daemon reads a key; if /etc/munge/munge.key
# exists (Debian's package creates one on install) it is used as is, otherwise a fresh key is
# made under $GMLG_SLURM_DIR/munge and munged is pointed at it. munged's socket stays at the
# default /run/munge/munge.socket.2 because that is where Slurm's auth/munge looks; /run/munge is
# created owned by munge if absent.
#
# No systemd here: the daemons are started by hand and stopped by the pids they wrote.
set -euo pipefail

DIR=${GMLG_SLURM_DIR:-/tmp/gmlg-slurm}
CONF=$DIR/slurm.conf
WAIT=${GMLG_SLURM_WAIT:-60}

log() { echo "slurm-local: $*" >&2; }

as_root() {
    if [ "$(id -u)" -ne 0 ]; then
        log "must run as root (it installs packages and starts daemons)"
        exit 1
    fi
}

install_packages() {
    local need=0
    for b in slurmctld slurmd sinfo sbatch munged; do
        command -v "$b" >/dev/null 2>&1 || [ -x "/usr/sbin/$b" ] || need=1
    done
    [ "$need" -eq 0 ] && return 0
    local policy
    policy=$(apt-cache policy slurmctld 2>/dev/null || true)
    if ! grep -q 'Candidate: [0-9]' <<<"$policy"; then
        log "apt-get update (no package list knows slurmctld yet)"
        apt-get update -qq
    fi
    log "installing slurmctld slurmd slurm-client munge"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        slurmctld slurmd slurm-client munge >/dev/null
}

alive() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

start_munge() {
    mkdir -p /run/munge
    chown munge:munge /run/munge
    chmod 0755 /run/munge
    if [ -S /run/munge/munge.socket.2 ] && munge -n </dev/null >/dev/null 2>&1; then
        log "munged already running; using it"
        return 0
    fi
    local key=/etc/munge/munge.key
    if [ ! -f "$key" ]; then
        # No system key: make one of our own under $DIR (never in /etc).
        mkdir -p "$DIR/munge"
        key=$DIR/munge/munge.key
        dd if=/dev/urandom of="$key" bs=1024 count=1 status=none
        chown -R munge:munge "$DIR/munge"
        chmod 0700 "$DIR/munge"
        chmod 0400 "$key"
        log "created a munge key at $key (no /etc/munge/munge.key)"
    fi
    mkdir -p "$DIR/munge-run"
    chown munge:munge "$DIR/munge-run"
    runuser -u munge -- /usr/sbin/munged --key-file="$key" \
        --pid-file="$DIR/munge-run/munged.pid" --log-file="$DIR/munge-run/munged.log" \
        --seed-file="$DIR/munge-run/munged.seed"
    for _ in $(seq 50); do
        [ -f "$DIR/munge-run/munged.pid" ] && munge -n </dev/null >/dev/null 2>&1 && {
            cp "$DIR/munge-run/munged.pid" "$DIR/munged.pid"
            return 0
        }
        sleep 0.1
    done
    log "munged did not come up; see $DIR/munge-run/munged.log"
    return 1
}

write_conf() {
    mkdir -p "$DIR/state" "$DIR/spool" "$DIR/log"
    cat >"$CONF" <<EOF
# Single-node Slurm written by scripts/slurm-local.sh (gmlg); removed by 'down'.
ClusterName=gmlg
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
SwitchType=switch/none
ReturnToService=2
MailProg=/bin/true
SchedulerType=sched/backfill
MinJobAge=300
NodeName=localhost CPUs=2 State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
    printf 'export SLURM_CONF=%s\n' "$CONF" >"$DIR/env"
}

up() {
    as_root
    install_packages
    if alive "$DIR/slurmctld.pid" && alive "$DIR/slurmd.pid"; then
        log "already up"
    else
        down_quiet
        mkdir -p "$DIR"
        chmod 0755 "$DIR"
        write_conf
        export SLURM_CONF=$CONF
        start_munge
        /usr/sbin/slurmctld -c
        /usr/sbin/slurmd -N localhost
    fi
    export SLURM_CONF=$CONF
    local t0=$SECONDS state=""
    while [ $((SECONDS - t0)) -lt "$WAIT" ]; do
        state=$(sinfo -h -N -n localhost -o %T 2>/dev/null || true)
        case "$state" in
        idle | mixed | allocated) break ;;
        esac
        sleep 1
    done
    case "$state" in
    idle | mixed | allocated) ;;
    *)
        log "node not idle after ${WAIT}s (state '${state}'); logs in $DIR/log"
        tail -n 20 "$DIR"/log/*.log >&2 || true
        return 1
        ;;
    esac
    log "up in $((SECONDS - t0))s: node localhost $state"
    echo "SLURM_CONF=$CONF"
    log "environment for tests in $DIR/env"
}

stop_pid() {
    local f=$1
    if alive "$f"; then
        local p
        p=$(cat "$f")
        kill "$p" 2>/dev/null || true
        for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
        kill -9 "$p" 2>/dev/null || true
    fi
}

down_quiet() {
    [ -d "$DIR" ] || return 0
    stop_pid "$DIR/slurmd.pid"
    stop_pid "$DIR/slurmctld.pid"
    # Only the munged this script started (its pid file is in $DIR).
    stop_pid "$DIR/munged.pid"
    rm -rf "$DIR"
}

case "${1:-}" in
up) up ;;
down)
    as_root
    down_quiet
    log "down"
    ;;
*)
    echo "usage: $0 up|down" >&2
    exit 2
    ;;
esac
