#!/usr/bin/env bash
# A one-node Slurm on this machine, for the cluster recipe's test (tests/slurm.rs): Debian's
# slurm-wlm and munge (installed when missing), a munge key, munged as the `munge` user, a
# minimal slurm.conf for this host without cgroups or accounting (so it runs in a container),
# slurmctld and slurmd; returns once `sinfo` shows the node idle. With Slurm already up it does
# nothing. Exits non-zero with the reason on its last line when it cannot.
set -euo pipefail

CONF=/etc/slurm/slurm.conf
MARK="# Written by dlg-analyze scripts/local-slurm.sh"
LOGS=/var/log/slurm

fail() {
    echo "local-slurm: $*" >&2
    exit 1
}

# The node's state as sinfo reports it ("idle", "mixed", ...), or nothing.
node_state() {
    command -v sinfo >/dev/null 2>&1 || return 0
    timeout 10 sinfo -h -N -o '%T' 2>/dev/null | head -n1 || true
}

case "$(node_state)" in
    idle | mixed | allocated | completing)
        echo "local Slurm already up (node $(node_state))"
        exit 0
        ;;
esac

[ "$(id -u)" = 0 ] || fail "must run as root: it installs packages and starts daemons"

# Packages.
if ! command -v slurmctld >/dev/null 2>&1 || ! command -v slurmd >/dev/null 2>&1 \
    || ! command -v sbatch >/dev/null 2>&1 || ! command -v munged >/dev/null 2>&1; then
    command -v apt-get >/dev/null 2>&1 || fail "no slurmctld/slurmd/munged and no apt-get to install them"
    echo "installing slurm-wlm and munge"
    export DEBIAN_FRONTEND=noninteractive
    apt_install() { apt-get install -y -q --no-install-recommends slurm-wlm munge >/tmp/local-slurm-apt.log 2>&1; }
    if ! apt_install; then
        apt-get update -q >>/tmp/local-slurm-apt.log 2>&1 || true
        apt_install || fail "apt-get install slurm-wlm munge failed ($(tail -n1 /tmp/local-slurm-apt.log))"
    fi
fi

# munge: a key, its directories, the daemon as the munge user.
id munge >/dev/null 2>&1 || fail "the munge package made no munge user"
mkdir -p /etc/munge /var/lib/munge /var/log/munge /run/munge
if [ ! -s /etc/munge/munge.key ]; then
    if command -v mungekey >/dev/null 2>&1; then
        mungekey --create --keyfile=/etc/munge/munge.key
    else
        dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
    fi
fi
chown -R munge:munge /etc/munge /var/lib/munge /var/log/munge /run/munge
chmod 0700 /etc/munge /var/lib/munge /var/log/munge
chmod 0755 /run/munge
chmod 0400 /etc/munge/munge.key
if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    runuser -u munge -- /usr/sbin/munged --force \
        || fail "munged did not start ($(tail -n1 /var/log/munge/munged.log 2>/dev/null))"
    for _ in $(seq 50); do
        munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break
        sleep 0.1
    done
    munge -n | unmunge >/dev/null 2>&1 || fail "munged runs but does not answer"
fi

# slurm.conf for this host: never over a configuration this script did not write.
host="$(hostname -s)"
cpus="$(nproc)"
mem_mb=$(($(awk '/^MemTotal:/ { print $2 }' /proc/meminfo) / 1024))
[ -n "$host" ] && [ "$cpus" -ge 1 ] && [ "$mem_mb" -ge 1 ] || fail "cannot read the host name, CPUs or memory"
if [ -e "$CONF" ] && ! head -n1 "$CONF" | grep -qF "$MARK"; then
    fail "$CONF exists and was not written by this script; leaving it alone"
fi
mkdir -p /etc/slurm /var/lib/slurm/slurmctld /var/lib/slurm/slurmd "$LOGS"
conf="$(mktemp)"
cat >"$conf" <<EOF
$MARK: one node ($host), no cgroups, no accounting.
ClusterName=local
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
MailProg=/bin/true
SchedulerType=sched/backfill
SchedulerParameters=sched_interval=2,bf_interval=2
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
StateSaveLocation=/var/lib/slurm/slurmctld
SlurmdSpoolDir=/var/lib/slurm/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=$LOGS/slurmctld.log
SlurmdLogFile=$LOGS/slurmd.log
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
if ! cmp -s "$conf" "$CONF" 2>/dev/null; then
    mv "$conf" "$CONF"
    chmod 0644 "$CONF"
    conf_changed=1
else
    rm -f "$conf"
    conf_changed=0
fi

# The daemons: started when not running (restarted when the configuration changed).
running() { [ -s "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }
for d in slurmctld slurmd; do
    pidfile="/run/$d.pid"
    if running "$pidfile" && [ "$conf_changed" = 1 ]; then
        kill "$(cat "$pidfile")"
        for _ in $(seq 50); do running "$pidfile" || break; sleep 0.1; done
    fi
    if ! running "$pidfile"; then
        "/usr/sbin/$d" || fail "$d did not start ($(tail -n1 "$LOGS/$d.log" 2>/dev/null))"
    fi
    if [ "$d" = slurmctld ]; then
        for _ in $(seq 100); do
            timeout 5 scontrol ping >/dev/null 2>&1 && break
            sleep 0.2
        done
        timeout 5 scontrol ping >/dev/null 2>&1 || fail "slurmctld does not answer ($(tail -n1 "$LOGS/slurmctld.log" 2>/dev/null))"
    fi
done

# Wait for the node; a node left down or drained by an earlier start is resumed once.
resumed=0
for _ in $(seq 60); do
    state="$(node_state)"
    case "$state" in
        idle | mixed | allocated | completing)
            echo "local Slurm up: node $host ($cpus CPUs, $mem_mb MB), partition local, $state"
            exit 0
            ;;
        down* | drain* | drained* | fail*)
            if [ "$resumed" = 0 ]; then
                scontrol update nodename="$host" state=resume >/dev/null 2>&1 || true
                resumed=1
            fi
            ;;
    esac
    sleep 0.5
done
fail "node $host is not idle after 30 s (sinfo: ${state:-no answer}; slurmd: $(tail -n1 "$LOGS/slurmd.log" 2>/dev/null))"
