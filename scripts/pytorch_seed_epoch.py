#!/usr/bin/env python3
"""The PyTorch baseline of the speed issue: one full-batch Adam epoch of the
seed's velocity loss, written the way the seed's PyTorch code computes it
(float32, autograd through an RK4 flow), timed on this machine so that
BM_VelocityLossGradient_{Mlp,Rff} can be set beside it in the same run.

Per epoch, on LASA Angle (N = 1645 points, as `fit` preprocesses them):
  z = d(x), d the RK4 flow (K = 4 steps over T = 2) of the field V,
  J = dd/dx per point, one row per output by autograd.grad of the summed
  output with create_graph (points are independent, so the sum's gradient
  is every point's row at once),
  f = -J^-1 (z - d(x*))   (A = I),
  loss = mean |xdot - f|^2, loss.backward(), one Adam step (lr 1e-3).
V: the NODE [2, 50, 50, 2] with ELU, or RFF (m = 900, l = 60:
V(s) = W^T sqrt(2/m) cos(alpha s + beta), alpha ~ N(0, 2 l I)).

Needs Debian's python3-torch (not a dependency of diffeoflow):
    DIFFEOFLOW_DATA=DIR PYTHONPATH=build/release/python \\
        /usr/bin/python3 scripts/pytorch_seed_epoch.py --field mlp --threads 1
Prints the median epoch time over --epochs epochs after --warmup.
"""
import argparse
import math
import os
import statistics
import sys
import time

import numpy as np
import torch
from torch import nn

import diffeoflow


class Mlp(nn.Module):
    def __init__(self):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(2, 50), nn.ELU(), nn.Linear(50, 50), nn.ELU(), nn.Linear(50, 2))

    def forward(self, s):
        return self.net(s)


class Rff(nn.Module):
    def __init__(self, m=900, l=60.0):
        super().__init__()
        generator = torch.Generator().manual_seed(1)
        self.register_buffer("alpha", torch.randn(m, 2, generator=generator) * math.sqrt(2.0 * l))
        self.register_buffer("beta", torch.rand(m, generator=generator) * 2.0 * math.pi)
        self.weights = nn.Parameter(torch.zeros(m, 2))
        self.scale = math.sqrt(2.0 / m)

    def forward(self, s):
        return (self.scale * torch.cos(s @ self.alpha.T + self.beta)) @ self.weights


def flow(field, x, steps=4, horizon=2.0):
    h = horizon / steps
    for _ in range(steps):
        k1 = field(x)
        k2 = field(x + 0.5 * h * k1)
        k3 = field(x + 0.5 * h * k2)
        k4 = field(x + h * k3)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--field", choices=["mlp", "rff"], default="mlp")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(1)

    demos = diffeoflow.lasa.load("Angle", os.environ.get("DIFFEOFLOW_DATA"))
    x = torch.from_numpy(np.concatenate([d.x for d in demos.demos])).float()
    x_dot = torch.from_numpy(np.concatenate([d.x_dot for d in demos.demos])).float()
    goal = torch.tensor(demos.goal, dtype=torch.float32).reshape(1, 2)

    field = Mlp() if args.field == "mlp" else Rff()
    optimiser = torch.optim.Adam(field.parameters(), lr=1e-3)
    def epoch():
        optimiser.zero_grad()
        x_in = x.clone().requires_grad_(True)
        z = flow(field, x_in)
        rows = [torch.autograd.grad(z[:, i].sum(), x_in, create_graph=True)[0] for i in range(2)]
        J = torch.stack(rows, dim=1)  # (N, 2, 2): J[n, i, :] = dz_i/dx
        f = -torch.linalg.solve(J, (z - flow(field, goal)).unsqueeze(-1)).squeeze(-1)
        loss = ((x_dot - f) ** 2).sum(dim=1).mean()
        loss.backward()
        optimiser.step()
        return loss.item()

    times = []
    for i in range(args.warmup + args.epochs):
        start = time.perf_counter()
        epoch()
        if i >= args.warmup:
            times.append(time.perf_counter() - start)
    print(f"pytorch {torch.__version__} field {args.field} threads {args.threads} N {x.shape[0]}: "
          f"median epoch {1e3 * statistics.median(times):.1f} ms over {len(times)} epochs "
          f"(min {1e3 * min(times):.1f}, max {1e3 * max(times):.1f})")


if __name__ == "__main__":
    sys.exit(main())
