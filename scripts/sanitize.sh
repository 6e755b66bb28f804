#!/usr/bin/env bash
# Builds the asan preset (-O1 -g with asserts, AddressSanitizer and
# UndefinedBehaviorSanitizer) and runs the test suite under it. Any report
# fails the run: ASan aborts on the first error, UBSan is made fatal here.
#
#   scripts/sanitize.sh [CTEST_ARGS...]     e.g. scripts/sanitize.sh -R hardening
#
# -O1 rather than Debug: unoptimised fits made the whole suite too slow to
# run. It is still several times slower than the Release run, so it is not
# part of CI (scripts/test.sh), which must stay fast.
#
# Without the Python package: a sanitized extension module would need the
# ASan runtime preloaded into an unsanitized interpreter. So pytest does
# not run here, and the CLI tests that draw a figure (they run
# `python -m diffeoflow.plot` from the build tree) are left out.
set -euo pipefail
cd "$(dirname "$0")/.."
cmake --preset asan -DDIFFEOFLOW_BUILD_TESTS=ON \
  ${DIFFEOFLOW_TEST_DATA:+-DDIFFEOFLOW_TEST_DATA="$DIFFEOFLOW_TEST_DATA"}
cmake --build --preset asan -j2
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}
ctest --preset asan -j2 --no-tests=error \
  -E 'FiguresCommandTest\.WritesEveryFigureAndTheSummary|EvalCommandTest\.(WritesTheCertificateAndAFigure|AViolatedModelFailsUnlessAllowedAndStillWritesItsFiles)' \
  "$@"
