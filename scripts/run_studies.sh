#!/usr/bin/env bash
# Regenerates the committed studies of results/ from their configs: each
# sweep runs in out/<config> (resumable: rerun after a kill), then the
# sweeps of one study are merged into results/<study> and its figures drawn.
#   scripts/run_studies.sh DATA_DIR [study...]
# studies: seed_reproduction hyperparameters solver_comparison invertibility_k8
# (default: all)
# Environment: DIFFEOFLOW (the program, default build/release/experiments/
# diffeoflow), JOBS (points at once, default 1; every config has threads = 1).
# Runtimes on a 2-core laptop CPU: results/<study>/README.md.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
data="${1:?usage: run_studies.sh DATA_DIR [study...]}"
shift
studies=("$@")
[ ${#studies[@]} -gt 0 ] || studies=(seed_reproduction hyperparameters solver_comparison invertibility_k8)
program="${DIFFEOFLOW:-$here/build/release/experiments/diffeoflow}"
jobs="${JOBS:-1}"
export DIFFEOFLOW_DATA="$data"

sweep() {  # config name
  "$program" sweep "$here/experiments/configs/$1.toml" --out "$here/out/$1" --jobs "$jobs"
}

study() {  # study name, the config keys that name its methods in the figures ("" for the keys its arms differ in), then its configs
  local name="$1" methods="$2"
  shift 2
  local dirs=()
  for config in "$@"; do
    sweep "$config"
    dirs+=("$here/out/$config")
  done
  "$program" merge "${dirs[@]}" --out "$here/results/$name"
  "$program" figures "$here/results/$name" --data "$data" ${methods:+--methods "$methods"}
}

for name in "${studies[@]}"; do
  case "$name" in
    seed_reproduction)
      study seed_reproduction "" seed_reproduction_ridge seed_reproduction_lm seed_reproduction_adam \
        seed_reproduction_default ;;
    hyperparameters)
      study hyperparameters "" hyperparameters_ridge hyperparameters_lm hyperparameters_features ;;
    solver_comparison)
      # The same RFF problem (no barrier, from W = 0) for LM and Adam; the
      # Adam point is the seed reproduction's, found done in out/.
      study solver_comparison "" solver_comparison_lm seed_reproduction_adam ;;
    invertibility_k8)
      study invertibility_k8 field,smoothness_weight,barrier_weight invertibility_k8_unconstrained \
        invertibility_k8_on_demand invertibility_k8_smoothness_on_demand invertibility_k8_igk_unconstrained \
        invertibility_k8_igk invertibility_k8_node_on_demand invertibility_k8_node_smoothness_on_demand ;;
    *) echo "unknown study '$name'" >&2; exit 2 ;;
  esac
done
