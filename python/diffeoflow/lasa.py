"""The LASA handwriting shapes, loaded and preprocessed as `fit` does."""
from __future__ import annotations

import dataclasses
from typing import List, Optional, Sequence

import numpy as np

from . import _core


@dataclasses.dataclass(frozen=True)
class Demonstration:
    t: np.ndarray      # (n,) time stamps, t[0] = 0
    x: np.ndarray      # (n, d) positions, normalised coordinates
    x_dot: np.ndarray  # (n, d) velocities; the last row is zero


@dataclasses.dataclass(frozen=True)
class DemonstrationSet:
    shape: str
    source: str
    multi_pattern: bool
    dt: float
    demos: List[Demonstration]
    goal: np.ndarray                # (d,), the common last point
    normalisation_min: np.ndarray   # x_data = (x + 0.5) (max - min) + min
    normalisation_max: np.ndarray


def names() -> List[str]:
    """The 30 LASA shape names, then "synthetic"."""
    return list(_core.shape_names())


def load(name: str, data_dir: Optional[str] = None) -> DemonstrationSet:
    """One shape's demonstrations after the reference preprocessing; data_dir is
    the folder of LASA .mat files (else $DIFFEOFLOW_DATA)."""
    raw = _core.load_shape(name, None if data_dir is None else str(data_dir))
    demos = [Demonstration(t=d["t"], x=d["x"], x_dot=d["x_dot"]) for d in raw["demos"]]
    return DemonstrationSet(shape=raw["shape"], source=raw["source"],
                            multi_pattern=raw["multi_pattern"], dt=raw["dt"], demos=demos,
                            goal=raw["goal"], normalisation_min=raw["normalisation_min"],
                            normalisation_max=raw["normalisation_max"])


def load_shapes(shapes: Sequence[str] = (), data_dir: Optional[str] = None) -> List[DemonstrationSet]:
    """The named shapes, or with none named the 26 single-pattern LASA shapes,
    each as load() gives it; all are read before any is returned, so a bad
    name or folder raises before work on them starts."""
    if shapes:
        return [load(name, data_dir) for name in shapes]
    loaded = [load(name, data_dir) for name in names() if name != "synthetic"]
    return [shape for shape in loaded if not shape.multi_pattern]
