#!/usr/bin/env python3
"""How fast the LASA demonstrations close in on their goal, as Markdown on stdout.

    PYTHONPATH=build/release/python scripts/approach_rate.py DATA_DIR [SHAPE ...]

Per shape (default: the 26 single-pattern ones), the demos' mean distance
to the goal and mean approach rate -(xdot . e) / |e|^2, e = x - x*, at 80,
90, 95 and 98% of each demo's samples, in normalised coordinates. A fitted
model's linearisation at x* has the spectrum of A, so near the goal its
rollouts close in at rates between A's eigenvalues; demos whose rate keeps
growing towards the goal arrive in finite time, which no such model can
follow to the end.
"""
import argparse
import sys

import numpy as np

import diffeoflow

FRACTIONS = (0.8, 0.9, 0.95, 0.98)


def approach_profile(demos, goal):
    """Mean over demos of (distance, rate) at each fraction of the samples."""
    distances, rates = [], []
    for demo in demos:
        error = demo.x - goal
        distance = np.linalg.norm(error, axis=1)
        rate = -np.sum(demo.x_dot * error, axis=1) / np.maximum(distance**2, np.finfo(float).tiny)
        last = len(demo.t) - 1
        picks = [int(f * last) for f in FRACTIONS]
        distances.append(distance[picks])
        rates.append(rate[picks])
    return np.mean(distances, axis=0), np.mean(rates, axis=0)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data_dir")
    parser.add_argument("shapes", nargs="*")
    args = parser.parse_args()
    try:
        print_table(args)
    except diffeoflow.InputError as error:
        sys.exit(f"approach_rate.py: {error}")


def print_table(args):
    """Reads every shape first, so that bad input prints no half table."""
    loaded = diffeoflow.lasa.load_shapes(args.shapes, args.data_dir)
    rows = []
    for demos in loaded:
        distance, rate = approach_profile(demos.demos, np.asarray(demos.goal))
        duration = np.mean([demo.t[-1] for demo in demos.demos])
        rows.append([demos.shape, f"{duration:.2f}"] + [f"{v:.3f}" for v in distance]
                    + [f"{v:.1f}" for v in rate])
    percents = [f"{round(100 * f)}%" for f in FRACTIONS]
    header = ["shape", "demo duration"] + [f"distance at {p}" for p in percents] \
        + [f"rate at {p}" for p in percents]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for cells in rows:
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
