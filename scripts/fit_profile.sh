#!/usr/bin/env bash
# The fit profile: data to model, stage by stage, on LASA Angle, 2 threads:
# the old default (velocity loss, m = 900, l = 60, A = I, Ceres's Eigen
# normal Cholesky), the plain fit before results/accuracy's accuracy_default
# (l = 60, no goal weight) and the plain fit; with BEFORE=path/to/diffeoflow
# also the plain fit by that program (a baseline in the same run), and the
# trajectory loss alone at m = 900 (10 LM iterations) by both.
set -euo pipefail
bin=${BIN:-build/release/experiments/diffeoflow}
before=${BEFORE:-}
data=${DATA:?set DATA to the LASA folder}
out=${OUT:-out/fit_profile}
mkdir -p "$out"
run() {
  run_with "$bin" "$@"
}
run_with() {
  local program=$1 name=$2; shift 2
  /usr/bin/time -f "$name wall %e s, max RSS %M kB" "$program" fit --shape Angle --data "$data" --threads 2 --out "$out/$name.json" "$@" 2>&1 | grep -E "^fit|model written|wall"
  "$program" eval "$out/$name.json" --data "$data" --no-certify | grep -E "^mean|velocity RMSE"
}
run old_default --features 900 --width 60 --trajectory-weight 0 --learn-a false --linear-solver dense_normal_cholesky --dense-linear-algebra eigen
run plain_fit_l60 --width 60 --goal-weight 0
run plain_fit
trajectory_m900=(--loss trajectory --features 900 --iterations 10 --certify false --barrier-weight 0)
run trajectory_m900 "${trajectory_m900[@]}"
if [[ -n "$before" ]]; then
  run_with "$before" plain_fit_before
  run_with "$before" trajectory_m900_before "${trajectory_m900[@]}"
fi
