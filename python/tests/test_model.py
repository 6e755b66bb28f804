import json
import os
import subprocess

import numpy as np
import pytest

import diffeoflow
from conftest import SMALL_KEYS, cli


def test_the_python_fit_is_the_command_line_fit(synthetic_model, cli_model_path, points):
    cli_model = diffeoflow.load(cli_model_path)
    ours, theirs = synthetic_model.to_dict(), json.loads(cli_model_path.read_text())
    for part in ("field", "flow", "latent", "goal", "normalisation"):
        assert ours[part] == theirs[part], part
    assert ours["provenance"]["config"] == theirs["provenance"]["config"]
    np.testing.assert_array_equal(synthetic_model.velocity(points), cli_model.velocity(points))


def test_with_lapack_the_python_and_command_line_fits_agree_to_rounding(tmp_path, points):
    keys = dict(SMALL_KEYS, dense_linear_algebra="lapack")
    ours = diffeoflow.fit(shape="synthetic", **keys)
    out = tmp_path / "lapack.json"
    args = [cli(), "fit", "--shape", "synthetic", "--out", str(out)]
    for key, value in keys.items():
        args += ["--" + key.replace("_", "-"), str(value)]
    subprocess.run(args, check=True, capture_output=True, text=True)
    # 10 LM iterations from the same start; each solve's rounding differs.
    np.testing.assert_allclose(ours.velocity(points), diffeoflow.load(out).velocity(points), rtol=1e-9,
                               atol=1e-12)


def expected_velocity(model, points):
    """-s J^-1 A e from the latent map, A and the latent rate (s = 1 without it)."""
    z, J = model._core.latent(points, True, None)
    e = z - model.latent(model.goal)
    s = np.ones(len(points))
    if model.latent_rate is not None:
        c, rho = model.latent_rate
        assert c > 0 and rho > 0
        s += c * np.exp(-np.sum(e**2, axis=1) / (2 * rho**2))
    A = model.latent_matrix
    return np.stack([-s[i] * np.linalg.solve(J[i], A @ e[i]) for i in range(len(points))])


def test_velocity_is_the_natural_gradient_system(synthetic_model, points):
    assert synthetic_model.latent_rate is not None  # the plain fit learns the latent rate
    np.testing.assert_allclose(synthetic_model.velocity(points), expected_velocity(synthetic_model, points),
                               rtol=1e-10, atol=1e-12)


def test_without_the_latent_rate_the_velocity_is_the_plain_natural_gradient(points):
    model = diffeoflow.fit("synthetic", **{**SMALL_KEYS, "latent_rate": "constant"})
    assert model.latent_rate is None
    np.testing.assert_allclose(model.velocity(points), expected_velocity(model, points), rtol=1e-10, atol=1e-12)


def test_jacobian_matches_central_differences_of_the_latent_map(synthetic_model, points):
    h = 1e-6
    J = synthetic_model.jacobian(points)
    for b in range(2):
        step = np.zeros(2)
        step[b] = h
        column = (synthetic_model.latent(points + step) - synthetic_model.latent(points - step)) / (2 * h)
        # Central differences of a smooth map: error O(h^2) plus rounding O(eps / h).
        np.testing.assert_allclose(J[:, :, b], column, rtol=0, atol=1e-7)


def test_results_do_not_depend_on_the_thread_count(synthetic_model, points):
    one = synthetic_model.velocity(points, threads=1)
    np.testing.assert_array_equal(one, synthetic_model.velocity(points, threads=2))
    np.testing.assert_array_equal(synthetic_model.latent(points, threads=1),
                                  synthetic_model.latent(points, threads=2))


def test_a_single_point_gives_a_single_result(synthetic_model, points):
    f = synthetic_model.velocity(points[3])
    assert f.shape == (2,)
    np.testing.assert_array_equal(f, synthetic_model.velocity(points)[3])
    assert synthetic_model.jacobian(points[3]).shape == (2, 2)


def test_bad_point_arrays_are_refused_with_their_shape(synthetic_model):
    with pytest.raises(diffeoflow.InputError, match="got 3 columns"):
        synthetic_model.velocity(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="needs 2 coordinates"):
        synthetic_model.velocity(np.zeros(5))
    with pytest.raises(diffeoflow.InputError, match="threads"):
        synthetic_model.velocity(np.zeros((4, 2)), threads=0)


def test_the_rollout_starts_at_x0_and_converges_to_the_goal(synthetic_model):
    x0 = np.array([0.4, -0.3])
    t = np.linspace(0.0, 30.0, 61)
    path = synthetic_model.rollout(x0, t)
    assert path.shape == (61, 2)
    np.testing.assert_allclose(path[0], x0, atol=1e-9)
    assert np.linalg.norm(path[-1] - synthetic_model.goal) < 1e-3
    with pytest.raises(diffeoflow.InputError, match="non-decreasing"):
        synthetic_model.rollout(x0, [0.0, 2.0, 1.0])


def test_certify_gives_the_certificate_the_fit_stored(synthetic_model):
    stored = synthetic_model.provenance["certificate"]
    certificate = synthetic_model.certify(resolution=11)
    assert certificate.verdict in ("certified", "checked")
    assert certificate.verdict == stored["verdict"]
    assert certificate.min_det_J == stored["min_det_J"]
    assert certificate.report.startswith(certificate.verdict_line)
    with pytest.raises(diffeoflow.InputError):
        synthetic_model.certify(resolution=1)
    with pytest.raises(diffeoflow.InputError, match="resolution: expected an integer"):
        synthetic_model.certify(resolution=11.5)


def test_save_then_load_gives_the_same_system(synthetic_model, tmp_path, points):
    path = tmp_path / "model.json"
    synthetic_model.save(path)
    again = diffeoflow.load(path)
    np.testing.assert_array_equal(again.velocity(points), synthetic_model.velocity(points))
    with pytest.raises(diffeoflow.InputError, match="is a directory"):
        synthetic_model.save(tmp_path)
    with pytest.raises(diffeoflow.InputError):
        diffeoflow.load(tmp_path / "missing.json")


def test_fit_keys_are_checked_by_the_key_table():
    with pytest.raises(diffeoflow.InputError, match="features"):
        diffeoflow.fit(shape="synthetic", features="many")
    with pytest.raises(diffeoflow.InputError, match="no_such_key"):
        diffeoflow.fit(shape="synthetic", no_such_key=1)
    with pytest.raises(diffeoflow.InputError, match="horizon"):
        diffeoflow.fit(shape="synthetic", horizon=float("nan"))
    assert "features" in diffeoflow.fit_keys()


def test_the_model_records_the_code_version(synthetic_model):
    assert synthetic_model.provenance["code_version"] == diffeoflow.code_version


def test_progress_reports_stages_and_iterations_and_can_stop_the_fit():
    reports = []
    diffeoflow.fit(shape="synthetic", progress=reports.append, **dict(SMALL_KEYS, iterations=3))
    stages = [r["stage"] for r in reports]
    # Barrier refinement's check is the certificate, so no separate stage.
    assert stages[0] == "warm_start" and "solver" in stages and stages[-1] == "checks"
    iterations = [r["iteration"] for r in reports if r["stage"] == "solver"]
    assert max(iterations) >= 1

    def stop_after_first_iteration(info):
        return not (info["stage"] == "solver" and info["iteration"] >= 1)

    with pytest.raises(diffeoflow.FitStopped):
        diffeoflow.fit(shape="synthetic", progress=stop_after_first_iteration, **SMALL_KEYS)


def test_an_exception_in_progress_stops_the_fit_and_is_raised():
    def interrupt(info):
        if info["stage"] == "solver" and info["iteration"] >= 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        diffeoflow.fit(shape="synthetic", progress=interrupt, **SMALL_KEYS)


def test_ctrl_c_stops_a_running_fit_with_keyboard_interrupt():
    import signal
    import threading

    # SIGINT arrives while the C++ fit runs without the GIL; the next
    # iteration's check turns it into KeyboardInterrupt. Without the check
    # the 20000 Adam epochs would run to the end and the test fail.
    timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            diffeoflow.fit(shape="synthetic", solver="adam", epochs=20000, certify=False,
                           features=100, width=10.0, threads=1)
    finally:
        timer.cancel()
