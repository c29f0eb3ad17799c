"""A figure's PNG, drawn with matplotlib's Agg renderer (no display) and written atomically.

Line figures (ues, uavs, omega, complexity, csi): each metric a panel against the x-value, each scheme (and
series) a line of means over the seeds with its 95 % confidence interval as error bars; learners solid with
their sampled policy, non-learning schemes dashed. ``convergence``: the UE and the UAV reward per training
episode, the mean over seeds in its 95 % band (each run first smoothed by rl.plot's trailing mean).
``flight``: bars per scheme, one per evaluation flight mode, a panel per metric. ``trajectories``: the UE
map and every UAV's flown path in the first evaluation world, one panel per action of the policy.
"""

from __future__ import annotations

import io
import math
import textwrap
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from rl.experiments.figures import FigureName, FigureSpec
from rl.experiments.results import CONFIDENCE, MAIN_ACTIONS, TRAINING_ACTION, metric_label, row_name
from rl.plot import trailing_mean
from uavflight.atomic import write_bytes_atomic


def _figure(rows: int, cols: int, width: float, height: float) -> tuple[Any, Any]:
    # The object-oriented interface on the Agg canvas, as rl.plot: no pyplot, no global backend switched.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, np.atleast_1d(fig.subplots(rows, cols, squeeze=False).ravel())


def _save(fig: Any, out: Path) -> None:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    write_bytes_atomic(out, buffer.getvalue())


def draw(
    figure: FigureSpec,
    summaries: list[dict[str, Any]],
    rows: list[dict[str, Any]],
    note: str,
    out: Path,
    smooth: int = 1,
    paths: dict[str, Any] | None = None,
) -> None:
    """The figure's PNG at out (module docstring); note goes under the title (the budget, what is shown)."""
    if figure.name is FigureName.CONVERGENCE:
        fig = _convergence(figure, rows, smooth)
    elif figure.name is FigureName.FLIGHT:
        fig = _flight(figure, summaries)
    elif figure.name is FigureName.TRAJECTORIES:
        if not paths:
            raise ValueError("the trajectories figure needs the recorded paths of an evaluation")
        fig = _trajectories(paths)
    else:
        fig = _lines(figure, summaries)
    width = int(fig.get_figwidth() * 9.5)
    fig.suptitle(f"{figure.title} ({figure.paper})\n" + textwrap.fill(note, width), fontsize="medium")
    _save(fig, out)


def _lines(figure: FigureSpec, summaries: list[dict[str, Any]]) -> Any:
    fig, axes = _figure(1, len(figure.metrics), max(8.0, 6.5 * len(figure.metrics)), 5.2)
    lines: dict[str, list[dict[str, Any]]] = defaultdict(list)
    learners = set()
    for s in summaries:
        if s["action"] in MAIN_ACTIONS:
            lines[row_name(s, figure)].append(s)
            if s["action"] != MAIN_ACTIONS[-1]:
                learners.add(row_name(s, figure))
    xs = sorted({float(s["x_value"]) for group in lines.values() for s in group})
    for ax, metric in zip(axes, figure.metrics, strict=True):
        for i, (name, points) in enumerate(lines.items()):
            x = _dodged(np.array([float(p["x_value"]) for p in points]), i, len(lines), xs, figure.log_x)
            mean = np.array([p[f"{metric}_mean"] for p in points])
            half = np.array([p[f"{metric}_ci95"] for p in points])
            ax.errorbar(
                x,
                mean,
                yerr=None if np.isnan(half).all() else np.nan_to_num(half),
                label=name,
                marker="o",
                capsize=3,
                linestyle="-" if name in learners else "--",
            )
        if figure.log_x:
            ax.set_xscale("log")
        ax.set_xticks(xs, [f"{x:g}" for x in xs])
        ax.set_xlabel(figure.x_label)
        ax.set_ylabel(metric_label(metric))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="small")
    return fig


def _dodged(x: np.ndarray, i: int, n: int, xs: list[float], log: bool) -> np.ndarray:
    """x moved a little sideways for line i of n, so that the error bars at one x-value do not hide each other."""
    if n < 2 or len(xs) < 2:
        return x
    share = 0.012 * (i - (n - 1) / 2)
    if log:
        return x * (xs[-1] / xs[0]) ** share
    return x + share * (xs[-1] - xs[0])


def _band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean over axis 0 and the 95 % Student-t half-width (zero for one run)."""
    n = values.shape[0]
    mean = values.mean(axis=0)
    if n < 2:
        return mean, np.zeros_like(mean)
    t = float(stats.t.ppf(0.5 + CONFIDENCE / 2, df=n - 1))
    return mean, t * values.std(axis=0, ddof=1) / math.sqrt(n)


def _convergence(figure: FigureSpec, rows: list[dict[str, Any]], smooth: int) -> Any:
    fig, axes = _figure(1, len(figure.metrics), 6.5 * len(figure.metrics), 4.8)
    runs: dict[str, dict[int, list[dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if r["action"] == TRAINING_ACTION:
            runs[r["label"]][r["seed"]].append(r)
    for ax, metric in zip(axes, figure.metrics, strict=True):
        for label, seeds in runs.items():
            length = min(len(episodes) for episodes in seeds.values())
            episode = np.array([r["x_value"] for r in next(iter(seeds.values()))[:length]])
            stacked = np.stack(
                [trailing_mean(np.array([float(r[metric]) for r in eps[:length]]), smooth) for eps in seeds.values()]
            )
            mean, half = _band(stacked)
            line = ax.plot(episode, mean, label=f"{label} ({len(seeds)} seed{'s' * (len(seeds) > 1)})")
            ax.fill_between(episode, mean - half, mean + half, color=line[0].get_color(), alpha=0.2, linewidth=0)
        ax.set_xlabel("training episode")
        ax.set_ylabel(f"{metric_label(metric)} (per agent and slot)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="small")
    return fig


def _flight(figure: FigureSpec, summaries: list[dict[str, Any]]) -> Any:
    cols = 3
    fig, axes = _figure(math.ceil(len(figure.metrics) / cols), cols, 15, 8)
    chosen = [s for s in summaries if s["action"] in MAIN_ACTIONS]
    names = list(dict.fromkeys(row_name(s, figure) for s in chosen))
    modes = list(figure.x_values)
    width = 0.8 / len(modes)
    for ax, metric in zip(axes, figure.metrics, strict=False):
        for i, mode in enumerate(modes):
            by_name = {row_name(s, figure): s for s in chosen if s["eval_flight"] == mode}
            mean = np.array([by_name[n][f"{metric}_mean"] if n in by_name else np.nan for n in names])
            half = np.array([by_name[n][f"{metric}_ci95"] if n in by_name else np.nan for n in names])
            x = np.arange(len(names)) + (i - (len(modes) - 1) / 2) * width
            ax.bar(x, mean, width, yerr=np.nan_to_num(half), capsize=3, label=f"evaluated {mode}")
        ax.set_xticks(np.arange(len(names)), names, rotation=20, ha="right", fontsize="small")
        ax.set_ylabel(metric_label(metric))
        ax.grid(alpha=0.3, axis="y")
    for ax in axes[len(figure.metrics) :]:
        ax.set_visible(False)
    axes[0].legend(fontsize="small")
    return fig


def _trajectories(paths: dict[str, Any]) -> Any:
    """paths: action -> the evaluation's recorded paths (region_m, ue_xy_m (W, K, 2), uav_xy_m (W, N + 1, M, 2));
    world 0 is drawn."""
    fig, axes = _figure(1, len(paths), 6.2 * len(paths), 6.0)
    for ax, (action, recorded) in zip(axes, paths.items(), strict=True):
        ue = np.asarray(recorded["ue_xy_m"])[0]
        uav = np.asarray(recorded["uav_xy_m"])[0]
        ax.scatter(ue[:, 0], ue[:, 1], s=18, color="0.45", marker="s", label="UEs")
        for m in range(uav.shape[1]):
            line = ax.plot(uav[:, m, 0], uav[:, m, 1], linewidth=1.4, label=f"UAV {m}")
            color = line[0].get_color()
            ax.plot(*uav[0, m], marker="o", color=color, markersize=7)
            ax.plot(*uav[-1, m], marker="*", color=color, markersize=12)
        region = float(recorded["region_m"])
        ax.set_xlim(0.0, region)
        ax.set_ylim(0.0, region)
        ax.set_aspect("equal")
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.set_title(f"{action} actions ({uav.shape[0] - 1} slots; o start, * end)", fontsize="medium")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="small", loc="upper right")
    return fig
