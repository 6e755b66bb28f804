#!/usr/bin/env python3
"""Turns results/fit_targets/*.{fit,eval}.json into the README table."""
import json
import os
import sys

folder = sys.argv[1]
rows = []
for name in ("ridge", "lm", "node"):
    fit_path = os.path.join(folder, name + ".fit.json")
    eval_path = os.path.join(folder, name + ".eval.json")
    if not (os.path.exists(fit_path) and os.path.exists(eval_path)):
        continue
    fit = json.load(open(fit_path))
    ev = json.load(open(eval_path))
    summary = fit["fit_summary"]
    rows.append((name, fit, ev, summary, open(os.path.join(folder, name + ".command.txt")).read().strip()))

print("# Fit targets on LASA Angle (N = 1645)\n")
print("Made by `scripts/fit_targets.sh DATA_DIR`; metrics in normalised units "
      "(docs/design.md §6.4), rollouts from each demo's first point.\n")
print("| method | wall time end to end [s] | solver time [s] | iterations | time / iteration [s] "
      "| termination | mean RMSE | mean DTW / length | mean final distance | velocity RMSE | f(x) query [us] |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
for name, fit, ev, s, _ in rows:
    m = ev["mean"]
    print(f"| {name} | {fit['wall_seconds_end_to_end']:.2f} | {s['wall_time_seconds']:.2f} | {s['iterations']} "
          f"| {s['time_per_iteration']:.3g} | {s['termination_type']} | {m['rmse']:.4g} | {m['dtw_per_length']:.4g} "
          f"| {m['final_distance']:.4g} | {ev['velocity_rmse'] if ev['velocity_rmse'] is not None else float('nan'):.4g} "
          f"| {ev['query_microseconds']:.3g} |")
print()
for name, fit, ev, s, command in rows:
    methods = ev.get("rollout_methods", [])
    integrated = sum(1 for x in methods if x != "closed-form")
    print(f"- **{name}**: `{command}`; code {fit['code_version']}, machine {fit['machine']['cpu_model']} "
          f"({fit['machine']['cpus']} cpus), {fit['created']}. Rollouts integrated from f (Newton inverse "
          f"failed): {integrated} of {len(methods)}.")

notes = os.path.join(folder, "notes.md")
if os.path.exists(notes):
    print()
    print(open(notes).read().rstrip())
