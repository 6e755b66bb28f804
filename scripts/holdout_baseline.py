#!/usr/bin/env python3
"""A model-free reference for leave-one-out: each demo against the mean of the others, as Markdown.

    PYTHONPATH=build/release/python scripts/holdout_baseline.py DATA_DIR [SHAPE ...]

Per shape (default: the 26 single-pattern ones), each demonstration in turn
is scored, with the metrics `eval` reports, against a reproduction made
without it: the mean of the other demos, each resampled at the held-out
demo's fraction of its duration, shifted to the held-out demo's start by an
offset that falls linearly to zero at the end. No fitted system can be
told the held-out demo's timing, so this measures how far the demos differ
from each other where a model would have to interpolate between them; the
leave-one-out columns of a sweep (`holdout = leave_one_out`) are the
models' figures for the same task.
"""
import argparse
import sys

import numpy as np

import diffeoflow


def mean_of_others(demos, held_out):
    """The shifted mean of every demo but demos[held_out], at its time stamps."""
    reference = demos[held_out]
    phase = reference.t / reference.t[-1]
    others = []
    for index, demo in enumerate(demos):
        if index == held_out:
            continue
        at_phase = phase * demo.t[-1]
        others.append(np.column_stack([np.interp(at_phase, demo.t, demo.x[:, k])
                                       for k in range(demo.x.shape[1])]))
    mean = np.mean(others, axis=0)
    return mean + np.outer(1.0 - phase, reference.x[0] - mean[0])


def shape_row(demos, goal):
    """Mean RMSE and DTW per length over the held-out demos (the final distance is 0 by
    construction: every demo ends at the goal)."""
    scores = [diffeoflow.metrics.demo_metrics(demo.x, mean_of_others(demos, k), goal)
              for k, demo in enumerate(demos)]
    return [float(np.mean([s[key] for s in scores]))
            for key in ("rmse", "dtw_per_length")]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data_dir")
    parser.add_argument("shapes", nargs="*")
    args = parser.parse_args()
    try:
        print_table(args)
    except diffeoflow.InputError as error:
        sys.exit(f"holdout_baseline.py: {error}")


def print_table(args):
    """Reads every shape first, so that bad input prints no half table."""
    loaded = diffeoflow.lasa.load_shapes(args.shapes, args.data_dir)
    rows = [[demos.shape] + shape_row(demos.demos, np.asarray(demos.goal)) for demos in loaded]
    header = ["shape", "RMSE", "DTW/len"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join([row[0]] + [f"{v:.4f}" for v in row[1:]]) + " |")
    means = np.mean([row[1:] for row in rows], axis=0)
    print("| **mean** | " + " | ".join(f"{v:.4f}" for v in means) + " |")


if __name__ == "__main__":
    main()
