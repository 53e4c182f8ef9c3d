#!/usr/bin/env bash
# A throwaway single-node Slurm on this machine, for a test or a try-out of a campaign job
# array: munged, slurmctld and slurmd in a private network namespace (nothing listens outside
# it), their state in a temporary folder; runs the given command against it (SLURM_CONF set,
# this machine's CPUs as one node) and stops everything. Needs root (the network namespace)
# and the Debian packages slurmctld, slurmd, slurm-client and munge (scripts/install-deps.sh).
#   sudo scripts/slurm-local.sh sbatch --wait --array=0-3 scripts/campaign-array.sh OUT ...
# Exit status: the command's; 3 when Slurm did not come up (its logs are printed).
set -euo pipefail
if [ -z "${STA_SLURM_NETNS:-}" ]; then
  exec env STA_SLURM_NETNS=1 unshare -n "$0" "$@"
fi
for tool in munged slurmctld slurmd sinfo sbatch; do
  command -v "$tool" >/dev/null || { echo "slurm-local: $tool not found (scripts/install-deps.sh)" >&2; exit 3; }
done
# Slurm resolves its listen address with AI_ADDRCONFIG, which finds nothing while loopback is
# the only interface: a veth pair gives the namespace an IPv4 address besides 127.0.0.1.
ip link set lo up
ip link add sta-slurm0 type veth peer name sta-slurm1
ip addr add 10.254.0.1/24 dev sta-slurm0
ip link set sta-slurm0 up
ip link set sta-slurm1 up

d=$(mktemp -d /tmp/sta-slurm.XXXXXX)
stop() {
  for f in slurmd slurmctld munged; do
    [ -s "$d/$f.pid" ] && kill "$(cat "$d/$f.pid")" 2>/dev/null || true
  done
  for f in slurmd slurmctld munged; do  # wait for each to go, so that none outlives the namespace's user
    for _ in $(seq 1 100); do [ -s "$d/$f.pid" ] && kill -0 "$(cat "$d/$f.pid")" 2>/dev/null || break; sleep 0.1; done
  done
  rm -rf "$d"
}
trap stop EXIT
mkdir -p "$d/state" "$d/spool"
dd if=/dev/urandom of="$d/munge.key" bs=1024 count=1 status=none
chmod 400 "$d/munge.key"
cat > "$d/slurm.conf" <<CONF
ClusterName=sta-local
SlurmctldHost=localhost(127.0.0.1)
CommunicationParameters=DisableIPv6
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$d/munge.sock
CredType=cred/munge
StateSaveLocation=$d/state
SlurmdSpoolDir=$d/spool
SlurmctldPidFile=$d/slurmctld.pid
SlurmdPidFile=$d/slurmd.pid
SlurmctldLogFile=$d/slurmctld.log
SlurmdLogFile=$d/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/builtin
ReturnToService=2
MpiDefault=none
JobCompType=jobcomp/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=local Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$d/slurm.conf"
munged --force --key-file="$d/munge.key" --socket="$d/munge.sock" --pid-file="$d/munged.pid" \
  --log-file="$d/munged.log" --seed-file="$d/munge.seed"
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF" -N localhost
up=0
for _ in $(seq 1 600); do  # up to 60 s on a loaded machine; about 2 s idle
  if sinfo -h -o %T 2>/dev/null | grep -q idle; then up=1; break; fi
  sleep 0.1
done
if [ "$up" != 1 ]; then
  echo "slurm-local: the node did not come up; logs:" >&2
  tail -n 20 "$d"/*.log >&2 || true
  exit 3
fi
"$@"
