#!/usr/bin/env python3
"""Summarise a sweep's table.csv by one grid key, as Markdown on stdout.

    scripts/study_summary.py DIR/table.csv --by barrier_weight [--baseline 0]
    scripts/study_summary.py DIR/table.csv --by field,barrier_weight,barrier_rounds \
        [--baseline rff,0,] [--shapes A,B,...]

With several keys, a group is their values joined by commas (an empty cell,
e.g. a key that a row's code version did not have, stays empty), and so is
--baseline. --shapes keeps only those shapes; "single" and "multi" are the
26 single-pattern and the 4 multi-pattern LASA shapes.

Per value of the key: points, mean RMSE, mean DTW per length, mean swept
error area, mean final distance, mean velocity RMSE on the training points
and the largest speed ratio (max |f| there over the largest demonstrated
speed; nan for code versions that did not record them), the smallest min
det J and how many rows have min det J <= 0, the verdict counts, mean fit
time, mean time per solver iteration (solver_seconds / fit_iterations: an
LM iteration, an Adam epoch, the ridge's one solve) and the mean f(x) query
time the evaluation measured. When rows have leave-one-out results
(holdout = leave_one_out), a second table: per value, the mean training and
held-out RMSE over those rows, their ratio of means and mean per-shape
ratio, and the held-out DTW per length and final distance. With --baseline: per shape, the RMSE of each
other value relative to the baseline's, with the mean ratio, the ratio of
the means and the worst shape. Rows that failed are counted and left out of
the means.
"""
import argparse
import collections
import csv
import statistics
import sys

MULTI = {"Multi_Models_1", "Multi_Models_2", "Multi_Models_3", "Multi_Models_4"}


def number(row, column):
    try:
        return float(row[column])
    except (KeyError, ValueError):
        return float("nan")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("table")
    parser.add_argument("--by", required=True, help="the grid key(s) to group by, comma separated")
    parser.add_argument("--baseline", help="the value of --by to compare against")
    parser.add_argument("--shapes", help="keep only these shapes (comma separated), or single, multi")
    args = parser.parse_args()

    with open(args.table, newline="") as handle:
        rows = list(csv.DictReader(handle))
    keys = args.by.split(",")
    if args.shapes == "single":
        rows = [row for row in rows if row["shape"] not in MULTI]
    elif args.shapes == "multi":
        rows = [row for row in rows if row["shape"] in MULTI]
    elif args.shapes:
        wanted = set(args.shapes.split(","))
        rows = [row for row in rows if row["shape"] in wanted]
    missing = [key for key in keys if not rows or key not in rows[0]]
    if not rows or missing:
        sys.exit(f"{args.table}: no rows, or no column {', '.join(missing)}")
    groups = collections.OrderedDict()
    for row in rows:
        groups.setdefault(",".join(row[key] for key in keys), []).append(row)

    print(f"| {args.by} | points | failed | mean RMSE | mean DTW/length | mean swept area "
          "| mean final distance | mean velocity RMSE | largest speed ratio | smallest min det J "
          "| rows with min det J <= 0 | certified | checked | violated | mean fit s | s/iteration "
          "| query us |")
    print("|---" * 17 + "|")
    for value, group in groups.items():
        ok = [row for row in group if row["status"] == "ok"]
        verdicts = collections.Counter(row["verdict"] for row in ok)
        dets = [number(row, "min_det_J") for row in ok]

        def mean(column):
            return statistics.fmean(number(row, column) for row in ok) if ok else float("nan")

        speed_ratios = [number(row, "speed_ratio") for row in ok]
        speed_ratios = [value for value in speed_ratios if value == value]
        largest_speed_ratio = max(speed_ratios) if speed_ratios else float("nan")
        per_iteration = (statistics.fmean(number(row, "solver_seconds") /
                                          max(1.0, number(row, "fit_iterations")) for row in ok)
                         if ok else float("nan"))
        print(f"| {value} | {len(group)} | {len(group) - len(ok)} | {mean('rmse'):.4g} "
              f"| {mean('dtw_per_length'):.4g} | {mean('swept_error_area'):.4g} "
              f"| {mean('final_distance'):.4g} | {mean('velocity_rmse'):.4g} "
              f"| {largest_speed_ratio:.4g} "
              f"| {min(dets) if dets else float('nan'):.4g} | {sum(d <= 0 for d in dets)} "
              f"| {verdicts['certified']} | {verdicts['checked']} | {verdicts['violated']} "
              f"| {mean('fit_seconds'):.3g} | {per_iteration:.3g} "
              f"| {mean('query_microseconds'):.3g} |")

    held_out = collections.OrderedDict()
    for value, group in groups.items():
        with_holdout = [row for row in group if row["status"] == "ok" and
                        number(row, "holdout_rmse") == number(row, "holdout_rmse")]
        if with_holdout:
            held_out[value] = with_holdout
    if held_out:
        print()
        print(f"| {args.by} | points with leave-one-out | mean training RMSE | mean leave-one-out RMSE "
              "| ratio of means | mean per-shape ratio | leave-one-out DTW/length "
              "| leave-one-out final distance |")
        print("|---" * 8 + "|")
        for value, group in held_out.items():
            def mean_of(column):
                return statistics.fmean(number(row, column) for row in group)
            per_shape = statistics.fmean(number(row, "holdout_rmse") / number(row, "rmse") for row in group)
            print(f"| {value} | {len(group)} | {mean_of('rmse'):.4g} | {mean_of('holdout_rmse'):.4g} "
                  f"| {mean_of('holdout_rmse') / mean_of('rmse'):.3g} | {per_shape:.3g} "
                  f"| {mean_of('holdout_dtw_per_length'):.4g} | {mean_of('holdout_final_distance'):.4g} |")

    if args.baseline is None:
        return
    if args.baseline not in groups:
        sys.exit(f"{args.table}: no rows with {args.by} = {args.baseline}")
    base = {row["shape"]: number(row, "rmse") for row in groups[args.baseline]
            if row["status"] == "ok"}
    for value, group in groups.items():
        if value == args.baseline:
            continue
        ratios = {row["shape"]: number(row, "rmse") / base[row["shape"]]
                  for row in group if row["status"] == "ok" and row["shape"] in base}
        if not ratios:
            continue
        paired = list(ratios)
        mean_base = statistics.fmean(base[shape] for shape in paired)
        mean_value = statistics.fmean(base[shape] * ratios[shape] for shape in paired)
        worst = max(ratios, key=ratios.get)
        print()
        print(f"{args.by} = {value} against {args.baseline}, {len(paired)} shapes: mean RMSE "
              f"{mean_value:.4g} vs {mean_base:.4g} (ratio of means {mean_value / mean_base:.4f}); "
              f"mean per-shape ratio {statistics.fmean(ratios.values()):.4f}; worst shape "
              f"{worst} ({ratios[worst]:.4f}).")


if __name__ == "__main__":
    main()
