#!/usr/bin/env bash
# A one-node SLURM cluster on this machine for the SLURM tests (tests/test_cluster.py).
#
# Installs Debian's slurm-wlm and munge when they are missing (needs root and Debian's mirror),
# writes /etc/slurm/slurm.conf and cgroup.conf for one node, and starts munged, slurmctld and
# slurmd. Idempotent: a cluster that already answers is left as it is. Exits 0 with a line
# starting "slurm-up: SKIP:" when the cluster cannot be brought up (no root, no apt-get, mirror
# unreachable, a daemon that does not start), so the tests skip with that reason instead of failing.
set -uo pipefail

log() { echo "slurm-up: $*"; }
skip() { log "SKIP: $*"; exit 0; }

node=$(hostname -s)
partition=debug

cluster_answers() {
    command -v sinfo >/dev/null 2>&1 || return 1
    [[ $(timeout 10 scontrol ping 2>/dev/null) == *UP* ]] || return 1
    local state
    state=$(timeout 10 sinfo -h -n "$node" -o %T 2>/dev/null | head -n1)
    [[ $state == idle* || $state == mixed* || $state == allocated* || $state == completing* ]]
}

if cluster_answers; then
    log "the one-node SLURM cluster on $node is already up"
    exit 0
fi

[[ $(id -u) == 0 ]] || skip "needs root to install and start SLURM (uid $(id -u))"

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null \
        || ! command -v sbatch >/dev/null; then
    command -v apt-get >/dev/null || skip "slurm-wlm is not installed and there is no apt-get to install it"
    log "installing slurm-wlm and munge from Debian's packages"
    export DEBIAN_FRONTEND=noninteractive
    timeout 300 apt-get update -q >/tmp/slurm-up-apt.log 2>&1 \
        || skip "apt-get update failed (Debian's mirror unreachable?): $(tail -n1 /tmp/slurm-up-apt.log)"
    timeout 900 apt-get install -y -q --no-install-recommends slurm-wlm munge >>/tmp/slurm-up-apt.log 2>&1 \
        || skip "apt-get install slurm-wlm munge failed: $(tail -n1 /tmp/slurm-up-apt.log)"
fi

# munge: a key, its run directory, and the daemon (as the munge user the package created).
if [[ ! -s /etc/munge/munge.key ]]; then
    if command -v mungekey >/dev/null; then mungekey --create --force >/dev/null 2>&1; fi
    [[ -s /etc/munge/munge.key ]] || dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=1024 status=none
fi
munge_user=root
id munge >/dev/null 2>&1 && munge_user=munge
chown "$munge_user" /etc/munge/munge.key && chmod 400 /etc/munge/munge.key
mkdir -p /run/munge /var/log/munge /var/lib/munge
chown "$munge_user" /run/munge /var/log/munge /var/lib/munge
chmod 755 /run/munge
if ! timeout 10 munge -n </dev/null 2>/dev/null | timeout 10 unmunge >/dev/null 2>&1; then
    if [[ $munge_user == root ]]; then munged --force; else runuser -u munge -- munged; fi \
        || skip "munged did not start"
    sleep 1
    timeout 10 munge -n </dev/null | timeout 10 unmunge >/dev/null 2>&1 || skip "munge does not answer"
fi

# slurm.conf for one node: CPUs from slurmd -C, RealMemory below what it reports.
hardware=$(slurmd -C 2>/dev/null | head -n1)
cpus=$(grep -o 'CPUs=[0-9]*' <<<"$hardware" | cut -d= -f2)
memory=$(grep -o 'RealMemory=[0-9]*' <<<"$hardware" | cut -d= -f2)
[[ -n $cpus && -n $memory ]] || skip "slurmd -C did not report CPUs and RealMemory: $hardware"
memory=$((memory * 9 / 10))
mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/slurm
conf=$(cat <<CONF
# Written by basin-atlas tests/cluster/slurm-up.sh: a one-node test cluster.
ClusterName=basin-atlas-test
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
ReturnToService=2
SchedulerType=sched/backfill
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurm/slurmctld.pid
SlurmdPidFile=/run/slurm/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
SlurmctldTimeout=30
SlurmdTimeout=60
InactiveLimit=0
KillWait=5
MinJobAge=60
MpiDefault=none
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$memory State=UNKNOWN
PartitionName=$partition Nodes=$node Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
CONF
)
if [[ ! -f /etc/slurm/slurm.conf ]] || [[ $(cat /etc/slurm/slurm.conf) != "$conf" ]]; then
    printf '%s\n' "$conf" >/etc/slurm/slurm.conf
    printf 'CgroupPlugin=autodetect\nIgnoreSystemd=yes\n' >/etc/slurm/cgroup.conf
    # A changed configuration takes a restart of the daemons.
    for pidfile in /run/slurm/slurmd.pid /run/slurm/slurmctld.pid; do
        [[ -s $pidfile ]] && kill "$(cat "$pidfile")" 2>/dev/null
    done
    sleep 2
fi

[[ $(timeout 10 scontrol ping 2>/dev/null) == *UP* ]] || { slurmctld || skip "slurmctld did not start: $(tail -n2 /var/log/slurm/slurmctld.log)"; }
pgrep -x slurmd >/dev/null || { slurmd || skip "slurmd did not start: $(tail -n2 /var/log/slurm/slurmd.log)"; }

for _ in $(seq 60); do
    if cluster_answers; then
        log "one-node SLURM cluster up: node $node, $cpus CPUs, RealMemory=$memory MB, partition $partition"
        exit 0
    fi
    state=$(timeout 10 sinfo -h -n "$node" -o %T 2>/dev/null | head -n1)
    if [[ $state == down* || $state == drain* ]]; then
        scontrol update nodename="$node" state=resume >/dev/null 2>&1
    fi
    sleep 1
done
skip "the SLURM node $node is not idle after 60 s (state '${state:-?}'); see /var/log/slurm/"
