#!/usr/bin/env python3
"""Table and log-log plot of scripts/fit_scaling.sh's runs: per run the LM's
cost per iteration (evaluation, linear solves), the fit's wall time and peak
memory; per axis (N, m, K, threads) the exponent fitted by least squares to
log(cost) against log(axis value), next to the one the algorithm predicts:
  evaluation per iteration ~ N m K (sensitivities of every point through K
  steps, m features each), linear solves ~ N m^2 + m^3 (forming J^T J with
  P ~ d m columns, its Cholesky), memory ~ N m (the dense Jacobian).

    scripts/fit_scaling_table.py OUT/runs.csv --out OUT
"""
import argparse
import csv
import json
import math
import os

AXES = {"N": "points", "m": "features", "K": "steps", "threads": "threads"}
EXPECTED = {  # (evaluation, linear solves, memory) exponents
    "N": ("1", "1", "1"),
    "m": ("1", "2 to 3", "1"),
    "K": ("1", "0", "0"),
    "threads": ("-1 at best", "-1 at best", "0"),
}


def slope(xs, ys):
    lx = [math.log(x) for x in xs]
    ly = [math.log(y) for y in ys]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    sxx = sum((a - mx) ** 2 for a in lx)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sxx if sxx > 0 else float("nan")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    rows = []
    with open(args.runs) as f:
        for row in csv.DictReader(f):
            with open(row["model"]) as model_file:
                provenance = json.load(model_file)["provenance"]
            stages, summary = provenance["stage_seconds"], provenance["fit_summary"]
            iterations = max(int(summary["iterations"]), 1)
            row.update(
                iterations=iterations,
                evaluation=float(stages["solver_evaluation"]) / iterations,
                linear=float(stages["solver_linear"]) / iterations,
                memory=float(row["max_rss_kb"]) / 1024.0,
                parameters=int(summary["num_parameters"]),
                residuals=int(summary["num_residuals"]),
            )
            for key in ("points", "features", "steps", "threads"):
                row[key] = int(row[key])
            row["wall_seconds"] = float(row["wall_seconds"])
            rows.append(row)
    baseline = next(r for r in rows if r["axis"] == "N" and r["q"] == "4")

    lines = ["| axis | N | m | K | threads | residuals x parameters | LM iterations | evaluation s/iteration | "
             "linear solves s/iteration | fit wall s | peak memory MiB |", "|" + "---|" * 11]
    for r in rows:
        lines.append(f"| {r['axis']} | {r['points']} | {r['features']} | {r['steps']} | {r['threads']} | "
                     f"{r['residuals']} x {r['parameters']} | {r['iterations']} | {r['evaluation']:.3f} | "
                     f"{r['linear']:.3f} | {r['wall_seconds']:.1f} | {r['memory']:.0f} |")
    lines += ["", "| axis | fitted exponent: evaluation | expected | linear solves | expected | memory | expected |",
              "|" + "---|" * 7]
    series = {}
    for axis, column in AXES.items():
        members = [r for r in rows if r["axis"] == axis]
        if baseline not in members:
            members.append(baseline)
        members.sort(key=lambda r: r[column])
        series[axis] = members
        xs = [r[column] for r in members]
        fitted = [slope(xs, [r[key] for r in members]) for key in ("evaluation", "linear", "memory")]
        e = EXPECTED[axis]
        lines.append(f"| {axis} | {fitted[0]:.2f} | {e[0]} | {fitted[1]:.2f} | {e[1]} | {fitted[2]:.2f} | {e[2]} |")
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "table.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    figure, axes = plt.subplots(1, 4, figsize=(16, 4))
    for plot, (axis, column) in zip(axes, AXES.items()):
        xs = [r[column] for r in series[axis]]
        for key, label in (("evaluation", "evaluation"), ("linear", "linear solves")):
            plot.loglog(xs, [r[key] for r in series[axis]], "o-", label=label)
        plot.set_xlabel(axis)
        plot.set_ylabel("s per LM iteration")
        plot.grid(True, which="both", alpha=0.3)
        plot.legend()
    figure.tight_layout()
    figure.savefig(os.path.join(args.out, "scaling.png"), dpi=100)


if __name__ == "__main__":
    main()
