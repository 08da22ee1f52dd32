#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for testing `cfra reproduce --slurm --submit` against the real
# scheduler: Debian's slurm-wlm and munge, installed here when missing, started directly (no systemd).
# Needs root. `start` installs, configures and starts munged, slurmctld and slurmd, then waits until the
# node takes jobs; `stop` stops the three daemons; `status` prints sinfo.
#
# The configuration suits a container or VM without systemd or cgroup delegation:
# ProctrackType=proctrack/linuxproc and TaskPlugin=task/none (no cgroups), no accounting (squeue alone
# tells a job's state; finished jobs stay listed for MinJobAge seconds).
set -euo pipefail

STATE=/var/lib/cfra-slurm
CONF=/etc/slurm/slurm.conf

need_root() {
    if [ "$(id -u)" != 0 ]; then
        echo "local-cluster.sh: run as root (it installs packages and starts daemons)" >&2
        exit 1
    fi
}

install_packages() {
    if command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v munged >/dev/null \
        && command -v sbatch >/dev/null; then
        return
    fi
    echo "installing slurm-wlm and munge (Debian packages)" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null
    apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
}

write_config() {
    local host cpus memory
    host=$(hostname -s)
    cpus=$(nproc)
    memory=$(awk '/MemTotal/ { printf "%d", $2 / 1024 * 0.9 }' /proc/meminfo)
    mkdir -p /etc/slurm "$STATE/ctld" "$STATE/d" /var/log/slurm
    cat >"$CONF" <<CONF
# Written by cfra's tools/slurm/local-cluster.sh: a one-node test cluster.
ClusterName=cfra-local
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
# Pending jobs whose dependencies finished start within a second or two (the defaults wait up to 60 s).
SchedulerParameters=sched_interval=1,bf_interval=1
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
MinJobAge=600
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/d
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
NodeName=$host CPUs=$cpus RealMemory=$memory State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
}

start_munge() {
    if pgrep -x munged >/dev/null; then
        return
    fi
    if [ ! -s /etc/munge/munge.key ]; then
        mungekey --create --keyfile=/etc/munge/munge.key 2>/dev/null \
            || dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 2>/dev/null
    fi
    mkdir -p /run/munge /var/lib/munge /var/log/munge
    chown munge:munge /etc/munge/munge.key /run/munge /var/lib/munge /var/log/munge
    chmod 0400 /etc/munge/munge.key
    chmod 0755 /run/munge
    runuser -u munge -- /usr/sbin/munged
}

start() {
    need_root
    install_packages
    write_config
    start_munge
    pgrep -x slurmctld >/dev/null || slurmctld
    pgrep -x slurmd >/dev/null || slurmd
    # The node is ready when sinfo shows it idle (or mixed, allocated: it takes jobs).
    for _ in $(seq 1 60); do
        if sinfo -h -o '%T' 2>/dev/null | grep -Eq '^(idle|mixed|allocated)'; then
            scontrol update NodeName="$(hostname -s)" State=RESUME >/dev/null 2>&1 || true
            echo "local Slurm cluster up: $(sinfo -h -o '%P %D %T %C')" >&2
            return
        fi
        sleep 1
    done
    echo "local-cluster.sh: the node did not come up; the logs:" >&2
    tail -n 20 /var/log/slurm/slurmctld.log /var/log/slurm/slurmd.log >&2 || true
    exit 1
}

stop() {
    need_root
    local daemon
    for daemon in slurmd slurmctld munged; do
        pkill -x "$daemon" || true
        for _ in $(seq 1 30); do
            pgrep -x "$daemon" >/dev/null || break
            sleep 1
        done
    done
}

case "${1:-}" in
start) start ;;
stop) stop ;;
status) sinfo ;;
*)
    echo "usage: tools/slurm/local-cluster.sh start|stop|status" >&2
    exit 2
    ;;
esac
