#!/usr/bin/env bash
# Installs the dependencies, builds the Release preset and runs every test,
# then a small study through a local Slurm (scripts/slurm_local.sh; root).
# The LASA tests read ../shared/lasa (or DIFFEOFLOW_TEST_DATA); they fail,
# never skip, when it is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh
cmake --preset release -DDIFFEOFLOW_BUILD_TESTS=ON -DDIFFEOFLOW_BUILD_BENCHMARKS=ON \
  ${DIFFEOFLOW_TEST_DATA:+-DDIFFEOFLOW_TEST_DATA="$DIFFEOFLOW_TEST_DATA"}
cmake --build --preset release -j "$(nproc)"
ctest --preset release -j "$(nproc)" --no-tests=error
# A study through a real single-node Slurm (job array + merge), checked
# against an unsharded run.
scripts/slurm_local.sh
