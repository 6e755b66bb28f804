#!/usr/bin/env bash
# A real Slurm run on this machine: starts a single-node Slurm cluster from
# Debian's packages (slurm-wlm, munge), submits a study as a job array with
# scripts/sweep.sbatch plus its merge job, waits for both, and checks that
# the merged table equals an unsharded run of the same study
# (`diffeoflow sweep --compare`). Run as root from the repository root:
#
#   scripts/slurm_local.sh [CONFIG [TASKS]]    default: experiments/configs/smoke.toml, 2 tasks
#
# Needs a built program (DIFFEOFLOW, default build/release/experiments/
# diffeoflow). The cluster's state lives in a temporary folder and its
# daemons are stopped on exit; the machine's own Slurm configuration, if
# any, is not touched (SLURM_CONF points at the temporary one).
set -euo pipefail
cd "$(dirname "$0")/.."
config="${1:-experiments/configs/smoke.toml}"
tasks="${2:-2}"
program="$(realpath "${DIFFEOFLOW:-build/release/experiments/diffeoflow}")"
[ -x "$program" ] || { echo "slurm_local.sh: no program at $program (build first)" >&2; exit 1; }
[ -f "$config" ] || { echo "slurm_local.sh: no study file $config" >&2; exit 1; }

command -v slurmctld > /dev/null && command -v munged > /dev/null ||
  { echo "slurm_local.sh: needs slurm-wlm and munge (scripts/install_deps.sh)" >&2; exit 1; }

work="$(mktemp -d /tmp/diffeoflow-slurm.XXXXXX)"
chmod 755 "$work"
pids=()
passed=false
# The daemons always stop; the folder (logs, tables) stays when the run failed.
cleanup() {
  for pid in "${pids[@]}"; do kill "$pid" 2> /dev/null || true; done
  wait 2> /dev/null || true
  if $passed; then rm -rf "$work"; else echo "slurm_local.sh: logs kept in $work" >&2; fi
}
trap cleanup EXIT

# munge: a fresh key and a daemon with its own socket, so that a munged the
# machine may already run is left alone.
mkdir -p "$work/munge"
dd if=/dev/urandom of="$work/munge/munge.key" bs=1 count=1024 status=none
chmod 600 "$work/munge/munge.key"
munged --force --key-file="$work/munge/munge.key" --socket="$work/munge/socket" \
  --pid-file="$work/munge/munged.pid" --log-file="$work/munge/munged.log" \
  --seed-file="$work/munge/seed"
pids+=("$(cat "$work/munge/munged.pid")")

host="$(hostname -s)"
cpus="$(nproc)"
memory_mb=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 512 ))
mkdir -p "$work/state" "$work/spool" "$work/log"
cat > "$work/slurm.conf" << EOF
ClusterName=diffeoflow-local
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$work/munge/socket
CredType=cred/munge
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/log/slurmctld.log
SlurmdLogFile=$work/log/slurmd.log
# No cgroups in a container: track processes by their parent, no task binding.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
MpiDefault=none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
NodeName=$host CPUs=$cpus RealMemory=$memory_mb State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$work/slurm.conf"
slurmctld -D -f "$SLURM_CONF" > "$work/log/slurmctld.out" 2>&1 &
pids+=("$!")
slurmd -D -f "$SLURM_CONF" > "$work/log/slurmd.out" 2>&1 &
pids+=("$!")
for _ in $(seq 60); do
  if sinfo -h -o '%T' 2> /dev/null | grep -qE '^(idle|mixed|allocated)'; then break; fi
  sleep 1
done
sinfo -h -o '%T' | grep -qE '^(idle|mixed|allocated)' ||
  { echo "slurm_local.sh: the node did not come up; logs in $work/log" >&2; exit 1; }
echo "slurm: node $host up ($cpus CPUs); state in $work"

study="$work/study"
mkdir -p "$study"
export DIFFEOFLOW="$program"
# Each task runs one point at a time on one CPU (the smoke study has
# threads = 1), so the array fills the node.
array=$(sbatch --parsable --array=0-$((tasks - 1)) --cpus-per-task=1 --chdir="$PWD" \
  --output="$work/log/slurm-%A_%a.out" scripts/sweep.sbatch "$config" "$study")
# afterany, not afterok: a failed task must not leave the merge pending for
# ever; its missing points then fail the comparison below.
merge=$(timeout 3600 sbatch --parsable --dependency=afterany:"$array" --cpus-per-task=1 \
  --chdir="$PWD" --output="$work/log/slurm-merge-%j.out" --wait \
  scripts/sweep.sbatch --merge "$study") || {
  echo "slurm_local.sh: the array ($array) or the merge failed:" >&2
  cat "$work"/log/slurm-*.out >&2
  exit 1
}
echo "slurm: array job $array ($tasks tasks) and merge job $merge done"
cat "$work"/log/slurm-merge-*.out

# The same study without Slurm or shards, checked against the merged table.
"$program" sweep "$config" --out "$work/unsharded" --compare "$study/table.csv"
echo "slurm_local.sh: the merged table of $tasks Slurm tasks equals the unsharded run"
passed=true
