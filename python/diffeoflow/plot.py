"""Figures of one model and of a finished sweep, drawn with matplotlib.

The C++ program writes data only; `diffeoflow eval --plot` and `diffeoflow
figures` run this module (`python -m diffeoflow.plot model|study ...`).

Formats follow the file name: ".svg" (sizes in points) or ".png" (sizes in
pixels); the figure is drawn at 72 dots per inch so that both are the same
numbers. Any other name is refused before anything is computed. Every file
is written to `path + ".tmp-<pid>"` and renamed over `path` (os.replace), and
only where `path` is absent or a regular file, so a failure leaves no partial
file and never replaces a device or a folder.

Model figure (d = 2 only), over the plot box = the data box [-0.5, 0.5]^2
scaled by box_scale about its centre:
  - contours of phi(x) = |d(x) - z*|, z* = d(x*), on a contour_resolution^2
    grid at contour_levels levels c_k = phi_max 25^((k - n) / (n - 1)),
    k = 1..n, phi_max = the 95th percentile of phi on the grid (one far
    corner does not squeeze the rest); phi decays exponentially along the
    latent flow, so equal ratios are roughly equal flow times;
  - streamlines of f(x) = -s J(x)^-1 A (d(x) - z*) from a streamline_seeds^2
    grid of seeds, kept streamline_separation (in box widths) apart; f is
    left undefined where J is singular (the map folds), which ends a line;
  - demonstrations (grey), reproductions (red), start points and the goal.

Study figures of a sweep folder DIR (`diffeoflow sweep --out DIR`), from
DIR/points/<key>.json, DIR/table.csv and the saved models DIR/models/<key>.json.
Only points with status "ok" are used, each in a cell (shape, method) with
  method = the values of method_keys joined by spaces, the keys in
           BARE_METHOD_KEYS as bare values ("rff lm"), the others as
           key=value with reals to 6 significant digits;
  method_keys default = every fit key whose value differs between the ok
           points, except shape, seed and data; bare keys first, then the
           others in the fit's key order; if nothing differs, field, solver.
Shapes (rows) and methods (columns) are in the order of their first point
(study, index, key). A cell's metric is the mean of its points' finite values
(seeds); the summary's per-method numbers are means over the shapes of those
cell means, its verdict counts are over points. Reproductions and cost
traces are those of a cell's first point: different seeds are not averaged.
Files in out_dir (default DIR/figures), every one all or nothing:
  rmse.EXT          grouped bars of the cells' mean RMSE; with 20 or more
                    values the axis ends at 1.5x their 95th percentile when
                    bars rise above it, and those are cut and labelled;
  fit_time.EXT      fit time over the shape's fastest method (log axis), plus
                    a geometric-mean group;
  trajectories.EXT  per cell the demonstrations and the saved model's
                    reproductions (Model.rollout from each demo's start at its
                    time stamps, as `eval` does); a cell without a usable
                    model is a grey "no result" panel. Rows: the first
                    max_grid_shapes shapes (0 = all). Not written when no
                    point of those rows has a model;
  cost_vs_time.EXT  a panel per shape (or per curve_shapes), a trace per
                    method of fit_summary.log's cost against elapsed_seconds
                    (log-log; for LM the running minimum, the accepted cost).
                    An LM fit warm-started by ridge is offset by the warm
                    start's wall time and begins with a hollow circle (the
                    point the warm start handed over); each trace ends in a
                    disc. Non-finite or non-positive costs are left out;
                    times <= 0 sit on the left edge. The figure is
                    columns' * panel_width x 70 + 22 (legend rows - 1) +
                    rows * panel_height;
  summary.md        per method: shapes, points, mean RMSE, mean
                    dtw_per_length, mean fit_seconds (4 significant digits),
                    verdict counts; then shapes, method keys, the points left
                    out and the cells drawn without reproductions.
"""
from __future__ import annotations

import argparse
import concurrent.futures
import csv
import dataclasses
import json
import math
import os
import re
import stat
import sys
from typing import Dict, List, Optional, Sequence

import numpy as np

FORMATS = ("svg", "png")
DPI = 72
BARE_METHOD_KEYS = ("field", "solver", "integrator", "loss")
VERDICTS = ("certified", "checked", "violated", "none")
# matplotlib's default cycle without its grey, which the demonstrations
# use: method m is drawn in PALETTE[m % len(PALETTE)].
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
           "#8c564b", "#e377c2", "#bcbd22", "#17becf")
DEMO_GREY = "#9a9a9a"
REPRODUCTION_RED = "#d62728"
STREAM_COLOUR = "#8796a8"
INK = "#222222"
LEGEND_ROW = 22  # pixels per extra legend row
LEGEND_STYLE = dict(frameon=False, fontsize=9, handlelength=1.5, columnspacing=1.0)


class PlotError(Exception):
    """Bad input to a figure: the message names the file, the flag or the key."""


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise PlotError(f"figures need matplotlib for {sys.executable}: install python3-matplotlib "
                        "(Debian) or `pip install matplotlib`") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def figure_format(path) -> str:
    """"svg" or "png" from the file name (case-insensitive); PlotError otherwise."""
    path = os.fspath(path)
    extension = os.path.splitext(path)[1].lower().lstrip(".")
    if extension not in FORMATS:
        raise PlotError(f"{path}: unknown figure format (expected a .svg or .png file name)")
    return extension


def _require_writable(path: str) -> None:
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return
    except OSError as error:
        raise PlotError(f"{path}: cannot write ({error.strerror})") from None
    if not stat.S_ISREG(mode):
        raise PlotError(f"{path}: exists and is not a regular file; nothing written")


def _temporary(path: str) -> str:
    return f"{path}.tmp-{os.getpid()}"


def _save(figure, path: str, staged: Optional[List] = None) -> None:
    """Writes the figure beside path and renames it over path; with `staged`,
    the rename is left to _commit so that several files land together."""
    plt = _pyplot()
    temporary = _temporary(path)
    try:
        figure.savefig(temporary, format=figure_format(path), dpi=DPI)
    except OSError as error:
        _remove(temporary)
        raise PlotError(f"{path}: cannot write ({error.strerror})") from None
    finally:
        plt.close(figure)
    if staged is None:
        _commit([(temporary, path)])
    else:
        staged.append((temporary, path))


def _save_text(text: str, path: str, staged: List) -> None:
    temporary = _temporary(path)
    try:
        with open(temporary, "w", encoding="utf-8") as handle:
            handle.write(text)
    except OSError as error:
        _remove(temporary)
        raise PlotError(f"{path}: cannot write ({error.strerror})") from None
    staged.append((temporary, path))


def _commit(staged: List) -> None:
    for temporary, path in staged:
        try:
            os.replace(temporary, path)
        except OSError as error:
            raise PlotError(f"{path}: cannot write ({error.strerror})") from None


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass


def _new_figure(width: int, height: int):
    plt = _pyplot()
    return plt.figure(figsize=(width / DPI, height / DPI), dpi=DPI)


def _axes_px(figure, left, top, width, height):
    """Axes placed in pixels from the figure's top-left corner."""
    fw, fh = figure.get_size_inches() * DPI
    return figure.add_axes([left / fw, 1.0 - (top + height) / fh, width / fw, height / fh])


def _legend_rows(labels: Sequence[str], width: float) -> int:
    """Rows of a legend wrapped to `width` pixels (LEGEND_STYLE: an entry is
    about 30 px of marker and spacing plus 5.5 px per character at 9 points)."""
    rows, used = 1, 0.0
    for label in labels:
        entry = 30 + 5.5 * len(label)
        if used > 0 and used + entry > width - 20:
            rows, used = rows + 1, 0.0
        used += entry
    return rows


def _legend_columns(labels: Sequence[str], width: float) -> int:
    rows = _legend_rows(labels, width)
    return max(1, math.ceil(len(labels) / rows))


# ---------------------------------------------------------------- model figure

@dataclasses.dataclass
class ModelFigureOptions:
    width: int = 760
    height: int = 800
    box_scale: float = 1.5
    contour_resolution: int = 121
    contour_levels: int = 8
    streamline_seeds: int = 16
    streamline_separation: float = 0.045
    note: str = ""

    def check(self) -> None:
        checks = [("width", self.width >= 200), ("height", self.height >= 200),
                  ("box_scale", math.isfinite(self.box_scale) and self.box_scale > 0),
                  ("contour_resolution", 3 <= self.contour_resolution <= 2001),
                  ("contour_levels", 1 <= self.contour_levels <= 100),
                  ("streamline_seeds", 1 <= self.streamline_seeds <= 200),
                  ("streamline_separation",
                   math.isfinite(self.streamline_separation) and 0.001 <= self.streamline_separation <= 1)]
        for name, ok in checks:
            if not ok:
                raise PlotError(f"model figure option {name} = {getattr(self, name)!r} is out of range")


def read_rollouts_csv(path) -> List[np.ndarray]:
    """The rollouts `diffeoflow eval --rollouts` writes (demo,index,t,x1,x2),
    or demonstrations as `diffeoflow data --csv` writes them (the same with
    xdot1,xdot2 after): one (n, 2) array of positions per demo, in demo order."""
    path = os.fspath(path)
    paths: Dict[int, List] = {}
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            reader = csv.reader(handle)
            header = next(reader, None)
            if header not in (["demo", "index", "t", "x1", "x2"], ["demo", "index", "t", "x1", "x2", "xdot1", "xdot2"]):
                raise PlotError(f"{path}: not a two-dimensional rollouts CSV (header demo,index,t,x1,x2)")
            for line, row in enumerate(reader, start=2):
                try:
                    demo, index = int(row[0]), int(row[1])
                    point = (float(row[3]), float(row[4]))
                except (ValueError, IndexError):
                    raise PlotError(f"{path}:{line}: expected demo,index,t,x1,x2") from None
                if demo < 0 or demo > len(paths) or index != len(paths.get(demo, [])):
                    raise PlotError(f"{path}:{line}: demos and indices must count up from 0")
                paths.setdefault(demo, []).append(point)
    except OSError as error:
        raise PlotError(f"{path}: cannot read ({error.strerror})") from None
    return [np.asarray(paths[k], dtype=float) for k in range(len(paths))]


def _model_field(model, xs: np.ndarray, ys: np.ndarray):
    """phi = |d(x) - z*| and f on the grid (ys rows, xs columns); f is NaN
    where J is singular."""
    gx, gy = np.meshgrid(xs, ys)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    z, J = model._core.latent(points, True, None)
    r = z - model.latent(model.goal)
    phi = np.linalg.norm(r, axis=1).reshape(gx.shape)
    rhs = -(r @ model.latent_matrix.T) * model._core.latent_rate_values(r)[:, None]
    det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
    scale = np.abs(J).max(axis=(1, 2))
    regular = np.isfinite(det) & (np.abs(det) > 1e-12 * np.maximum(scale, 1.0) ** 2)
    f = np.full_like(points, np.nan)
    if regular.any():
        f[regular] = np.linalg.solve(J[regular], rhs[regular][:, :, None])[:, :, 0]
    return phi, f[:, 0].reshape(gx.shape), f[:, 1].reshape(gx.shape)


def model_figure(model, demos, rollouts, path, options: Optional[ModelFigureOptions] = None) -> None:
    """The model's figure. demos: a lasa.DemonstrationSet or a list of (n, 2)
    arrays; rollouts: the reproductions, one (n, 2) array per demo (e.g.
    read_rollouts_csv of `eval --rollouts`)."""
    path = os.fspath(path)
    figure_format(path)
    _require_writable(path)
    options = options or ModelFigureOptions()
    options.check()
    if model.dim != 2:
        raise PlotError(f"{path}: only two-dimensional models can be plotted (d = {model.dim})")
    demo_paths = [np.asarray(getattr(d, "x", d), dtype=float) for d in getattr(demos, "demos", demos)]
    rollouts = [np.asarray(r, dtype=float) for r in rollouts]
    if len(rollouts) != len(demo_paths) or any(r.ndim != 2 or r.shape[1] != 2 for r in rollouts):
        raise PlotError(f"{path}: {len(rollouts)} rollouts of 2 columns expected one per demo "
                        f"({len(demo_paths)} demos)")
    plt = _pyplot()

    half = 0.5 * options.box_scale
    n = options.contour_resolution
    xs = np.linspace(-half, half, n)
    phi, u, v = _model_field(model, xs, xs)

    figure = _new_figure(options.width, options.height)
    header = 58 if options.note else 40
    side = min(options.width - 80, options.height - header - 110)
    axes = _axes_px(figure, (options.width - side) / 2 + 10, header, side, side)
    finite = phi[np.isfinite(phi)]
    if finite.size:
        phi_max = float(np.percentile(finite, 95))
        k = np.arange(1, options.contour_levels + 1)
        levels = phi_max * 25.0 ** ((k - options.contour_levels) / max(options.contour_levels - 1, 1))
        levels = np.unique(levels[levels > 0])
        if levels.size:
            axes.contour(xs, xs, phi, levels=levels, cmap="viridis", linewidths=1.0, zorder=1)
    seeds = np.linspace(-half, half, options.streamline_seeds + 2)[1:-1]
    sx, sy = np.meshgrid(seeds, seeds)
    axes.streamplot(xs, xs, np.ma.masked_invalid(u), np.ma.masked_invalid(v),
                    density=1.0 / (30.0 * options.streamline_separation), color=STREAM_COLOUR,
                    linewidth=0.7, arrowsize=0.7, start_points=np.column_stack([sx.ravel(), sy.ravel()]),
                    zorder=2)
    for k, demo in enumerate(demo_paths):
        axes.plot(demo[:, 0], demo[:, 1], color=DEMO_GREY, linewidth=2.2, zorder=3,
                  label="demonstrations" if k == 0 else None)
    for k, path_k in enumerate(rollouts):
        axes.plot(path_k[:, 0], path_k[:, 1], color=REPRODUCTION_RED, linewidth=1.6, zorder=4,
                  label="reproductions" if k == 0 else None)
    starts = np.array([d[0] for d in demo_paths if len(d)])
    if starts.size:
        axes.plot(starts[:, 0], starts[:, 1], "o", markerfacecolor="white", markeredgecolor=INK,
                  markersize=6, zorder=5, label="starts")
    goal = np.asarray(model.goal, dtype=float)
    axes.plot([goal[0]], [goal[1]], "*", color=INK, markersize=12, zorder=6, label="goal")
    axes.plot([], [], color=STREAM_COLOUR, linewidth=0.9, label="streamlines of f")
    axes.plot([], [], color="#21918c", linewidth=1.0, label="levels of |d(x) - z*|")
    axes.set_xlim(-half, half)
    axes.set_ylim(-half, half)
    axes.set_aspect("equal")
    axes.set_xlabel("x1 (normalised)")
    axes.set_ylabel("x2 (normalised)")
    figure.text(0.5, 1 - 20 / options.height, f"{model.shape}: reproductions and the learned field",
                ha="center", va="center", fontsize=14, color=INK)
    if options.note:
        figure.text(0.5, 1 - 40 / options.height, options.note, ha="center", va="center",
                    fontsize=10, color="#555555")
    figure.legend(loc="lower center", ncol=3, frameon=False, fontsize=10)
    _save(figure, path)


# ---------------------------------------------------------------- study figures

@dataclasses.dataclass
class StudyReport:
    out_dir: str = ""
    method_keys: List[str] = dataclasses.field(default_factory=list)
    shapes: List[str] = dataclasses.field(default_factory=list)
    methods: List[str] = dataclasses.field(default_factory=list)
    ok_points: int = 0
    left_out_points: int = 0
    summary: List[dict] = dataclasses.field(default_factory=list)
    files: List[str] = dataclasses.field(default_factory=list)
    missing_models: List[str] = dataclasses.field(default_factory=list)
    notes: List[str] = dataclasses.field(default_factory=list)


_KEY = re.compile(r"[0-9a-f]{64}")


def _read_points(sweep_dir: str, notes: List[str]) -> List[dict]:
    """The result files of DIR/points that are sweep point files, by name."""
    folder = os.path.join(sweep_dir, "points")
    try:
        names = sorted(os.listdir(folder))
    except OSError as error:
        raise PlotError(f"{folder}: cannot list the folder ({error.strerror})") from None
    results = []
    for name in names:
        file = os.path.join(folder, name)
        if ".tmp-" in name:
            notes.append(f"ignoring {file} (temporary file of an interrupted run)")
            continue
        stem, extension = os.path.splitext(name)
        if extension != ".json" or not _KEY.fullmatch(stem):
            notes.append(f"ignoring {file} (not a result file)")
            continue
        try:
            if not os.path.isfile(file) or os.path.getsize(file) > 256 << 20:
                raise ValueError("not a regular file of at most 256 MiB")
            with open(file, encoding="utf-8") as handle:
                document = json.load(handle)
        except (OSError, ValueError) as error:
            notes.append(f"ignoring {file} ({error})")
            continue
        problem = ""
        if not isinstance(document, dict) or document.get("key") != stem:
            problem = "its key does not match its file name"
        elif document.get("status") not in ("ok", "failed"):
            problem = "no status ok or failed"
        elif not isinstance(document.get("config", {}), dict):
            problem = "'config' is not an object"
        elif not isinstance(document.get("index", 0), int) or isinstance(document.get("index", 0), bool):
            problem = "'index' is not a point index"
        if problem:
            notes.append(f"ignoring {file} ({problem})")
            continue
        results.append(document)
    return results


def _short_value(value) -> str:
    text = value if isinstance(value, str) else json.dumps(value)
    if not re.search(r"[.eE]", text):
        return text
    try:
        number = float(text)
    except ValueError:
        return text
    return f"{number:.6g}"


def _config_value(config: dict, key: str):
    if not isinstance(config, dict) or key not in config:
        raise PlotError(f"method key '{key}': the point's config has no such key")
    return config[key]


def default_method_keys(results: Sequence[dict], keys: Sequence[str]) -> List[str]:
    """The fit keys (in `keys` order) whose values differ between the points."""
    bare, others = [], []
    for key in keys:
        if key in ("shape", "seed", "data"):
            continue
        values = {json.dumps((r.get("config") or {}).get(key, ""), sort_keys=True) for r in results}
        if len(values) > 1:
            (bare if key in BARE_METHOD_KEYS else others).append(key)
    bare.sort(key=BARE_METHOD_KEYS.index)
    return bare + others if bare or others else ["field", "solver"]


def method_label(config: dict, keys: Sequence[str]) -> str:
    parts = []
    for key in keys:
        value = _short_value(_config_value(config, key))
        parts.append(value if key in BARE_METHOD_KEYS else f"{key}={value}")
    return " ".join(parts)


def _number(value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return math.nan
    return float(value)


def _finite_mean(values) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return sum(finite) / len(finite) if finite else math.nan


def _format4(value: float) -> str:
    return f"{value:.4g}" if math.isfinite(value) else "-"


def cost_trace(result: dict):
    """(seconds, cost, warm_started) of a point's solver log."""
    summary = result.get("fit_summary") if isinstance(result.get("fit_summary"), dict) else {}
    log = summary.get("log", [])
    warm = result.get("warm_start_summary")
    offset, warm_started = 0.0, isinstance(warm, dict)
    if warm_started:
        seconds = _number(warm.get("wall_time_seconds"))
        offset = seconds if math.isfinite(seconds) else 0.0
    if not isinstance(log, list):
        return np.zeros(0), np.zeros(0), warm_started
    entries = [e if isinstance(e, dict) else {} for e in log]
    seconds = np.array([offset + _number(e.get("elapsed_seconds")) for e in entries], dtype=float)
    cost = np.array([_number(e.get("cost")) for e in entries], dtype=float)
    # LM only accepts steps that lower C: its cost is the running minimum (older
    # logs hold each rejected candidate's cost).
    if summary.get("solver") == "levenberg_marquardt" and cost.size:
        cost = np.fmin.accumulate(cost)
    return seconds, cost, warm_started


def rmse_bar_chart(title, value_label, shapes, methods, values, path, width=1000, height=460,
                   staged=None):
    """Grouped bars of values[s][m] (NaN: no bar)."""
    _bar_chart(title, value_label, shapes, methods, np.asarray(values, dtype=float), path, width,
               height, log=False, staged=staged)


def relative_time_bar_chart(title, shapes, methods, seconds, path, width=1000, height=460, staged=None):
    """seconds[s][m] over min_m seconds[s][m] on a log axis, plus the geometric mean over shapes."""
    seconds = np.asarray(seconds, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        positive = np.where(seconds > 0, seconds, np.nan)
        fastest = np.nanmin(np.where(np.isfinite(positive), positive, np.inf), axis=1, keepdims=True)
        relative = positive / fastest
        logs = np.where(np.isfinite(relative), np.log(relative), np.nan)
        counts = np.isfinite(logs).sum(axis=0)
        mean = np.where(counts > 0, np.exp(np.nansum(logs, axis=0) / np.maximum(counts, 1)), np.nan)
    _bar_chart(title, "fit time / fastest method's (log)", list(shapes) + ["geometric mean"], methods,
               np.vstack([relative, mean[None, :]]), path, width, height, log=True, staged=staged)


def _bar_chart(title, value_label, shapes, methods, values, path, width, height, log, staged):
    figure_format(path)
    if values.shape != (len(shapes), len(methods)):
        raise PlotError(f"{path}: {values.shape} values for {len(shapes)} shapes x {len(methods)} methods")
    rows = _legend_rows(methods, width)
    height += LEGEND_ROW * (rows - 1)
    figure = _new_figure(width, height)
    top = 40 + LEGEND_ROW * rows
    axes = _axes_px(figure, 70, top, width - 90, height - top - 110)
    n_methods = max(len(methods), 1)
    bar = 0.8 / n_methods
    x = np.arange(len(shapes))
    finite = values[np.isfinite(values)]
    ceiling = None
    if not log and finite.size >= 20:
        cut = 1.5 * float(np.percentile(finite, 95))
        if cut > 0 and finite.max() > cut:
            ceiling = cut
    for m, method in enumerate(methods):
        heights = values[:, m]
        shown = np.where(np.isfinite(heights), heights, 0.0)
        if ceiling is not None:
            shown = np.minimum(shown, ceiling)
        if log:
            shown = np.where(np.isfinite(heights), heights, np.nan)
        positions = x - 0.4 + bar * (m + 0.5)
        axes.bar(positions, shown, width=bar * 0.92, color=PALETTE[m % len(PALETTE)], label=method,
                 bottom=None)
        if ceiling is not None:
            for p, h in zip(positions, heights):
                if math.isfinite(h) and h > ceiling:
                    axes.text(p, ceiling, f"{h:.3g}", rotation=90, ha="center", va="top", fontsize=7,
                              color="white")
    if log:
        axes.set_yscale("log")
        if finite.size:
            axes.set_ylim(0.8, max(2.0, float(np.nanmax(finite)) * 1.5))
    else:
        axes.set_ylim(0, ceiling if ceiling is not None else (float(finite.max()) * 1.08 if finite.size and finite.max() > 0 else 1.0))
    axes.set_xticks(x)
    axes.set_xticklabels(shapes, rotation=45, ha="right", fontsize=8)
    axes.set_xlim(-0.6, len(shapes) - 0.4)
    axes.set_ylabel(value_label)
    axes.grid(axis="y", color="#dddddd", linewidth=0.6)
    axes.set_axisbelow(True)
    figure.text(0.5, 1 - 18 / height, title, ha="center", va="center", fontsize=13, color=INK)
    figure.legend(loc="upper center", bbox_to_anchor=(0.5, 1 - 32 / height),
                  ncol=_legend_columns(methods, width), **LEGEND_STYLE)
    _save(figure, path, staged)


def shape_grid_figure(title, shapes, methods, panels, path, panel_size=150, staged=None):
    """panels[s][m] = (demonstrations, reproductions), lists of (n, 2) arrays;
    None or empty reproductions: a grey "no result" panel."""
    figure_format(path)
    if len(panels) != len(shapes) or any(len(row) != len(methods) for row in panels):
        raise PlotError(f"{path}: panels do not match {len(shapes)} shapes x {len(methods)} methods")
    left, top, gap = 90, 80, 6
    width = left + len(methods) * (panel_size + gap) + 10
    height = top + len(shapes) * (panel_size + gap) + 10
    figure = _new_figure(width, height)
    for s, shape in enumerate(shapes):
        for m, method in enumerate(methods):
            axes = _axes_px(figure, left + m * (panel_size + gap), top + s * (panel_size + gap),
                            panel_size, panel_size)
            axes.set_xticks([])
            axes.set_yticks([])
            axes.set_xlim(-0.6, 0.6)
            axes.set_ylim(-0.6, 0.6)
            panel = panels[s][m]
            if not panel or not len(panel[1]):
                axes.set_facecolor("#eeeeee")
                axes.text(0.5, 0.5, "no result", transform=axes.transAxes, ha="center", va="center",
                          fontsize=8, color="#777777")
            else:
                for demo in panel[0]:
                    axes.plot(demo[:, 0], demo[:, 1], color=DEMO_GREY, linewidth=1.6)
                for path_k in panel[1]:
                    axes.plot(path_k[:, 0], path_k[:, 1], color=PALETTE[m % len(PALETTE)], linewidth=1.1)
            if s == 0:
                axes.set_title(method, fontsize=8, color=PALETTE[m % len(PALETTE)])
            if m == 0:
                axes.set_ylabel(shape, fontsize=8)
    figure.text(0.5, 1 - 20 / height, title, ha="center", va="center", fontsize=12, color=INK)
    _save(figure, path, staged)


def cost_versus_time_figure(title, shapes, methods, traces, path, columns=3, panel_width=380,
                            panel_height=300, staged=None):
    """traces[s][m] = (seconds, cost, warm_started) or None."""
    figure_format(path)
    if panel_width < 160 or panel_height < 140:
        raise PlotError(f"{path}: cost panels must be at least 160 x 140")
    if columns < 1 or len(traces) != len(shapes) or any(len(row) != len(methods) for row in traces):
        raise PlotError(f"{path}: traces do not match {len(shapes)} shapes x {len(methods)} methods")
    cols = max(1, min(columns, len(shapes)))
    rows = math.ceil(len(shapes) / cols)
    width = cols * panel_width
    labels = list(methods) + ["final cost", "warm start"]
    legend_rows = _legend_rows(labels, width)
    header = 70 + LEGEND_ROW * (legend_rows - 1)
    height = header + rows * panel_height
    figure = _new_figure(width, height)
    for s, shape in enumerate(shapes):
        r, c = divmod(s, cols)
        axes = _axes_px(figure, c * panel_width + 62, header + r * panel_height + 22,
                        panel_width - 80, panel_height - 62)
        axes.set_title(shape, fontsize=10)
        axes.set_xscale("log")
        axes.set_yscale("log")
        pieces = []
        for m in range(len(methods)):
            trace = traces[s][m]
            if trace is None:
                continue
            seconds, cost, warm = (np.asarray(trace[0], float), np.asarray(trace[1], float), trace[2])
            keep = np.isfinite(cost) & (cost > 0) & np.isfinite(seconds)
            first_kept = bool(keep[0]) if keep.size else False
            pieces.append((m, seconds[keep], cost[keep], warm and first_kept))
        positive = np.concatenate([p[1][p[1] > 0] for p in pieces] or [np.zeros(0)])
        left_edge = float(positive.min()) / 2 if positive.size else 1e-3
        for m, seconds, cost, warm in pieces:
            if not cost.size:
                continue
            seconds = np.where(seconds > 0, seconds, left_edge)
            colour = PALETTE[m % len(PALETTE)]
            axes.plot(seconds, cost, color=colour, linewidth=1.5)
            if warm:
                axes.plot(seconds[:1], cost[:1], "o", markerfacecolor="white", markeredgecolor=colour,
                          markeredgewidth=1.6, markersize=8)
            axes.plot(seconds[-1:], cost[-1:], "o", color=colour, markeredgecolor="white", markersize=8)
        axes.set_xlabel("wall time (s)", fontsize=8)
        axes.set_ylabel("cost C", fontsize=8)
        axes.tick_params(labelsize=7)
    plt = _pyplot()
    handles = [plt.Line2D([], [], color=PALETTE[m % len(PALETTE)], linewidth=2) for m in range(len(methods))]
    handles += [plt.Line2D([], [], marker="o", linestyle="", color="#333333", markeredgecolor="white",
                           markersize=8),
                plt.Line2D([], [], marker="o", linestyle="", markerfacecolor="white",
                           markeredgecolor="#333333", markeredgewidth=1.6, markersize=8)]
    figure.text(0.5, 1 - 18 / height, title, ha="center", va="center", fontsize=12, color=INK)
    figure.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 1 - 30 / height),
                  ncol=_legend_columns(labels, width), **LEGEND_STYLE)
    _save(figure, path, staged)


def _sort_key(result: dict):
    index = result.get("index", 0)
    return (str(result.get("study", "")), index if isinstance(index, int) else 0, str(result.get("key", "")))


def _table_rows(sweep_dir: str) -> Dict[str, dict]:
    from . import sweep
    try:
        rows = sweep.read(sweep_dir)
    except (OSError, ValueError) as error:
        raise PlotError(str(error)) from None
    return {str(row.get("point")): row for row in rows}


def study_figures(sweep_dir, out_dir=None, method_keys: Optional[Sequence[str]] = None,
                  data_dir=None, format: str = "png", curve_shapes: Optional[Sequence[str]] = None,
                  max_grid_shapes: int = 0, threads: int = 1) -> StudyReport:
    """The figures and summary.md of a finished sweep (see the module's text)."""
    from . import _core, lasa
    from .model import load

    sweep_dir = os.fspath(sweep_dir)
    if format not in FORMATS:
        raise PlotError(f"--format '{format}': expected png or svg")
    if not os.path.isdir(sweep_dir):
        raise PlotError(f"{sweep_dir}: no such folder")
    if not os.path.isdir(os.path.join(sweep_dir, "points")):
        raise PlotError(f"{sweep_dir}: not a sweep folder (no points/ folder; see `diffeoflow sweep`)")
    known = list(_core.fit_keys())
    for key in method_keys or []:
        if key not in known:
            raise PlotError(f"{sweep_dir}: unknown method key '{key}' (not a fit config key)")
    if isinstance(max_grid_shapes, bool) or not isinstance(max_grid_shapes, int) or max_grid_shapes < 0:
        raise PlotError(f"{sweep_dir}: max_grid_shapes must be an integer >= 0")
    if isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= 1024:
        raise PlotError(f"{sweep_dir}: threads must be an integer in 1..1024")
    _pyplot()

    report = StudyReport()
    results = _read_points(sweep_dir, report.notes)
    ok = sorted((r for r in results if r.get("status") == "ok"), key=_sort_key)
    report.left_out_points = len(results) - len(ok)
    if not ok:
        raise PlotError(f"{sweep_dir}: no point with status ok ({len(results)} result files, "
                        f"{report.left_out_points} failed)")
    report.ok_points = len(ok)
    report.method_keys = list(method_keys) if method_keys else default_method_keys(ok, known)
    table = _table_rows(sweep_dir)

    points = []
    for result in ok:
        config = result.get("config") or {}
        try:
            shape = str(_config_value(config, "shape"))
            method = method_label(config, report.method_keys)
        except PlotError as error:
            raise PlotError(f"{sweep_dir}: point {result.get('key')}: {error}") from None
        row = table.get(result["key"])
        if row is None:
            raise PlotError(f"{os.path.join(sweep_dir, 'table.csv')}: no row for point {result['key']} "
                            "(rewrite it with `diffeoflow merge`)")
        verdict = row.get("verdict")
        points.append(dict(result=result, shape=shape, method=method, rmse=_number(row.get("rmse")),
                           dtw_per_length=_number(row.get("dtw_per_length")),
                           fit_seconds=_number(row.get("fit_seconds")),
                           verdict=verdict if verdict in VERDICTS else "none"))
        if shape not in report.shapes:
            report.shapes.append(shape)
        if method not in report.methods:
            report.methods.append(method)
    shapes, methods = report.shapes, report.methods
    cells = [[[] for _ in methods] for _ in shapes]
    for p in points:
        cells[shapes.index(p["shape"])][methods.index(p["method"])].append(p)
    for shape in curve_shapes or []:
        if shape not in shapes:
            raise PlotError(f"{sweep_dir}: curve shape '{shape}' is not in the sweep (shapes: "
                            f"{', '.join(shapes)})")

    def mean(cell, metric):
        return _finite_mean([p[metric] for p in cell])

    studies = {str(r.get("study", "")) for r in ok}
    folder = os.path.basename(os.path.normpath(os.path.abspath(sweep_dir)))
    title = next(iter(studies)) if len(studies) == 1 else folder
    out_dir = os.fspath(out_dir) if out_dir else os.path.join(sweep_dir, "figures")
    extension = "." + format

    def output(stem):
        path = os.path.join(out_dir, stem + extension)
        _require_writable(path)
        report.files.append(path)
        return path

    # The reproductions first: they are the slow part and may fail on the data.
    grid_shapes = min(len(shapes), max_grid_shapes) if max_grid_shapes > 0 else len(shapes)
    panels = [[None for _ in methods] for _ in range(grid_shapes)]
    jobs = []
    drawable = True
    for s in range(grid_shapes):
        demos = None
        for m, method in enumerate(methods):
            where = f"{shapes[s]} / {method}: "
            if not cells[s][m]:
                report.missing_models.append(where + "no ok point")
                continue
            result = cells[s][m][0]["result"]
            if not result.get("model_file"):
                report.missing_models.append(where + "no saved model (the study did not set save_models)")
                continue
            # From the key (checked against the file name), not from model_file:
            # the folder is untrusted input.
            model_path = os.path.join(sweep_dir, "models", result["key"] + ".json")
            if not os.path.isfile(model_path):
                report.missing_models.append(where + model_path + " not found")
                continue
            # A point fitted to your own file: the study names no shape to load,
            # and no path stored in a point file is read.
            demos_file = result.get("config", {}).get("demos") if isinstance(result.get("config"), dict) else None
            if isinstance(demos_file, str) and demos_file:
                report.notes.append("trajectories not written: the points were fitted to a demonstration file "
                                    "(draw them with eval --demos FILE --plot)")
                drawable = False
                break
            if demos is None:
                try:
                    demos = lasa.load(shapes[s], data_dir)
                except Exception as error:
                    raise PlotError(f"{sweep_dir}: cannot load the demonstrations of '{shapes[s]}' to "
                                    f"draw its reproductions (give the data folder with --data): "
                                    f"{error}") from None
                if demos.demos[0].x.shape[1] != 2:
                    report.notes.append(f"trajectories not written: shape '{shapes[s]}' has d = "
                                        f"{demos.demos[0].x.shape[1]} (only d = 2 is drawn)")
                    drawable = False
                    break
            jobs.append((s, m, where, model_path, demos))
        if not drawable:
            break

    def reproduce(job):
        s, m, where, model_path, demos = job
        try:
            model = load(model_path)
            import warnings
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                paths = [model.rollout(d.x[0], d.t) for d in demos.demos]
            return s, m, ([d.x for d in demos.demos], paths), None
        except Exception as error:  # a damaged model file or a failed rollout: draw the rest
            return s, m, None, where + str(error)

    any_model = False
    if drawable and jobs:
        with concurrent.futures.ThreadPoolExecutor(max_workers=threads) as pool:
            for s, m, panel, problem in pool.map(reproduce, jobs):
                if problem:
                    report.missing_models.append(problem)
                else:
                    panels[s][m] = panel
                    any_model = True

    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as error:
        raise PlotError(f"{out_dir}: cannot create the folder ({error.strerror})") from None
    report.out_dir = out_dir
    staged: List = []
    try:
        rmse = [[mean(cells[s][m], "rmse") for m in range(len(methods))] for s in range(len(shapes))]
        seconds = [[mean(cells[s][m], "fit_seconds") for m in range(len(methods))] for s in range(len(shapes))]
        rmse_bar_chart(f"{title}: mean RMSE of the reproductions", "RMSE (normalised)", shapes, methods,
                       rmse, output("rmse"), staged=staged)
        relative_time_bar_chart(f"{title}: fit time relative to the fastest method", shapes, methods,
                                seconds, output("fit_time"), staged=staged)
        if drawable and any_model:
            shape_grid_figure(f"{title}: reproductions", shapes[:grid_shapes], methods, panels,
                              output("trajectories"), staged=staged)
        elif drawable:
            report.notes.append("trajectories not written: no point has a saved model (set save_models = true)")
        curve = list(curve_shapes) if curve_shapes else list(shapes)
        traces = [[cost_trace(cells[shapes.index(shape)][m][0]["result"]) if cells[shapes.index(shape)][m]
                   else None for m in range(len(methods))] for shape in curve]
        cost_versus_time_figure(f"{title}: solver cost against wall time", curve, methods, traces,
                                output("cost_vs_time"), staged=staged)

        for m, method in enumerate(methods):
            entry = dict(method=method, shapes=0, points=0, verdicts={v: 0 for v in VERDICTS})
            means = {"rmse": [], "dtw_per_length": [], "fit_seconds": []}
            for s in range(len(shapes)):
                cell = cells[s][m]
                if not cell:
                    continue
                entry["shapes"] += 1
                entry["points"] += len(cell)
                for p in cell:
                    entry["verdicts"][p["verdict"]] += 1
                for metric in means:
                    means[metric].append(mean(cell, metric))
            for metric, values in means.items():
                entry["mean_" + metric] = _finite_mean(values)
            report.summary.append(entry)
        summary_path = os.path.join(out_dir, "summary.md")
        _require_writable(summary_path)
        _save_text(_format_summary(sweep_dir, f"{title}: headline table", report), summary_path, staged)
        report.files.append(summary_path)
        _commit(staged)
    finally:
        for temporary, _ in staged:
            _remove(temporary)
    return report


def _format_summary(sweep_dir: str, title: str, report: StudyReport) -> str:
    lines = [f"# {title}", ""]
    head = f"Sweep `{sweep_dir}`: {report.ok_points} ok points"
    if report.left_out_points:
        head += f", {report.left_out_points} failed points left out"
    lines += [head + f". Methods by: {', '.join(report.method_keys)}.",
              "Means over the shapes present of each shape's mean over its points (seeds);",
              "verdicts counted over points.", "",
              "| method | shapes | points | mean RMSE | mean DTW/length | mean fit s |"
              + "".join(f" {v} |" for v in VERDICTS),
              "|---|--:|--:|--:|--:|--:|" + "--:|" * len(VERDICTS)]
    for m in report.summary:
        lines.append(f"| {m['method']} | {m['shapes']} | {m['points']} | {_format4(m['mean_rmse'])} | "
                     f"{_format4(m['mean_dtw_per_length'])} | {_format4(m['mean_fit_seconds'])} |"
                     + "".join(f" {m['verdicts'][v]} |" for v in VERDICTS))
    lines += ["", f"Shapes ({len(report.shapes)}): {', '.join(report.shapes)}."]
    if report.missing_models:
        lines += ["", "Drawn without reproductions:"] + [f"- {line}" for line in report.missing_models]
    if report.notes:
        lines += ["", "Notes:"] + [f"- {line}" for line in report.notes]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- command line

class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise PlotError(message)


def _comma_list(text: str) -> List[str]:
    items = [item for item in text.split(",")]
    if any(not item for item in items):
        raise argparse.ArgumentTypeError(f"'{text}': empty item in a comma-separated list")
    return items


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m diffeoflow.plot", description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    commands.add_parser("check", help="exit 0 when matplotlib and the bindings can be imported")
    model = commands.add_parser("model", help="the figure of one model (as `diffeoflow eval --plot`)")
    model.add_argument("model", help="model file written by `diffeoflow fit`")
    model.add_argument("--rollouts", required=True, help="`diffeoflow eval --rollouts` CSV")
    model.add_argument("--out", required=True, help="figure file (.svg or .png)")
    model.add_argument("--demos", help="the demonstrations as `diffeoflow data --csv` writes them (as "
                       "`diffeoflow eval --plot` passes them) [default: the model's LASA shape from --data]")
    model.add_argument("--data", help="LASA data folder [default: DIFFEOFLOW_DATA, then data/lasa]")
    model.add_argument("--note", default="", help="a line under the title (e.g. the verdict)")
    study = commands.add_parser("study", help="the figures of a finished sweep (as `diffeoflow figures`)")
    study.add_argument("dir")
    study.add_argument("--out-dir")
    study.add_argument("--methods", type=_comma_list)
    study.add_argument("--data")
    study.add_argument("--format", default="png")
    study.add_argument("--curve-shapes", type=_comma_list)
    study.add_argument("--max-grid-shapes", type=int, default=0)
    study.add_argument("--threads", type=int, default=1)
    return parser


def _core_errors() -> tuple:
    from . import _core
    return (_core.InputError, _core.NumericalError)


def main(argv: Optional[Sequence[str]] = None) -> int:
    try:
        args = _parser().parse_args(argv)
        if args.command == "check":
            _pyplot()
        elif args.command == "model":
            figure_format(args.out)
            _require_writable(args.out)
            _pyplot()
            from . import lasa
            from .model import load
            model = load(args.model)
            rollouts = read_rollouts_csv(args.rollouts)
            if args.demos and args.data:
                raise PlotError("give --demos (a CSV of the demonstrations) or --data (a LASA folder), not both")
            demos = read_rollouts_csv(args.demos) if args.demos else lasa.load(model.shape, args.data)
            model_figure(model, demos, rollouts, args.out, ModelFigureOptions(note=args.note))
        else:
            report = study_figures(args.dir, args.out_dir, args.methods, args.data, args.format,
                                   args.curve_shapes, args.max_grid_shapes, args.threads)
            for note in report.notes:
                print(f"note: {note}", file=sys.stderr)
            for missing in report.missing_models:
                print(f"no reproductions: {missing}", file=sys.stderr)
            print(f"figures of {args.dir}: {report.ok_points} ok points ({report.left_out_points} failed "
                  f"left out), {len(report.shapes)} shapes x {len(report.methods)} methods by "
                  + " ".join(report.method_keys))
            for file in report.files:
                print(f"wrote {file}")
    except PlotError as error:
        print(f"diffeoflow: error: {error}", file=sys.stderr)
        return 1
    except (_core_errors() + (OSError, ValueError)) as error:
        print(f"diffeoflow: error: {' '.join(str(error).split())}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
