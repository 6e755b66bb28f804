"""The metrics `eval` reports, on arrays of points (one per row)."""
from __future__ import annotations

import numpy as np

from . import _core


def demo_metrics(reference, reproduction, goal) -> dict:
    """RMSE, DTW (and per length), swept error area and final distance of one
    time-aligned reproduction ((n, d) like the reference) against it."""
    return _core.demo_metrics(np.asarray(reference, dtype=float),
                              np.asarray(reproduction, dtype=float),
                              np.asarray(goal, dtype=float))
