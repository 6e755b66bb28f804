#!/usr/bin/env bash
# results/own_data: two 3-D demonstration files fitted with the plain `fit`,
# then certified and evaluated in the file's units.
#   (a) warp3d: a synthetic warp of a stable linear system (generated here);
#   (b) angle3d: LASA Angle lifted to 3-D (derived from LASA data: written to
#       a temporary folder only, never to the repository).
# Usage: DATA=/path/to/lasa scripts/own_data_example.sh
# Environment: BIN (the program, default build/release/experiments/diffeoflow),
# OUT (models and logs, default out/own_data), DATA (LASA folder; without it
# only (a) runs).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
bin=${BIN:-build/release/experiments/diffeoflow}
out=${OUT:-out/own_data}
mkdir -p "$out"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

run() {
  local name=$1 csv=$2
  shift 2
  echo "== $name ($csv) $*"
  # The plain fit: every solver key at its default (the arguments after the
  # file are data keys). A violated fit writes no model and exits 1; the log
  # keeps what it printed either way.
  if /usr/bin/time -f "fit wall %e s, max RSS %M kB" "$bin" fit --demos "$csv" "$@" --out "$out/$name.json" \
      >"$out/$name.fit.log" 2>&1; then
    grep -E "^fit:|^certified|^checked|^violated|model written|fit wall" "$out/$name.fit.log"
  else
    cat "$out/$name.fit.log"
    return 0
  fi
  "$bin" certify "$out/$name.json" --json "$out/$name.certificate.json" | tee "$out/$name.certify.log"
  "$bin" eval "$out/$name.json" --demos "$csv" --no-certify --json "$out/$name.eval.json" \
    | tee "$out/$name.eval.log"
}

python3 "$here/own_data_example.py" warp "$tmp/warp3d.csv"
run warp3d "$tmp/warp3d.csv"

if [[ -n "${DATA:-}" ]]; then
  "$bin" data --data "$DATA" --shape Angle --csv "$tmp/angle2d.csv" >/dev/null
  python3 "$here/own_data_example.py" lift "$tmp/angle2d.csv" "$tmp/angle3d.csv"
  # Its three coordinates share a unit and x3 spans under half of x1's
  # range: one scale for all keeps the shape (per coordinate stretches x3;
  # results/own_data/README.md has that fit too).
  run angle3d "$tmp/angle3d.csv" --demos-normalisation uniform
else
  echo "DATA not set: the LASA lift (b) is skipped"
fi
echo "program: $("$bin" --version) (the code version every model file records); checkout: $(git -C "$here/.." describe --always --dirty)"
