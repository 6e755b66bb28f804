"""Your own 3-D demonstrations, from arrays to a controller:
fit, certify, plot the reproductions, and run the model in a 1 kHz loop.

    python3 python/examples/own_demos_3d.py [--out DIR] [--quick]

The demonstrations are a synthetic reaching motion in 3-D (a warp of a stable
linear system, in millimetres), as a recording of an end effector would give
them: per demo, times t (n,) in seconds and positions x (n, 3). Replace
`recorded_demos()` with your own arrays. --quick fits a small model (the test
suite runs it so); without it the fit is the plain `fit`, every key at its
default.
"""
import argparse
import os
import tempfile
import time

import numpy as np

import diffeoflow


def recorded_demos(count=5, samples=60, dt=0.15):
    """Five reaches to a goal at (250, -40, 120) mm."""
    t = np.arange(samples) * dt
    rates = np.array([1.0, 1.4, 0.8])
    demos = []
    for i in range(count):
        polar, azimuth = 0.6 + 0.35 * i, 0.4 + 0.9 * i
        z0 = 0.35 * np.array([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)])
        z = np.exp(-np.outer(t, rates)) * z0
        x = np.column_stack([z[:, 0], z[:, 1] - 0.15 * np.sin(5 * z[:, 0]),
                             z[:, 2] + 0.1 * np.sin(4 * z[:, 0]) * np.cos(4 * z[:, 1])])
        demos.append((t, 400.0 * x + np.array([250.0, -40.0, 120.0])))
    return demos


def report_progress(info):
    """Called by the fit per stage and solver iteration (returning False would stop it)."""
    if info["stage"] != "solver" or info["iteration"] % 5 == 0:
        print(f"  {info['stage']:12s} iteration {info['iteration']:3d}  cost {info['cost']:.4g}")


def control_loop(model, x0, seconds=2.0, rate_hz=1000):
    """Integrates xdot = f(x) at rate_hz as a controller would, one query per
    tick (explicit Euler on the commanded velocity), and times the queries."""
    dt = 1.0 / rate_hz
    x = np.array(x0, dtype=float)
    latencies = []
    for _ in range(int(seconds * rate_hz)):
        start = time.perf_counter()
        xdot = model.velocity_in_data_units(x, threads=1)
        latencies.append(time.perf_counter() - start)
        x = x + dt * xdot
    return x, np.array(latencies)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="folder for the model, the CSV and the figure [default: a temporary one]")
    parser.add_argument("--quick", action="store_true", help="a small fit (as the test suite runs it)")
    args = parser.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="diffeoflow_example_")
    os.makedirs(out, exist_ok=True)

    demos = recorded_demos()
    # The same data as a file, for the command line: diffeoflow fit --demos demos.csv
    diffeoflow.demos.save(os.path.join(out, "demos.csv"), demos)

    keys = dict(features=80, width=5.0, iterations=10, collocation_points=5, barrier_check_points=11,
                certify_resolution=7) if args.quick else {}
    started = time.perf_counter()
    model = diffeoflow.fit(demos=demos, progress=report_progress, **keys)
    print(f"fit: d = {model.dim}, {time.perf_counter() - started:.1f} s")

    certificate = model.certify(resolution=7 if args.quick else 21)
    print(certificate.verdict_line)

    rmse = []
    reproductions = []
    for t, x in demos:
        path = model.to_data_units(model.rollout(model.to_model_units(x[0]), t))
        reproductions.append(path)
        rmse.append(np.sqrt(np.mean(np.sum((path - x) ** 2, axis=1))))
    print(f"reproduction RMSE over the demos: {np.mean(rmse):.2f} mm (mean of {len(rmse)})")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    figure = plt.figure(figsize=(6, 5))
    axes = figure.add_subplot(projection="3d")
    for (t, x), path in zip(demos, reproductions):
        axes.plot(*x.T, color="0.6", linewidth=3)
        axes.plot(*path.T, color="tab:red", linewidth=1)
    goal = model.to_data_units(model.goal)
    axes.scatter(*goal, color="black", marker="*", s=80)
    axes.set_title("demonstrations (grey) and reproductions (red)")
    figure_path = os.path.join(out, "reproductions.png")
    figure.savefig(figure_path, dpi=80)
    print(f"figure written to {figure_path}")

    model_path = os.path.join(out, "model.json")
    model.save(model_path)
    print(f"model written to {model_path}")

    # A controller: one query per 1 ms tick, from a start no demo used.
    x0 = demos[0][1][0] + np.array([30.0, -20.0, 10.0])
    x, latencies = control_loop(diffeoflow.load(model_path), x0)
    print(f"1 kHz loop: {len(latencies)} queries, median {1e6 * np.median(latencies):.0f} us, "
          f"max {1e6 * latencies.max():.0f} us; distance to the goal after 2 s: "
          f"{np.linalg.norm(x - goal):.2f} mm (from {np.linalg.norm(x0 - goal):.2f} mm)")


if __name__ == "__main__":
    main()
