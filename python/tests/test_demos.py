"""Your own demonstrations from Python: arrays in, the same fit as the
command line's of the same data saved as a file, and one-line errors."""
import json
import subprocess

import numpy as np
import pytest

import diffeoflow
from conftest import cli

# A 3-D warp of a stable linear system: x(t) = phi^-1(exp(-A t) z0) with
# phi^-1(z) = (z1, z2 - 0.15 sin(5 z1), z3 + 0.1 sin(4 z1)) + goal, in "user
# units" (x 20 + offset) so that the normalisation has work to do.
GOAL = np.array([0.05, -0.1, 0.02])
RATES = np.array([1.0, 1.4, 0.8])
# Eigen's dense algebra, for the same bits in pytest and the CLI (conftest.py).
KEYS = dict(features=80, width=5.0, iterations=8, threads=2, collocation_points=5, barrier_check_points=11,
            certify_resolution=7, dense_linear_algebra="eigen")


def warp_demos(count=4, samples=50, dt=0.18):
    t = np.arange(samples) * dt
    demos = []
    for i in range(count):
        polar, azimuth = 0.6 + 0.4 * i, 0.4 + 1.1 * i
        z0 = 0.35 * np.array([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)])
        z = np.exp(-np.outer(t, RATES)) * z0
        x = np.column_stack([z[:, 0], z[:, 1] - 0.15 * np.sin(5 * z[:, 0]), z[:, 2] + 0.1 * np.sin(4 * z[:, 0])])
        demos.append((t, 20.0 * (x + GOAL) + np.array([100.0, -3.0, 7.0])))
    return demos


@pytest.fixture(scope="module")
def demos():
    return warp_demos()


@pytest.fixture(scope="module")
def model(demos):
    return diffeoflow.fit(demos=demos, **KEYS)


def test_a_fit_from_arrays_is_the_command_line_fit_of_the_saved_file(demos, model, tmp_path):
    csv = tmp_path / "warp.csv"
    diffeoflow.demos.save(csv, demos)
    out = tmp_path / "warp.json"
    args = [cli(), "fit", "--demos", str(csv), "--out", str(out)]
    for key, value in KEYS.items():
        args += ["--" + key.replace("_", "-"), str(value)]
    subprocess.run(args, check=True, capture_output=True, text=True)
    theirs = json.loads(out.read_text())
    ours = model.to_dict()
    for part in ("field", "flow", "latent", "goal", "normalisation"):
        assert ours[part] == theirs[part], part
    # The same bytes parsed: the data's hash is the file's.
    assert ours["provenance"]["data_sha256"] == theirs["provenance"]["data_sha256"]
    assert ours["provenance"]["config"]["demos"] == "<arrays>"
    points = np.random.default_rng(3).uniform(-0.5, 0.5, size=(40, 3))
    np.testing.assert_array_equal(model.velocity(points), diffeoflow.load(out).velocity(points))


def test_the_3d_model_reproduces_and_is_checked(demos, model):
    assert model.dim == 3
    certificate = model.certify(resolution=7)
    assert certificate.verdict in ("certified", "checked"), certificate.verdict_line
    assert certificate.grid_points == 7 ** 3
    # Every demo, mapped into the model's units, ends near the goal when
    # rolled out from its start.
    for t, x in demos:
        path = model.to_data_units(model.rollout(model.to_model_units(x[0]), t))
        assert np.linalg.norm(path[-1] - x[-1]) < 0.1 * 20.0  # a tenth of the unit box, in file units


def test_the_velocity_in_data_units_is_the_chain_rule_through_the_normalisation(demos, model):
    x_data = demos[0][1][::7]
    np.testing.assert_allclose(model.to_data_units(model.to_model_units(x_data)), x_data, rtol=1e-14)
    # Central differences of the map to model units give its (diagonal) Jacobian.
    h = 1e-4
    step = np.eye(3) * h
    jacobian = np.stack([(model.to_model_units(x_data[0] + step[c]) - model.to_model_units(x_data[0] - step[c]))
                         / (2 * h) for c in range(3)], axis=1)
    f_data = model.velocity_in_data_units(x_data)
    # Central differences of an affine map are exact up to rounding (h = 1e-4 in units of 20).
    np.testing.assert_allclose(np.linalg.solve(jacobian, model.velocity(model.to_model_units(x_data)).T).T,
                               f_data, rtol=1e-8)


def test_demos_in_every_accepted_form_give_the_same_text(demos):
    as_dicts = [{"t": t, "x": x} for t, x in demos]
    as_lists = [[t.tolist(), x.tolist()] for t, x in demos]
    assert diffeoflow.demos.to_csv(as_dicts) == diffeoflow.demos.to_csv(demos)
    assert diffeoflow.demos.to_csv(as_lists) == diffeoflow.demos.to_csv(demos)
    text = diffeoflow.demos.to_csv(demos[:1])
    assert text.splitlines()[0] == "demo,t,x1,x2,x3"
    assert float(text.splitlines()[2].split(",")[3]) == demos[0][1][1, 1]  # read back exactly


def test_bad_demos_get_one_line_naming_the_demo(demos):
    t, x = demos[1]
    cases = [
        ([], "non-empty list"),
        ([(t, x), (t, x[:, :2])], "demos[1]: d = 2, but demos[0] has d = 3"),
        ([(t, x), (t[:-1], x)], "demos[1]: t has shape"),
        ([(t, np.where(np.arange(len(t))[:, None] == 4, np.nan, x))], "demos[0].x: not a finite number at row 4"),
        ([(t, x, x), (t, x)], "demos[1]: has no xdot, unlike demos[0]"),
        ([(t, x, x[:, :1])], "demos[0]: xdot has shape"),
        ([{"t": t}], "demos[0]: expected the keys t, x"),
        ([(t,)], "demos[0]: expected (t, x) or (t, x, xdot)"),
        ([(t[::-1], x)], "time must increase"),
        ([(t[:1], x[:1])], "a single sample"),
    ]
    for bad, message in cases:
        with pytest.raises(diffeoflow.InputError) as error:
            diffeoflow.fit(demos=bad, **KEYS)
        assert message in str(error.value), (message, str(error.value))
        assert "\n" not in str(error.value)
    with pytest.raises(diffeoflow.InputError, match="'shape' and 'demos'"):
        diffeoflow.fit(shape="Angle", demos=demos, **KEYS)


def test_a_file_name_is_the_demos_key(demos, tmp_path):
    csv = tmp_path / "missing.csv"
    with pytest.raises(diffeoflow.InputError, match="missing.csv"):
        diffeoflow.fit(demos=csv, **KEYS)


def test_eval_plots_a_2d_model_of_your_own_file_with_its_demonstrations(tmp_path):
    t = np.arange(40) * 0.2
    demos = [(t, np.column_stack([np.exp(-t) * a, np.exp(-1.5 * t) * b]) + 3.0) for a, b in
             [(1.0, 0.5), (-0.8, 0.9), (0.3, -1.0)]]
    csv, model, figure = tmp_path / "mine.csv", tmp_path / "mine.json", tmp_path / "mine.svg"
    diffeoflow.demos.save(csv, demos)
    keys = ["--features", "60", "--width", "5", "--iterations", "5", "--certify-resolution", "9"]
    subprocess.run([cli(), "fit", "--demos", str(csv), "--out", str(model)] + keys, check=True,
                   capture_output=True, text=True)
    run = subprocess.run([cli(), "eval", str(model), "--demos", str(csv), "--no-certify", "--plot", str(figure)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    svg = figure.read_text()
    assert svg.startswith("<?xml") and svg.count("<path") > 10
