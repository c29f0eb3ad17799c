"""``python -m rl.plot RUN_DIR ... --out FIG.png [--smooth N] [--title TEXT]``: the convergence curves of runs.

Four panels against the training episode, from each run's metrics.csv: the UE reward and the UAV reward
(means per agent per slot), E_total (``weighted_energy_j``: the objective, J per episode) and the share of
UE-slots that met their deadline on the worst-case basis (``deadline_met_wc``). Runs are grouped as rl.compare
groups them (algorithm, flight mode, the PPO settings changed; the runs of one group must differ in nothing
but the seed); each group is one line, the mean over its runs, in a band of one standard deviation either
side (over its runs, as rl.compare's table; a group of one run has no band). A group's curves end where its
shortest run ends (a run still training is plotted as far as it has come). ``--smooth N`` first replaces each
run's values by their trailing mean over N episodes (over fewer at the start).

The figure is drawn with matplotlib's Agg renderer (no display needed) and written atomically; the suffix of
``--out`` picks the format (.png, .pdf or .svg), and an existing figure there is replaced: it is drawn from the
runs again at any time.
"""

from __future__ import annotations

import argparse
import csv
import io
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mec.cli import parse_count, run_cli
from rl.compare import check_one_config_per_group, group_name
from rl.config import TrainConfig
from rl.trainer import CONFIG, METRICS
from uavflight.atomic import write_bytes_atomic

PROG = "python -m rl.plot"
#: metrics.csv column -> the panel's axis label, in the order drawn.
PANELS = {
    "ue_reward": "UE reward (per UE and slot)",
    "uav_reward": "UAV reward (per UAV and slot)",
    "weighted_energy_j": "E_total (J per episode)",
    "deadline_met_wc": "deadline met (share, worst case)",
}
FORMATS = ("png", "pdf", "svg")


@dataclass(frozen=True)
class RunMetrics:
    """One run's curves: its config, and (E,) arrays of the episode numbers and of every PANELS column."""

    run: Path
    config: TrainConfig
    episode: NDArray[np.int64]
    values: dict[str, NDArray[np.float64]]


@dataclass(frozen=True)
class GroupCurve:
    """One group's line: the runs in it, the episodes they all have, and per PANELS column the mean and the
    standard deviation over the runs at each of those episodes."""

    name: str
    runs: tuple[Path, ...]
    episode: NDArray[np.int64]
    mean: dict[str, NDArray[np.float64]]
    std: dict[str, NDArray[np.float64]]


def read_run(run: Path) -> RunMetrics:
    """A run folder's config.json and the PANELS columns of its metrics.csv (ValueError naming the file and
    what is wrong with it)."""
    config_path, metrics_path = run / CONFIG, run / METRICS
    if not config_path.is_file() or not metrics_path.is_file():
        raise ValueError(f"{run}: not a run folder of python -m rl.train (needs {CONFIG} and {METRICS})")
    config = TrainConfig.from_file(config_path)
    with metrics_path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        missing = [c for c in ("episode", *PANELS) if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{metrics_path}: no column {', '.join(missing)} (not rl.train's metrics)")
        rows = list(reader)
    if not rows:
        raise ValueError(f"{metrics_path}: no episodes yet")
    try:
        columns = {key: np.array([float(r[key]) for r in rows]) for key in ("episode", *PANELS)}
    except (TypeError, ValueError):
        raise ValueError(f"{metrics_path}: a value that is not a number") from None
    order = np.argsort(columns["episode"], kind="stable")
    episode = columns.pop("episode")[order].astype(np.int64)
    return RunMetrics(run, config, episode, {key: values[order] for key, values in columns.items()})


def trailing_mean(values: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """Each value replaced by the mean of it and the window - 1 before it (fewer at the start)."""
    if window < 1:
        raise ValueError(f"window = {window!r}: must be a whole number >= 1")
    sums = np.cumsum(np.concatenate(([0.0], values)))
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(ends - window, 0)
    return (sums[ends] - sums[starts]) / (ends - starts)


def group_curves(runs: list[RunMetrics], smooth: int = 1) -> list[GroupCurve]:
    """The runs' groups (rl.compare's), each as its mean and band over its runs (module docstring)."""
    check_one_config_per_group([r.run for r in runs], [r.config for r in runs])
    groups: dict[str, list[RunMetrics]] = defaultdict(list)
    for run in runs:
        groups[group_name(run.config)].append(run)
    curves = []
    for name, members in groups.items():
        length = min(len(m.episode) for m in members)
        episode = members[0].episode[:length]
        for m in members[1:]:
            if not np.array_equal(m.episode[:length], episode):
                raise ValueError(f"{m.run} and {members[0].run}: their {METRICS} do not number the episodes alike")
        mean, std = {}, {}
        for key in PANELS:
            stacked = np.stack([trailing_mean(m.values[key], smooth)[:length] for m in members])
            mean[key], std[key] = stacked.mean(axis=0), stacked.std(axis=0)
        curves.append(GroupCurve(name, tuple(m.run for m in members), episode, mean, std))
    return curves


def figure_format(out: Path) -> str:
    """The image format that out's suffix names (ValueError for any other: --out names a figure)."""
    suffix = out.suffix.lower().lstrip(".")
    if suffix not in FORMATS:
        raise ValueError(f"--out {out}: the suffix picks the figure's format: .png, .pdf or .svg")
    return suffix


def draw(curves: list[GroupCurve], out: Path, *, title: str | None = None, smooth: int = 1) -> None:
    """The four panels of the module docstring, written atomically to out."""
    fmt = figure_format(out)
    # The object-oriented interface on the Agg canvas: no pyplot, no display, no global backend switched.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    for ax, (key, label) in zip(axes, PANELS.items(), strict=True):
        for curve in curves:
            seeds = len(curve.runs)
            line = ax.plot(curve.episode, curve.mean[key], label=f"{curve.name} ({seeds} seed{'s' * (seeds > 1)})")
            if seeds > 1:
                low, high = curve.mean[key] - curve.std[key], curve.mean[key] + curve.std[key]
                ax.fill_between(curve.episode, low, high, color=line[0].get_color(), alpha=0.2, linewidth=0)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[2:]:
        ax.set_xlabel("training episode")
    # Below the panels, not inside one: a variant's name (its --set settings) can be wider than a panel.
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", fontsize="small")
    note = "mean ± 1 std over seeds" + (f", trailing mean over {smooth} episodes" if smooth > 1 else "")
    fig.suptitle(f"{title}\n{note}" if title else note, fontsize="medium")
    buffer = io.BytesIO()
    fig.savefig(buffer, format=fmt, dpi=120)
    write_bytes_atomic(out, buffer.getvalue())


# --------------------------------------------------------------------------------------------------
# The command line


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="run folders of python -m rl.train")
    p.add_argument("--out", type=Path, required=True, metavar="FIG", help="the figure to write: .png, .pdf or .svg")
    p.add_argument(
        "--smooth", type=parse_count, default=1, metavar="N", help="trailing mean over N episodes (default 1: none)"
    )
    p.add_argument("--title", metavar="TEXT", help="a title above the panels")
    return p


def _run(args: argparse.Namespace) -> int:
    figure_format(args.out)  # before any run is read
    curves = group_curves([read_run(run) for run in args.runs], args.smooth)
    draw(curves, args.out, title=args.title, smooth=args.smooth)
    print(f"{args.out}: {', '.join(PANELS)} against the episode")
    for curve in curves:
        print(
            f"  {curve.name}: {len(curve.runs)} run(s), episodes {curve.episode[0]}..{curve.episode[-1]}, last "
            + ", ".join(f"{key} {curve.mean[key][-1]:.4g}" for key in PANELS)
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, _run)


if __name__ == "__main__":
    raise SystemExit(main())
