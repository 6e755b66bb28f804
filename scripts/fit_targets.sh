#!/usr/bin/env bash
# The timed experiment of the fitting issue: on LASA Angle with the seed's
# sizes (N = 1645, RFF m = 900, l = 60), a ridge fit, an LM fit (RK4, K = 4,
# velocity loss) from the ridge warm start, and the NODE with Adam (5000
# epochs); each evaluated. Writes results/fit_targets/{*.json,README.md}.
#   scripts/fit_targets.sh DATA_DIR [methods...]   (methods: ridge lm node)
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
data="${1:?usage: fit_targets.sh DATA_DIR [ridge] [lm] [node]}"
shift
methods=("$@")
[ ${#methods[@]} -gt 0 ] || methods=(ridge lm node)
program="$here/build/release/experiments/diffeoflow"
out="$here/results/fit_targets"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mkdir -p "$out"

run() {  # name, then fit flags
  local name="$1"
  shift
  # The targets time the fit alone: the certificate runs in eval, which
  # reports a violated verdict without stopping the experiment.
  local cmd=("$program" fit --shape Angle --data "$data" --out "$work/$name.model.json"
             --certify false "$@")
  echo "${cmd[*]#$here/}" > "$out/$name.command.txt"
  local start end
  start=$(date +%s.%N)
  "${cmd[@]}" | tee "$out/$name.fit.txt"
  end=$(date +%s.%N)
  python3 -c "print($end - $start)" > "$work/$name.wall"
  "$program" eval "$work/$name.model.json" --data "$data" --json "$out/$name.eval.json" --allow-unstable \
    | tee "$out/$name.eval.txt"
  python3 - "$work/$name.model.json" "$work/$name.wall" "$out/$name.fit.json" <<'PY'
import json, sys
model = json.load(open(sys.argv[1]))
prov = model["provenance"]
json.dump({"wall_seconds_end_to_end": float(open(sys.argv[2]).read().split()[-1]),
           "fit_seconds": prov["fit_seconds"], "fit_summary": {k: v for k, v in prov["fit_summary"].items() if k != "log"},
           "warm_start_summary": {k: v for k, v in prov.get("warm_start_summary", {}).items() if k != "log"},
           "config": prov["config"], "code_version": prov["code_version"], "machine": prov["machine"],
           "data_sha256": prov["data_sha256"], "created": prov["created"]},
          open(sys.argv[3], "w"), indent=1)
PY
}

for method in "${methods[@]}"; do
  case "$method" in
    ridge) run ridge --field rff --features 900 --width 60 --solver ridge --integrator euler --steps 1 --loss latent ;;
    lm) run lm --field rff --features 900 --width 60 --integrator rk4 --steps 4 --horizon 2 --loss velocity --solver lm --iterations 20 ;;
    node) run node --field mlp --integrator rk4 --steps 4 --horizon 2 --loss velocity --solver adam --epochs 5000 --learning-rate 1e-3 ;;
    *) echo "unknown method $method" >&2; exit 2 ;;
  esac
done
python3 "$here/scripts/fit_targets_table.py" "$out" > "$out/README.md.tmp" && mv "$out/README.md.tmp" "$out/README.md"
