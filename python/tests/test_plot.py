"""diffeoflow.plot: the model figure and the study figures, through Python and
through the command-line program that runs the module. PNGs are decoded by
matplotlib.image and checked for pixels of the figure's colours; SVGs parsed
by xml.etree."""
import csv
import math
import os
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

import matplotlib.image
import numpy as np
import pytest

import diffeoflow
import diffeoflow.plot as plot
from conftest import cli

SMALL_STUDY = """save_models = true
name = "small"
shapes = ["synthetic"]
seeds = [1, 2]
solver = "ridge"
loss = "latent"
integrator = "euler"
steps = 1
threads = 1
certify_resolution = 11
[grid]
features = [20, 40]
"""


def pixels(path, colour, tolerance=0.12):
    """Pixels within `tolerance` of the hex colour in every channel."""
    image = matplotlib.image.imread(path)[:, :, :3]
    target = np.array([int(colour[k:k + 2], 16) / 255 for k in (1, 3, 5)])
    return int(np.all(np.abs(image - target) < tolerance, axis=2).sum())


def png_size(path):
    image = matplotlib.image.imread(path)
    return image.shape[1], image.shape[0]


def svg_size(path):
    root = ElementTree.parse(path).getroot()
    assert root.tag.endswith("svg")
    return root.get("width"), root.get("height")


def run_module(*args, env=None):
    return subprocess.run([sys.executable, "-m", "diffeoflow.plot", *map(str, args)], capture_output=True,
                          text=True, env=env)


def no_temporaries(folder):
    assert not [name for name in os.listdir(folder) if ".tmp-" in name]


@pytest.fixture(scope="module")
def reproductions(synthetic_model):
    demos = diffeoflow.lasa.load("synthetic")
    return demos, [synthetic_model.rollout(d.x[0], d.t) for d in demos.demos]


def test_no_method_colour_is_a_grey_like_the_demonstrations():
    # A method in a grey would be indistinguishable from the demonstrations
    # it is drawn over: every colour's channels must spread by more than 0.2.
    for colour in plot.PALETTE:
        channels = [int(colour[k:k + 2], 16) / 255 for k in (1, 3, 5)]
        assert max(channels) - min(channels) > 0.2, colour


def test_the_model_figure_is_drawn_to_png_and_svg(synthetic_model, reproductions, tmp_path):
    demos, rollouts = reproductions
    png, svg = tmp_path / "model.png", tmp_path / "model.svg"
    plot.model_figure(synthetic_model, demos, rollouts, png, plot.ModelFigureOptions(note="certificate: x"))
    plot.model_figure(synthetic_model, demos, rollouts, svg)
    assert png_size(png) == (760, 800)
    assert png.stat().st_size > 20000
    assert pixels(png, plot.REPRODUCTION_RED) > 500
    assert pixels(png, plot.STREAM_COLOUR, 0.06) > 500
    assert svg_size(svg) == ("760pt", "800pt")
    assert svg.stat().st_size > 20000
    no_temporaries(tmp_path)


def test_a_bad_model_figure_request_fails_before_any_computation(synthetic_model, reproductions, tmp_path):
    demos, rollouts = reproductions

    class Untouchable:
        def __getattr__(self, name):
            raise AssertionError("the model was queried")

    with pytest.raises(plot.PlotError, match=r"model\.gif: unknown figure format"):
        plot.model_figure(Untouchable(), demos, rollouts, tmp_path / "model.gif")
    (tmp_path / "folder.png").mkdir()
    with pytest.raises(plot.PlotError, match="not a regular file"):
        plot.model_figure(Untouchable(), demos, rollouts, tmp_path / "folder.png")
    with pytest.raises(plot.PlotError, match="one per demo"):
        plot.model_figure(synthetic_model, demos, rollouts[:-1], tmp_path / "short.png")
    assert sorted(os.listdir(tmp_path)) == ["folder.png"]


def test_the_module_command_line_reads_the_rollouts_eval_writes(cli_model_path, tmp_path):
    rollouts, out = tmp_path / "rollouts.csv", tmp_path / "model.svg"
    subprocess.run([cli(), "eval", str(cli_model_path), "--no-certify", "--rollouts", str(rollouts)],
                   check=True, capture_output=True)
    model = diffeoflow.load(cli_model_path)
    read = plot.read_rollouts_csv(rollouts)
    demos = diffeoflow.lasa.load("synthetic")
    assert len(read) == len(demos.demos)
    np.testing.assert_allclose(read[0], model.rollout(demos.demos[0].x[0], demos.demos[0].t), rtol=1e-12)
    done = run_module("model", cli_model_path, "--rollouts", rollouts, "--out", out, "--note", "n")
    assert done.returncode == 0, done.stderr
    svg_size(out)

    missing = run_module("model", cli_model_path, "--rollouts", tmp_path / "absent.csv", "--out",
                         tmp_path / "absent.png")
    assert missing.returncode == 1
    assert missing.stderr.count("\n") == 1 and "absent.csv" in missing.stderr, missing.stderr
    (tmp_path / "bad.csv").write_text("demo,index,t,x1,x2\n0,0,0,0.1\n")
    bad = run_module("model", cli_model_path, "--rollouts", tmp_path / "bad.csv", "--out", tmp_path / "bad.png")
    assert bad.returncode == 1 and "bad.csv:2" in bad.stderr, bad.stderr
    assert not (tmp_path / "absent.png").exists() and not (tmp_path / "bad.png").exists()


def test_without_matplotlib_one_line_says_what_to_install(cli_model_path, tmp_path):
    blocker = tmp_path / "blocker" / "matplotlib"
    blocker.mkdir(parents=True)
    (blocker / "__init__.py").write_text("raise ImportError('matplotlib is blocked by the test')\n")
    env = dict(os.environ, PYTHONPATH=f"{blocker.parent}:{os.environ.get('PYTHONPATH', '')}")
    check = run_module("check", env=env)
    assert check.returncode == 1
    assert check.stderr.count("\n") == 1 and "python3-matplotlib" in check.stderr, check.stderr
    out = tmp_path / "model.png"
    evaluated = subprocess.run([cli(), "eval", str(cli_model_path), "--no-certify", "--plot", str(out)],
                               capture_output=True, text=True, env=env)
    assert evaluated.returncode == 1
    assert evaluated.stderr.count("\n") == 1 and "python3-matplotlib" in evaluated.stderr, evaluated.stderr
    assert not out.exists()


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study")
    (folder / "study.toml").write_text(SMALL_STUDY)
    subprocess.run([cli(), "sweep", str(folder / "study.toml"), "--out", str(folder / "sweep")], check=True,
                   capture_output=True)
    return folder / "sweep"


def test_the_study_figures_and_summary(sweep_dir, tmp_path):
    report = plot.study_figures(sweep_dir, out_dir=tmp_path / "png", threads=2)
    assert report.method_keys == ["features"]
    assert report.methods == ["features=20", "features=40"]
    assert report.shapes == ["synthetic"] and report.ok_points == 4 and report.left_out_points == 0
    assert report.missing_models == []
    names = [os.path.basename(f) for f in report.files]
    assert names == ["rmse.png", "fit_time.png", "trajectories.png", "cost_vs_time.png", "summary.md"]
    blue, orange = plot.PALETTE[0], plot.PALETTE[1]
    for name in ("rmse.png", "fit_time.png"):
        path = tmp_path / "png" / name
        assert png_size(path) == (1000, 460), name
        assert pixels(path, blue, 0.05) > 100 and pixels(path, orange, 0.05) > 100, name
    grid = tmp_path / "png" / "trajectories.png"
    width, height = png_size(grid)
    assert width > 300 and height > 150
    assert pixels(grid, blue) > 100 and pixels(grid, orange) > 100 and pixels(grid, plot.DEMO_GREY, 0.05) > 100
    cost = tmp_path / "png" / "cost_vs_time.png"
    assert png_size(cost) == (380, 370)
    assert pixels(cost, blue, 0.08) > 30 and pixels(cost, orange, 0.08) > 30
    no_temporaries(tmp_path / "png")

    # The summary's means are the table's, averaged over the seeds.
    rows = list(csv.DictReader(open(sweep_dir / "table.csv")))
    summary = (tmp_path / "png" / "summary.md").read_text()
    for features in ("20", "40"):
        rmse = [float(r["rmse"]) for r in rows if r["features"] == features]
        line = next(l for l in summary.splitlines() if l.startswith(f"| features={features} |"))
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[1:3] == ["1", "2"], line
        assert math.isclose(float(cells[3]), sum(rmse) / len(rmse), rel_tol=6e-4), line
        assert sum(int(c) for c in cells[6:10]) == 2, line


def test_svg_study_figures_with_explicit_keys(sweep_dir, tmp_path):
    report = plot.study_figures(sweep_dir, out_dir=tmp_path, method_keys=["field", "solver", "features"],
                                format="svg", curve_shapes=["synthetic"], max_grid_shapes=1)
    assert report.methods == ["rff ridge features=20", "rff ridge features=40"]
    for name in ("rmse.svg", "fit_time.svg", "trajectories.svg", "cost_vs_time.svg"):
        svg_size(tmp_path / name)
    assert svg_size(tmp_path / "rmse.svg") == ("1000pt", "460pt")
    one = plot.study_figures(sweep_dir, out_dir=tmp_path / "one", method_keys=["solver"])
    assert [(m["method"], m["points"]) for m in one.summary] == [("ridge", 4)]


def test_without_saved_models_the_grid_is_skipped_and_the_cells_listed(tmp_path):
    (tmp_path / "study.toml").write_text(SMALL_STUDY.replace("save_models = true", "save_models = false"))
    subprocess.run([cli(), "sweep", str(tmp_path / "study.toml"), "--out", str(tmp_path / "sweep")],
                   check=True, capture_output=True)
    report = plot.study_figures(tmp_path / "sweep")
    assert len(report.missing_models) == 2 and "synthetic / features=20" in report.missing_models[0]
    figures = tmp_path / "sweep" / "figures"
    assert not (figures / "trajectories.png").exists() and (figures / "rmse.png").is_file()
    assert "no saved model" in (figures / "summary.md").read_text()


def test_bad_folders_keys_and_shapes_are_errors_that_write_nothing(sweep_dir, tmp_path):
    with pytest.raises(plot.PlotError, match="absent: no such folder"):
        plot.study_figures(tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(plot.PlotError, match="not a sweep folder"):
        plot.study_figures(tmp_path / "empty")
    (tmp_path / "failed" / "points").mkdir(parents=True)
    with pytest.raises(plot.PlotError, match="no point with status ok"):
        plot.study_figures(tmp_path / "failed")
    with pytest.raises(plot.PlotError, match="'no_such_key'"):
        plot.study_figures(sweep_dir, out_dir=tmp_path / "out", method_keys=["no_such_key"])
    with pytest.raises(plot.PlotError, match="'Angle'"):
        plot.study_figures(sweep_dir, out_dir=tmp_path / "out", curve_shapes=["Angle"])
    with pytest.raises(plot.PlotError, match="--format 'gif'"):
        plot.study_figures(sweep_dir, out_dir=tmp_path / "out", format="gif")
    assert not (tmp_path / "out").exists()
    bad = run_module("study", sweep_dir, "--out-dir", tmp_path / "out", "--max-grid-shapes", "x")
    assert bad.returncode == 1 and bad.stderr.count("\n") == 1, bad.stderr


def test_default_method_keys_and_labels():
    keys = diffeoflow.fit_keys()

    def point(shape, seed, field, features):
        return {"config": {"shape": shape, "seed": seed, "field": field, "features": features}}

    assert plot.default_method_keys([point("Angle", 1, "rff", 20), point("CShape", 2, "rff", 40)], keys) == \
        ["features"]
    assert plot.default_method_keys([point("Angle", 1, "rff", 20), point("Angle", 1, "igk", 40)], keys) == \
        ["field", "features"]
    assert plot.default_method_keys([point("Angle", 1, "rff", 20), point("Angle", 2, "rff", 20)], keys) == \
        ["field", "solver"]
    config = {"field": "rff", "solver": "lm", "barrier_weight": "10000.000000000000000",
              "ridge_lambda": "0.010000000000000000208", "mlp_hidden": "50,50"}
    assert plot.method_label(config, ["field", "solver", "barrier_weight"]) == "rff lm barrier_weight=10000"
    assert plot.method_label(config, ["ridge_lambda", "mlp_hidden"]) == "ridge_lambda=0.01 mlp_hidden=50,50"
    with pytest.raises(plot.PlotError, match="'width'"):
        plot.method_label(config, ["width"])


def test_cost_traces_markers_and_sizes(tmp_path):
    traces = [[(np.array([0.0]), np.array([5.0]), False), (np.array([0.1, 0.2, 0.4]), np.array([4, 2, 1.0]), True)],
              [None, (np.array([0.1, 0.3]), np.array([3.0, -1.0]), False)]]
    path = tmp_path / "cost.png"
    plot.cost_versus_time_figure("t", ["A", "B"], ["ridge", "lm"], traces, path)
    assert png_size(path) == (760, 370)
    assert pixels(path, plot.PALETTE[0], 0.08) > 30 and pixels(path, plot.PALETTE[1], 0.08) > 100
    with pytest.raises(plot.PlotError, match="at least 160 x 140"):
        plot.cost_versus_time_figure("t", ["A", "B"], ["ridge", "lm"], traces, tmp_path / "small.png",
                                     panel_width=100)
    many = [f"method number {k} with a long label" for k in range(8)]
    wide = tmp_path / "wide.png"
    plot.cost_versus_time_figure("t", ["A"], many, [[None] * 8], wide)
    assert png_size(wide)[0] == 380 and png_size(wide)[1] > 370
    assert not (tmp_path / "small.png").exists()


def test_the_streamlines_field_is_the_model_velocity(synthetic_model):
    # The figure computes f from the latent map in bulk; it must be the
    # model's own f (with the latent rate the plain fit learns).
    assert synthetic_model.latent_rate is not None
    xs = np.linspace(-0.5, 0.5, 7)
    ys = np.linspace(-0.4, 0.6, 5)
    _, fx, fy = plot._model_field(synthetic_model, xs, ys)
    gx, gy = np.meshgrid(xs, ys)
    expected = synthetic_model.velocity(np.column_stack([gx.ravel(), gy.ravel()]))
    np.testing.assert_allclose(np.column_stack([fx.ravel(), fy.ravel()]), expected, rtol=1e-10, atol=1e-12)
