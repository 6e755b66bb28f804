#!/usr/bin/env bash
# A study as a Slurm job array: each array task is one shard of the sweep.
#
#   # N tasks (ids 0..N-1), one shard each, each in its own folder DIR/shard-I:
#   jobid=$(sbatch --parsable --array=0-15 scripts/sweep.sbatch CONFIG DIR)
#   # then one merge of all shards into DIR (table.csv, table.md, points/):
#   sbatch --dependency=afterany:$jobid scripts/sweep.sbatch --merge DIR
#
# Task I of N runs `diffeoflow sweep CONFIG --out DIR/shard-I --shard I/N`,
# i.e. the points whose index % N == I. A resubmitted array (same N) skips
# every point a shard already finished; the merge keeps each point once
# (by its key), so a point finished under another N is not lost either.
# Each shard writes only its own folder, so nothing is written by two tasks
# at once even on a shared file system.
#
# Cores: each point's fit uses the study's `threads` key; JOBS points run
# at once per task (default 1), so ask for --cpus-per-task >= JOBS x threads.
# Environment: DIFFEOFLOW (the binary; default build/release/experiments/
# diffeoflow under the submit folder), JOBS, DIFFEOFLOW_DATA (LASA folder).
#SBATCH --job-name=diffeoflow-sweep
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail
program="${DIFFEOFLOW:-${SLURM_SUBMIT_DIR:-.}/build/release/experiments/diffeoflow}"

if [ "${1:-}" = "--merge" ]; then
  out="${2:?usage: sweep.sbatch --merge DIR}"
  shopt -s nullglob
  shards=("$out"/shard-*)
  [ ${#shards[@]} -gt 0 ] || { echo "sweep.sbatch: no $out/shard-* folders" >&2; exit 1; }
  exec "$program" merge "${shards[@]}" --out "$out"
fi

config="${1:?usage: sweep.sbatch CONFIG DIR (as an array job) | --merge DIR}"
out="${2:?usage: sweep.sbatch CONFIG DIR (as an array job) | --merge DIR}"
: "${SLURM_ARRAY_TASK_ID:?submit as a job array: sbatch --array=0-(N-1) ...}"
# Task ids need not start at 0 (--array=1-16): count from the first one.
index=$((SLURM_ARRAY_TASK_ID - ${SLURM_ARRAY_TASK_MIN:-0}))
count="${SLURM_ARRAY_TASK_COUNT:?submit as a job array}"
exec "$program" sweep "$config" --out "$out/shard-$index" --shard "$index/$count" \
  --jobs "${JOBS:-1}"
