#!/usr/bin/env bash
# Runs the Google Benchmark suites and writes results/benchmarks/*.json and
# results/benchmarks/README.md (with the machine and the commands).
#   scripts/run_benchmarks.sh [suite ...]   (default: every *_benchmark)
# BENCHMARK_BIN: the folder of the benchmark programs (default build/release/experiments);
# BENCHMARK_FILTER: a --benchmark_filter for every suite (default: all).
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
bin="${BENCHMARK_BIN:-$here/build/release/experiments}"
out="$here/results/benchmarks"
mkdir -p "$out"
suites=("$@")
if [ ${#suites[@]} -eq 0 ]; then
  for path in "$bin"/*_benchmark; do suites+=("$(basename "$path")"); done
fi
for suite in "${suites[@]}"; do
  echo "running $suite" >&2
  "$bin/$suite" --benchmark_format=json --benchmark_repetitions=3 \
    --benchmark_filter="${BENCHMARK_FILTER:-.}" \
    --benchmark_report_aggregates_only=true > "$out/$suite.json.tmp"
  mv "$out/$suite.json.tmp" "$out/$suite.json"
done
{
  echo "# Benchmarks"
  echo
  echo "Made by \`scripts/run_benchmarks.sh\` (Release preset, 3 repetitions, aggregates)"
  echo "at code version $(git -C "$here" describe --always --dirty --abbrev=12)."
  echo "Timings are on the machine named in each section's context."
  echo
  if [ -f "$out/targets.md" ]; then cat "$out/targets.md"; echo; fi
  python3 "$here/scripts/benchmark_table.py" "$out"/*_benchmark.json
} > "$out/README.md.tmp"
mv "$out/README.md.tmp" "$out/README.md"
