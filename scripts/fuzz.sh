#!/usr/bin/env bash
# Builds the libFuzzer targets (preset `fuzz`: clang, AddressSanitizer and
# UndefinedBehaviorSanitizer) and runs each for a fixed time on a seed
# corpus made from real files: the LASA .mat files, the committed study
# configs and point files, and model files fitted here. Prints executions
# and findings per target; crash inputs land in build/fuzz/findings/TARGET/.
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]    (default 300 s, all)
#
# DIFFEOFLOW_TEST_DATA=DIR names the LASA folder (default ../shared/lasa).
# The corpus and the findings stay in build/fuzz (the LASA files must never
# be committed). One job at a time: the targets run one after another.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-300}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(fuzz_mat_file fuzz_model_file fuzz_fit_config fuzz_study_file fuzz_point_file
  fuzz_demonstration_csv fuzz_demonstration_npz)
data=${DIFFEOFLOW_TEST_DATA:-$(pwd)/../shared/lasa}
build=build/fuzz

cmake --preset fuzz >/dev/null
cmake --build --preset fuzz -j2 --target "${targets[@]}"

corpus=$build/corpus
rm -rf "$corpus"
mkdir -p "$corpus"/{fuzz_mat_file,fuzz_model_file,fuzz_fit_config,fuzz_study_file,fuzz_point_file}
mkdir -p "$corpus"/{fuzz_demonstration_csv,fuzz_demonstration_npz}
cp "$data"/*.mat "$corpus/fuzz_mat_file/"
cp experiments/configs/*.toml "$corpus/fuzz_study_file/"
cp experiments/configs/*.toml "$corpus/fuzz_fit_config/"
points=(results/*/points/*.json)
cp "${points[@]:0:200}" "$corpus/fuzz_point_file/"
# Demonstration files: the synthetic 3-D warp as CSV, and the same rows as
# the .npz np.savez writes (Python's zipfile, as NumPy uses it; no NumPy).
python3 scripts/own_data_example.py warp "$corpus/fuzz_demonstration_csv/warp3d.csv"
python3 - "$corpus/fuzz_demonstration_csv/warp3d.csv" "$corpus/fuzz_demonstration_npz" <<'PY'
import csv, struct, sys, zipfile
rows = list(csv.DictReader(open(sys.argv[1])))[:300]
def npy(descr, shape, values, fmt):
    header = "{'descr': '%s', 'fortran_order': False, 'shape': (%s), }" % (
        descr, ", ".join(map(str, shape)) + ("," if len(shape) == 1 else ""))
    header += " " * (63 - (10 + len(header)) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + struct.pack("<%d%s" % (len(values), fmt), *values)
arrays = {"demo": npy("<i8", [len(rows)], [int(r["demo"]) for r in rows], "q"),
          "t": npy("<f8", [len(rows)], [float(r["t"]) for r in rows], "d"),
          "x": npy("<f8", [len(rows), 3], [float(r[c]) for r in rows for c in ("x1", "x2", "x3")], "d")}
for name, method in (("stored", zipfile.ZIP_STORED), ("deflated", zipfile.ZIP_DEFLATED)):
    with zipfile.ZipFile("%s/warp3d_%s.npz" % (sys.argv[2], name), "w", compression=method, allowZip64=True) as z:
        for key, data in arrays.items():
            with z.open(key + ".npy", "w", force_zip64=True) as f:
                f.write(data)
PY
# Model files of each field type, fitted by the release build when there is
# one (the fuzz build's program is slow under the sanitizers).
cli=build/release/experiments/diffeoflow
[ -x "$cli" ] || cli=$build/experiments/diffeoflow
if [ -x "$cli" ]; then
  fast="--solver ridge --loss latent --integrator euler --steps 1 --threads 1 --certify false"
  "$cli" fit --out "$corpus/fuzz_model_file/rff.json" $fast --features 20 >/dev/null
  "$cli" fit --out "$corpus/fuzz_model_file/igk.json" $fast --field igk --features 16 >/dev/null
  "$cli" fit --out "$corpus/fuzz_model_file/mlp.json" --field mlp --mlp-hidden 4,4 --iterations 1 \
    --threads 1 --certify false --barrier-weight 0 >/dev/null
fi

# A UBSan report is a finding, as an ASan one is.
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}
echo
printf '%-18s %8s %12s %10s %s\n' target seconds executions exec/s findings
for target in "${targets[@]}"; do
  findings=$build/findings/$target
  rm -rf "$findings" && mkdir -p "$findings"
  log=$build/$target.log
  set +e
  "$build/fuzz/$target" "$corpus/$target" -max_total_time="$seconds" -rss_limit_mb=2048 -timeout=20 \
    -max_len=1048576 -print_final_stats=1 -artifact_prefix="$findings/" >"$log" 2>&1
  set -e
  executions=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo '?')
  rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo '?')
  count=$(find "$findings" -type f | wc -l)
  printf '%-18s %8s %12s %10s %s\n' "$target" "$seconds" "$executions" "$rate" "$count"
done
