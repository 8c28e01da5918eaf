#!/usr/bin/env bash
# Runs the smoke sweep through a real single-node Slurm on localhost and checks its collected
# table against a local run (tests/slurm.rs). Installs slurm-wlm and munge, starts munged,
# slurmctld and slurmd, and stops all of them on exit.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/obslearn-target}"

if ! command -v slurmctld >/dev/null; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq slurm-wlm munge >/dev/null
fi

scratch=$(mktemp -d /tmp/obslearn-slurm.XXXXXX)
mkdir -p "$scratch"/{state,spool,log}
mem_mb=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 / 2 ))
host=$(hostname -s)
cat > "$scratch/slurm.conf" <<CONF
ClusterName=obslearn
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
StateSaveLocation=$scratch/state
SlurmdSpoolDir=$scratch/spool
SlurmctldPidFile=$scratch/slurmctld.pid
SlurmdPidFile=$scratch/slurmd.pid
SlurmctldLogFile=$scratch/log/slurmctld.log
SlurmdLogFile=$scratch/log/slurmd.log
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
NodeName=$host CPUs=$(nproc) RealMemory=$mem_mb State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$scratch/slurm.conf"

pids=()
cleanup() {
    scontrol shutdown >/dev/null 2>&1 || true
    sleep 2
    for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
    wait 2>/dev/null || true
    echo "slurm logs kept in $scratch/log"
}
trap cleanup EXIT

mkdir -p /run/munge && chown munge:munge /run/munge
if ! pgrep -x munged >/dev/null; then
    runuser -u munge -- /usr/sbin/munged --foreground &
    pids+=($!)
    sleep 1
fi
slurmctld -D >"$scratch/log/slurmctld.stdout" 2>&1 &
pids+=($!)
slurmd -D >"$scratch/log/slurmd.stdout" 2>&1 &
pids+=($!)
for _ in $(seq 60); do
    sinfo -h -o %T 2>/dev/null | grep -q idle && break
    sleep 1
done
sinfo

OBSLEARN_SLURM=1 cargo test --release --test slurm -- --ignored --nocapture
