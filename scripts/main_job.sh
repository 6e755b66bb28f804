#!/usr/bin/env bash
# The main job: installs the dependencies, builds, then fits the default
# model to one shape and evaluates it.
# On LASA's Angle when the dataset is found (--data DIR as the first
# argument, else DIFFEOFLOW_DATA, else data/lasa), else on the embedded
# synthetic problem. Outputs go to out/ under the working directory.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
"$here/scripts/install_deps.sh"
# Its own build folder, so that the test build's settings stay untouched.
cmake -S "$here" -B "$here/build/main" -DCMAKE_BUILD_TYPE=Release \
  -DDIFFEOFLOW_BUILD_BENCHMARKS=OFF -DDIFFEOFLOW_BUILD_TESTS=OFF
cmake --build "$here/build/main" -j "$(nproc)" --target diffeoflow diffeoflow_python
# The program to /usr/local/bin, the Python package to the system
# interpreter's site folder (`/usr/bin/python3 -c "import diffeoflow"`).
cmake --install "$here/build/main"
program="$here/build/main/experiments/diffeoflow"

data_args=()
if [ "${1:-}" = "--data" ] && [ -n "${2:-}" ]; then data_args=(--data "$2"); fi
shape=synthetic
if "$program" data "${data_args[@]}" > /dev/null 2>&1; then shape=Angle; fi
echo "main job: fitting shape '$shape'"
mkdir -p out
"$program" fit --shape "$shape" "${data_args[@]}" --out "out/$shape.json"
"$program" eval "out/$shape.json" "${data_args[@]}" --json "out/$shape.eval.json" \
  --rollouts "out/$shape.rollouts.csv" --plot "out/$shape.png"
