#!/usr/bin/env bash
# The fit profile: data to model, stage by stage, on LASA Angle, 2 threads:
# the old default (velocity loss, m = 900, l = 60, A = I, Ceres's Eigen
# normal Cholesky), the plain fit before results/accuracy's accuracy_default
# (l = 60, no goal weight) and the plain fit.
set -euo pipefail
bin=${BIN:-build/release/experiments/diffeoflow}
data=${DATA:?set DATA to the LASA folder}
out=${OUT:-out/fit_profile}
mkdir -p "$out"
run() {
  local name=$1; shift
  /usr/bin/time -f "$name wall %e s, max RSS %M kB" "$bin" fit --shape Angle --data "$data" --threads 2 --out "$out/$name.json" "$@" 2>&1 | grep -E "^fit|model written|wall"
  "$bin" eval "$out/$name.json" --data "$data" --no-certify | grep -E "^mean|velocity RMSE"
}
run old_default --features 900 --width 60 --trajectory-weight 0 --learn-a false --linear-solver dense_normal_cholesky --dense-linear-algebra eigen
run plain_fit_l60 --width 60 --goal-weight 0
run plain_fit
