#!/usr/bin/env python3
"""Demonstration files for results/own_data (Python standard library only).

  own_data_example.py warp OUT.csv
      A synthetic warp of a stable linear system in 3-D, in "user units"
      (millimetres around an offset): zdot = -A z, A = diag(1, 1.4, 0.8),
      pulled back through three shears (each a diffeomorphism of R^3 with
      a closed-form inverse),
        u = (y1, y2 + a sin(b y1), y3),  v = (u1 + c sin(k u2), u2, u3),
        z = (v1, v2, v3 + e sin(g v1) cos(g v2)),  y = x - x*,
      x(t) = phi^-1(exp(-A t) z0) from 7 latent starts, 150 samples each,
      t_j = 0.06 j; written as x_file = 200 x + (400, -150, 80).

  own_data_example.py lift DATA.csv OUT.csv
      A 3-D lift of a LASA shape: DATA.csv is `diffeoflow data --shape S
      --csv DATA.csv` (demo,index,t,x1,x2,xdot1,xdot2, normalised); OUT.csv
      has x3 = 0.25 sin(3 x1) cos(2 x2) + 0.2 x1 x2, all three coordinates
      in "millimetres" (x 100). LASA's licence forbids redistributing the
      data, so OUT.csv must not be committed (the script writes it where it
      is told; results/own_data/README.md uses a temporary folder).

Both files have the header demo,t,x1,x2,x3 and no velocities: the fit takes
forward differences (demos_velocities = auto).
"""
import csv
import math
import sys

A, B, C, K, E, G = 0.15, 5.0, 0.1, 4.0, 0.1, 4.0
GOAL = (0.05, -0.1, 0.02)
LAMBDA = (1.0, 1.4, 0.8)
SCALE, OFFSET = 200.0, (400.0, -150.0, 80.0)


def warp_inverse(z):
    v3 = z[2] - E * math.sin(G * z[0]) * math.cos(G * z[1])
    u1 = z[0] - C * math.sin(K * z[1])
    y2 = z[1] - A * math.sin(B * u1)
    return (u1 + GOAL[0], y2 + GOAL[1], v3 + GOAL[2])


def warp(out_path):
    rows = []
    for i in range(7):
        polar, azimuth = 0.5 + 0.3 * i, 0.3 + 0.8 * i
        z0 = tuple(0.35 * c for c in (math.sin(polar) * math.cos(azimuth),
                                       math.sin(polar) * math.sin(azimuth), math.cos(polar)))
        for j in range(150):
            t = 0.06 * j
            x = warp_inverse(tuple(math.exp(-lam * t) * z for lam, z in zip(LAMBDA, z0)))
            rows.append([i, repr(t)] + [repr(SCALE * xc + o) for xc, o in zip(x, OFFSET)])
    write(out_path, rows)


def lift(data_path, out_path):
    rows = []
    with open(data_path, newline="") as f:
        reader = csv.DictReader(f)
        for row in reader:
            x1, x2 = float(row["x1"]), float(row["x2"])
            x3 = 0.25 * math.sin(3 * x1) * math.cos(2 * x2) + 0.2 * x1 * x2
            rows.append([int(row["demo"]), row["t"]] + [repr(100.0 * c) for c in (x1, x2, x3)])
    write(out_path, rows)


def write(path, rows):
    with open(path, "w", newline="") as f:
        out = csv.writer(f, lineterminator="\n")
        out.writerow(["demo", "t", "x1", "x2", "x3"])
        out.writerows(rows)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "warp":
        warp(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "lift":
        lift(sys.argv[2], sys.argv[3])
    else:
        sys.exit(__doc__)
