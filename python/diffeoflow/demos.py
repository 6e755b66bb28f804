"""Your own demonstrations as arrays, for `fit(demos=...)`, and as the CSV
file `diffeoflow fit --demos FILE` reads (the same bytes either way, so a fit
from arrays and the command line's fit of the saved file are the same fit).

A demonstration is one of
  (t, x) or (t, x, xdot)   t: (n,) times, x: (n, d) positions (or (n,) for
                           d = 1), xdot: velocities shaped like x;
  {"t": ..., "x": ..., "xdot": ...}   the same as a mapping (xdot optional);
  an object with attributes t and x (and x_dot or xdot), e.g. one of
                           diffeoflow.lasa.load(...).demos.
Every demonstration has the same d, and either all or none carry velocities.
Preprocessing (smoothing, velocities by differences, the goal, the
normalisation) is the fit's, set by its demos_* keys.
"""
from __future__ import annotations

import os
from typing import Any, List, Optional, Sequence, Tuple

import numpy as np

from . import _core

Samples = Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]


def _fields(demo: Any, k: int):
    if isinstance(demo, dict):
        unknown = set(demo) - {"t", "x", "xdot"}
        if unknown or "t" not in demo or "x" not in demo:
            raise _core.InputError(f"demos[{k}]: expected the keys t, x and optionally xdot, got "
                                   f"{sorted(demo)}")
        return demo["t"], demo["x"], demo.get("xdot")
    if isinstance(demo, (tuple, list)):
        if len(demo) not in (2, 3):
            raise _core.InputError(f"demos[{k}]: expected (t, x) or (t, x, xdot), got {len(demo)} items")
        return demo[0], demo[1], demo[2] if len(demo) == 3 else None
    if hasattr(demo, "t") and hasattr(demo, "x"):
        xdot = getattr(demo, "x_dot", getattr(demo, "xdot", None))
        return demo.t, demo.x, xdot
    raise _core.InputError(f"demos[{k}]: expected (t, x), (t, x, xdot), a dict or an object with t and x, "
                           f"got {type(demo).__name__}")


def _array(value: Any, what: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise _core.InputError(f"{what}: expected numbers") from None
    if not np.all(np.isfinite(array)):
        row = int(np.argwhere(~np.isfinite(array))[0][0])
        raise _core.InputError(f"{what}: not a finite number at row {row}")
    return array


def check(demos: Sequence[Any]) -> List[Samples]:
    """The demonstrations as (t (n,), x (n, d), xdot (n, d) or None) float
    arrays, or InputError naming the demo and what is wrong with it (the
    fit checks the rest: time increasing, at least 2 samples, the goal)."""
    if isinstance(demos, (str, bytes, os.PathLike)) or not isinstance(demos, Sequence) or len(demos) == 0:
        raise _core.InputError("demos: expected a non-empty list of demonstrations (or a file name)")
    checked: List[Samples] = []
    dim = None
    with_velocities = None
    for k, demo in enumerate(demos):
        t, x, xdot = _fields(demo, k)
        t = _array(t, f"demos[{k}].t")
        x = _array(x, f"demos[{k}].x")
        if x.ndim == 1:
            x = x[:, None]
        if t.ndim != 1 or x.ndim != 2 or x.shape[0] != t.shape[0]:
            raise _core.InputError(f"demos[{k}]: t has shape {t.shape} and x {x.shape}; expected (n,) and "
                                   f"(n, d), one row per time")
        if dim is None:
            dim = x.shape[1]
        elif x.shape[1] != dim:
            raise _core.InputError(f"demos[{k}]: d = {x.shape[1]}, but demos[0] has d = {dim}")
        if xdot is not None:
            xdot = _array(xdot, f"demos[{k}].xdot")
            if xdot.ndim == 1:
                xdot = xdot[:, None]
            if xdot.shape != x.shape:
                raise _core.InputError(f"demos[{k}]: xdot has shape {xdot.shape}, expected x's {x.shape}")
        if with_velocities is None:
            with_velocities = xdot is not None
        elif with_velocities != (xdot is not None):
            raise _core.InputError(f"demos[{k}]: {'has' if xdot is not None else 'has no'} xdot, unlike "
                                   f"demos[0]; give velocities for every demo or for none")
        checked.append((t, x, xdot))
    return checked


def to_csv(demos: Sequence[Any]) -> str:
    """The CSV text of a demonstration file (demo,t,x1..xd[,xdot1..xdotd]),
    every number written so that it reads back exactly."""
    checked = check(demos)
    dim = checked[0][1].shape[1]
    header = ["demo", "t"] + [f"x{c + 1}" for c in range(dim)]
    if checked[0][2] is not None:
        header += [f"xdot{c + 1}" for c in range(dim)]
    lines = [",".join(header)]
    for k, (t, x, xdot) in enumerate(checked):
        columns = [t[:, None], x] + ([xdot] if xdot is not None else [])
        for row in np.hstack(columns).tolist():
            lines.append(f"{k}," + ",".join(repr(value) for value in row))
    return "\n".join(lines) + "\n"


def save(path, demos: Sequence[Any]) -> None:
    """Writes the demonstrations as a CSV file for `diffeoflow fit --demos`."""
    path = os.fspath(path)
    if os.path.lexists(path) and not os.path.isfile(path):
        raise _core.InputError(f"{path}: not a regular file")
    text = to_csv(demos)
    temporary = path + ".tmp"
    with open(temporary, "w", encoding="ascii") as handle:
        handle.write(text)
    os.replace(temporary, path)
