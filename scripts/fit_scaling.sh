#!/usr/bin/env bash
# How a fit's cost grows (the speed issue): the plain fit on LASA Angle with
# one of N (lasa_downsample), m (features), K (steps) or threads changed at a
# time from N = 1645 (q = 4), m = 300, K = 8, 2 threads; one fit at a time,
# each under /usr/bin/time for its peak memory. The LM alone is measured:
# no barrier refinement and no certificate (their cost is in fit_profile.md).
# Writes OUT/runs.csv and, by scripts/fit_scaling_table.py, OUT/table.md and
# OUT/scaling.png.
#
#   DATA=DIR [OUT=out/fit_scaling] [ITERATIONS=20] scripts/fit_scaling.sh
set -euo pipefail
bin=${BIN:-build/release/experiments/diffeoflow}
data=${DATA:?set DATA to the LASA folder}
out=${OUT:-out/fit_scaling}
iterations=${ITERATIONS:-20}
python=${PYTHON:-/usr/bin/python3}
mkdir -p "$out"
echo "axis,q,points,features,steps,threads,wall_seconds,max_rss_kb,model" > "$out/runs.csv"
run() {
  local axis=$1 q=$2 m=$3 k=$4 threads=$5
  local model="$out/${axis}_q${q}_m${m}_k${k}_t${threads}.json"
  /usr/bin/time -f "%e,%M" "$bin" fit --shape Angle --data "$data" --lasa-downsample "$q" \
      --features "$m" --steps "$k" --threads "$threads" --iterations "$iterations" \
      --certify false --barrier-weight 0 --out "$model" > "$model.out" 2> "$model.log"
  local timing points
  timing=$(tail -n 1 "$model.log")
  # eval reads the shape with the model's q: its point count is the fit's N.
  points=$("$bin" eval "$model" --data "$data" --no-certify | sed -n 's/.*demos, \([0-9]*\) points).*/\1/p')
  echo "$axis,$q,$points,$m,$k,$threads,$timing,$model" >> "$out/runs.csv"
  echo "$axis: q=$q N=$points m=$m K=$k threads=$threads: $timing (s, kB)"
}
for q in 16 8 4 2 1; do run N "$q" 300 8 2; done
for m in 100 200 600 900 1600; do run m 4 "$m" 8 2; done
for k in 2 4 16; do run K 4 300 "$k" 2; done
run threads 4 300 8 1
"$python" "$(dirname "$0")/fit_scaling_table.py" "$out/runs.csv" --out "$out"
