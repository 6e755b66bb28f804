"""Shared fixtures: one small fit of the embedded synthetic shape, made once
per session both through Python and through the command-line program."""
import os
import subprocess

import numpy as np
import pytest

import diffeoflow

# Small enough for a unit test: m = 100 RFF features, l = 10, 10 LM
# iterations, an 11 x 11 certificate grid. LM's dense algebra in Eigen: with
# OpenBLAS's LAPACK (the default where it is the system BLAS) the last digits
# of a fit depend on the process it runs in (OpenBLAS's code paths follow
# its buffers' addresses), so a fit in pytest and one in the command line
# agree only to rounding; Eigen's are the same bit for bit.
SMALL_KEYS = dict(features=100, width=10.0, iterations=10, threads=2, certify_resolution=11,
                  dense_linear_algebra="eigen")


def cli() -> str:
    path = os.environ.get("DIFFEOFLOW_CLI")
    if not path:
        raise RuntimeError("DIFFEOFLOW_CLI is not set (ctest sets it to the built program)")
    return path


def lasa_dir() -> str:
    path = os.environ.get("DIFFEOFLOW_DATA", "")
    if not os.path.isfile(os.path.join(path, "Angle.mat")):
        # The LASA tests fail rather than skip when the data is missing.
        raise RuntimeError(f"DIFFEOFLOW_DATA={path!r} does not hold the LASA .mat files")
    return path


@pytest.fixture(scope="session")
def synthetic_model():
    return diffeoflow.fit(shape="synthetic", **SMALL_KEYS)


@pytest.fixture(scope="session")
def cli_model_path(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "synthetic.json"
    args = [cli(), "fit", "--shape", "synthetic", "--out", str(out)]
    for key, value in SMALL_KEYS.items():
        args += ["--" + key.replace("_", "-"), str(value)]
    subprocess.run(args, check=True, capture_output=True, text=True)
    return out


@pytest.fixture()
def points():
    rng = np.random.default_rng(7)
    return rng.uniform(-0.6, 0.6, size=(50, 2))
