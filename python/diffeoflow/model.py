"""Fitted models: load, query, roll out, certify, save; and fit."""
from __future__ import annotations

import dataclasses
import json
import math
import os
import warnings
from typing import Any, Callable, Optional, Tuple

import numpy as np

from . import _core


@dataclasses.dataclass(frozen=True)
class Certificate:
    """The stability certificate of a model (the `certify` command's result).

    Only "certified" is a proof that d is a diffeomorphism (f globally
    defined, the goal globally asymptotically stable); "checked" means the
    grid check over the enlarged box passed without an analytic bound.
    """

    verdict: str                  # "certified" | "checked" | "violated"
    verdict_line: str
    min_det_J: float
    fraction_reaching_goal: float
    spurious_attractors: int
    bound_holds: bool
    lipschitz_bound: Optional[float]
    step_bound: Optional[float]
    grid_points: int
    report: str                   # the text `diffeoflow certify` prints
    details: dict                 # every field of the certificate's JSON form

    @property
    def violated(self) -> bool:
        return self.verdict == "violated"


def _certificate(core_certificate) -> Certificate:
    details = core_certificate.to_dict()
    return Certificate(verdict=details["verdict"], verdict_line=details["verdict_line"],
                       min_det_J=details["min_det_J"],
                       fraction_reaching_goal=details["fraction_reaching_goal"],
                       spurious_attractors=details["spurious_attractors"],
                       bound_holds=details["bound_holds"],
                       lipschitz_bound=details["lipschitz_bound"],
                       step_bound=details["step_bound"], grid_points=details["grid_points"],
                       report=core_certificate.report, details=details)


class Model:
    """A fitted model. Queries take an (n, d) array (one point per row) or one
    (d,) point, release the GIL and split the points over `threads` threads
    (default: by the number of points, up to the machine's cores); results do
    not depend on the thread count."""

    def __init__(self, core: _core.Model):
        self._core = core
        self._units = None  # (min, max - min), read on first use

    @property
    def dim(self) -> int:
        return self._core.dim

    @property
    def shape(self) -> str:
        return self._core.shape

    @property
    def goal(self) -> np.ndarray:
        return self._core.goal

    @property
    def latent_matrix(self) -> np.ndarray:
        """A, symmetric positive definite: the latent system is zdot = -s(z) A (z - z*)."""
        return self._core.latent_matrix

    @property
    def latent_rate(self) -> Optional[Tuple[float, float]]:
        """(c, rho) of the latent rate s(z) = 1 + c exp(-|z - z*|^2 / (2 rho^2)),
        or None when s = 1 (the fit key latent_rate = constant)."""
        return self._core.latent_rate

    @property
    def provenance(self) -> dict:
        """What the fit recorded: config, code version, data hash, solver summary, certificate."""
        return json.loads(self._core.to_json())["provenance"]

    def to_dict(self) -> dict:
        """The model file's JSON content."""
        return json.loads(self._core.to_json())

    def velocity(self, x, threads: Optional[int] = None) -> np.ndarray:
        """f(x). Raises NumericalError where J_d(x) is singular (the map folds)."""
        return self._core.velocity(x, threads)

    def _scale(self):
        if self._units is None:
            normalisation = self.to_dict()["normalisation"]
            low, high = np.asarray(normalisation["min"], float), np.asarray(normalisation["max"], float)
            self._units = (low, high - low)
        return self._units

    def to_model_units(self, x_data) -> np.ndarray:
        """Points in data units (your file's; for LASA the dataset's, shifted so
        the goal is the origin) in the model's normalised coordinates:
        x = (x_data - min) / (max - min) - 0.5."""
        low, span = self._scale()
        return (np.asarray(x_data, dtype=float) - low) / span - 0.5

    def to_data_units(self, x) -> np.ndarray:
        """The inverse of to_model_units."""
        low, span = self._scale()
        return (np.asarray(x, dtype=float) + 0.5) * span + low

    def velocity_in_data_units(self, x_data, threads: Optional[int] = None) -> np.ndarray:
        """f at points in data units, in data units per time unit (the chain
        rule through the normalisation: xdot_data = xdot (max - min))."""
        _, span = self._scale()
        return self.velocity(self.to_model_units(x_data), threads) * span

    def latent(self, x, threads: Optional[int] = None) -> np.ndarray:
        """z = d(x), the latent coordinates."""
        return self._core.latent(x, False, threads)

    def jacobian(self, x, threads: Optional[int] = None) -> np.ndarray:
        """J_d(x) = dd/dx: (n, d, d) with J[i, a, b] = dz_a/dx_b (or (d, d) for one point)."""
        return self._core.latent(x, True, threads)[1]

    def rollout(self, x0, t) -> np.ndarray:
        """The trajectory from x0 at the times t (>= 0, non-decreasing): (len(t), d).

        The closed form x(t) = d^-1(z* + exp(-A tau(t))(d(x0) - z*)) (tau = t
        without the latent rate), as `eval` reproduces the demonstrations; where d^-1 fails (the map folds) f is
        integrated by RK4 instead, with a RuntimeWarning.
        """
        path, method, failures = self._core.rollout(x0, np.asarray(t, dtype=float))
        if failures:
            warnings.warn("rollout: " + "; ".join(failures), RuntimeWarning, stacklevel=2)
        elif method != "closed-form":
            warnings.warn("rollout: d^-1 failed, f was integrated by RK4", RuntimeWarning,
                          stacklevel=2)
        return path

    def certify(self, box_scale: float = 3.0, resolution: int = 41, goal_tolerance: float = 1e-2,
                time_constants: float = 20.0, dt: float = 0.02, rollout: str = "auto",
                threads: int = 2) -> Certificate:
        """The certificate on the data box [-0.5, 0.5]^d enlarged box_scale times, as
        `diffeoflow certify` computes it (same defaults). Rollouts last time_constants
        / lambda_min(A), the slowest latent mode's time constant times time_constants."""
        options = _core.CertificateOptions()
        options.box_scale = float(box_scale)
        options.resolution = _integer("resolution", resolution)
        options.goal_tolerance = float(goal_tolerance)
        options.time_constants = float(time_constants)
        options.dt = float(dt)
        options.rollout = str(rollout)
        options.threads = _integer("threads", threads)
        return _certificate(self._core.certify(options))

    def save(self, path) -> None:
        """Writes the model file (atomically: the old file or the new one, never a part)."""
        self._core.save(str(path))

    def __repr__(self) -> str:
        return f"<diffeoflow.Model shape={self.shape!r} d={self.dim}>"


def _integer(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise _core.InputError(f"{name}: expected an integer, got {value!r}")
    return int(value)


def load(path) -> Model:
    """Reads a model file written by `diffeoflow fit` or Model.save."""
    return Model(_core.Model.load(str(path)))


def fit_keys() -> list:
    """Every key `fit` accepts (the command line's and TOML files' keys)."""
    return list(_core.fit_keys())


def _key_text(key: str, value: Any) -> str:
    """A Python value as the text the key table parses (as a TOML value is)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value):
            raise _core.InputError(f"key '{key}': expected a finite number, got {value!r}")
        return repr(float(value))
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)):
        return ",".join(_key_text(key, item) for item in value)
    raise _core.InputError(f"key '{key}': unsupported value {value!r} of type {type(value).__name__}")


def fit(shape: Optional[str] = None, demos=None, data_dir=None, allow_unstable: bool = False,
        progress: Optional[Callable[[dict], Optional[bool]]] = None, **keys) -> Model:
    """Fits a model, as `diffeoflow fit` does with the same keys.

    shape: a LASA shape name or "synthetic"; data_dir: the LASA folder (else
    $DIFFEOFLOW_DATA). Or demos: your own demonstrations, a list of arrays
    (diffeoflow.demos: (t, x) or (t, x, xdot) pairs, dicts, or objects with t
    and x), or the name of a CSV or .npz file (the key `demos`), preprocessed
    by the demos_* keys; the model then works in the normalised units its
    normalisation records. Raises NumericalError when the solver fails, or when
    the certificate is violated unless allow_unstable is true (the command
    line's --allow-unstable).

    progress(info) is called as each stage starts ("warm_start", "solver",
    "checks", "certificate", "holdout") and after each solver iteration, with
    info = {"stage", "iteration", "cost", "elapsed_seconds"}; returning False
    stops the fit with FitStopped. Ctrl-C (KeyboardInterrupt) stops it at the
    next iteration or stage.
    """
    texts = {key: _key_text(key, value) for key, value in keys.items()}
    if shape is not None:
        texts["shape"] = str(shape)
    if data_dir is not None:
        texts["data"] = str(data_dir)
    demos_csv = None
    if isinstance(demos, (str, os.PathLike)):
        texts["demos"] = os.fspath(demos)
    elif demos is not None:
        from . import demos as demonstrations
        demos_csv = demonstrations.to_csv(demos)
    return Model(_core.fit(texts, demos_csv, bool(allow_unstable), progress))
