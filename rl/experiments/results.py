"""A figure's tables: results.csv (one row per scheme x x-value x seed, every metric of an episode summary),
summary.csv (per scheme x x-value: the mean and the 95 % confidence interval over the seeds, Student t, as
the paper reports) and summary.md (the figure's main metrics as a markdown table).

A learner has two rows per seed: ``action`` = ``sampled`` (its stochastic policy, as trained: the figures'
main number, and what rl.train's summary.json reports) and ``decision`` (its deterministic decision,
rl.decision); a
non-learning scheme one, ``own``; the convergence figure's rows are the training episodes (``training``,
from each run's metrics.csv, x = the episode).

results.csv's columns: figure; scheme (the --algo or --policy name) and label (the paper's name); action;
x_name and x_value (what the figure varies: num_ues, num_uavs, energy_weight, complexity_error_cpb,
csi_error_rel, episode, eval_flight); series (Figs. 8, 9: the interval of c_z or of the task size);
train_flight (a learner's) and eval_flight; seed (the training seed) and eval_seed (the held-out worlds'); episodes
(of training) and slots (per episode); eval_worlds; run (the run folder, relative to DIR); train_wall_s (the
run's summary.json) and eval_wall_s; then every metric of mec.episode_stats.SUMMARY_KEYS, each the mean over
the evaluation worlds (energies in J per episode, rewards per agent and slot, shares of UE-slots).
summary.csv's: the same first nine, seeds, then ``METRIC_mean`` and ``METRIC_ci95`` (the half-width: the
interval is mean ± it; empty of meaning, nan, for one seed) for every metric.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from mec.episode_stats import SUMMARY_KEYS
from rl.experiments.figures import FigureName, FigureSpec
from rl.experiments.jobs import BASELINE_ACTION
from rl.experiments.plan import Entry, Plan
from rl.trainer import METRICS, SUMMARY
from uavflight.atomic import write_bytes_atomic

#: results.csv: who and where, then every figure of mec.episode_stats.SUMMARY_KEYS.
ID_COLUMNS = ("figure", "scheme", "label", "action", "x_name", "x_value", "series", "train_flight", "eval_flight")
RESULT_COLUMNS = (
    *ID_COLUMNS,
    "seed",
    "eval_seed",
    "episodes",
    "slots",
    "eval_worlds",
    "run",
    "train_wall_s",
    "eval_wall_s",
    *SUMMARY_KEYS,
)
#: summary.csv: per group of ID_COLUMNS, the seeds and each metric's mean and 95 % half-width.
SUMMARY_COLUMNS = (*ID_COLUMNS, "seeds", *(f"{k}_{s}" for k in SUMMARY_KEYS for s in ("mean", "ci95")))
TRAINING_ACTION = "training"
MAIN_ACTIONS = ("sampled", BASELINE_ACTION)  # what the figures plot; "decision" goes to the second table
CONFIDENCE = 0.95
#: The convergence table: each run's mean over its last episodes (rl.compare's --last).
LAST_EPISODES = 20


def t_interval(values: Iterable[float], confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The mean of values and the half-width of its Student-t confidence interval (nan for one value)."""
    x = np.asarray(list(values), dtype=float)
    if x.size == 0:
        raise ValueError("t_interval: no values")
    mean = float(x.mean())
    if x.size == 1:
        return mean, math.nan
    t = float(stats.t.ppf(0.5 + confidence / 2, df=x.size - 1))
    return mean, t * float(x.std(ddof=1)) / math.sqrt(x.size)


# --------------------------------------------------------------------------------------------------
# Rows


def _read_json(path: Path) -> Any:
    return json.loads(path.read_text())


def result_rows(plan: Plan) -> list[dict[str, Any]]:
    """Every row of results.csv, from the finished runs and evaluations in plan.out."""
    rows: list[dict[str, Any]] = []
    for entry in plan.entries:
        rows.extend(_entry_rows(plan, entry))
    return rows


def _base(plan: Plan, entry: Entry) -> dict[str, Any]:
    budget = plan.budget
    train = entry.train
    train_wall = ""
    if train is not None:
        summary = _read_json(plan.out / train.rel_dir / SUMMARY)
        train_wall = summary["train_wall_s"]
    return {
        "figure": plan.figure.name.value,
        "scheme": entry.scheme.key,
        "label": entry.scheme.label,
        "x_name": plan.figure.x_name,
        "x_value": entry.x_value,
        "series": entry.point.series,
        "train_flight": entry.train_flight.value if entry.train_flight else "",
        "eval_flight": entry.eval_flight.value if entry.eval_flight else "",
        "seed": entry.seed,
        "eval_seed": entry.evaluation.seed if entry.evaluation else "",
        "episodes": budget.episodes if train else "",
        "slots": budget.slots,
        "eval_worlds": entry.evaluation.worlds if entry.evaluation else "",
        "run": train.rel_dir if train else "",
        "train_wall_s": train_wall,
    }


def _entry_rows(plan: Plan, entry: Entry) -> list[dict[str, Any]]:
    base = _base(plan, entry)
    if entry.evaluation is None:  # the convergence figure: the training episodes
        assert entry.train is not None
        with (plan.out / entry.train.rel_dir / METRICS).open(newline="") as handle:
            episodes = list(csv.DictReader(handle))
        return [
            {
                **base,
                "action": TRAINING_ACTION,
                "x_value": int(r["episode"]),
                "eval_wall_s": "",
                **{k: float(r[k]) for k in SUMMARY_KEYS},
            }
            for r in episodes
        ]
    held = _read_json(plan.out / entry.evaluation.rel_path)["results"]
    return [
        {**base, "action": action, "eval_wall_s": part["wall_s"], **{k: part["figures"][k] for k in SUMMARY_KEYS}}
        for action, part in held.items()
    ]


def summary_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per group of ID_COLUMNS (in the order first seen): the seed count and every metric's mean and CI."""
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        groups[tuple(row[c] for c in ID_COLUMNS)].append(row)
    out = []
    for key, members in groups.items():
        summary: dict[str, Any] = dict(zip(ID_COLUMNS, key, strict=True))
        summary["seeds"] = len(members)
        for metric in SUMMARY_KEYS:
            summary[f"{metric}_mean"], summary[f"{metric}_ci95"] = t_interval(float(m[metric]) for m in members)
        out.append(summary)
    return out


def csv_bytes(rows: list[dict[str, Any]], columns: tuple[str, ...]) -> bytes:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=columns, extrasaction="raise", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return text.getvalue().encode()


def write_csv(path: Path, rows: list[dict[str, Any]], columns: tuple[str, ...]) -> None:
    write_bytes_atomic(path, csv_bytes(rows, columns))


# --------------------------------------------------------------------------------------------------
# The markdown table

#: A metric's name in the tables and plots.
METRIC_LABELS = {
    "weighted_energy_j": "E_total (J)",
    "ue_energy_j": "UE energy (J)",
    "uav_energy_j": "UAV energy (J)",
    "ue_reward": "UE reward",
    "uav_reward": "UAV reward",
    "deadline_met_wc": "deadline met (worst case)",
    "energy_uav_fly_j": "flight energy (J)",
    "tracking_error_max_m": "tracking error max (m)",
    "csi_error_exceeded": "CSI bound exceeded (share)",
}


def metric_label(metric: str) -> str:
    return METRIC_LABELS.get(metric, metric)


def cell(mean: float, half: float) -> str:
    """mean to four significant digits (whole numbers from 1000 on), and the half-width to the same decimals."""
    magnitude = math.floor(math.log10(abs(mean))) if mean != 0 and math.isfinite(mean) else 0
    decimals = min(max(3 - magnitude, 0), 6)
    shown = f"{mean:.{decimals}f}"
    return shown if math.isnan(half) else f"{shown} ± {half:.{decimals}f}"


def row_name(summary: dict[str, Any], figure: FigureSpec) -> str:
    name = summary["label"]
    if summary["series"]:
        name += f", {summary['series']}"
    if figure.name is FigureName.FLIGHT and summary["train_flight"]:
        name += f" (trained {summary['train_flight']})"
    return name


def markdown(figure: FigureSpec, summaries: list[dict[str, Any]], rows: list[dict[str, Any]]) -> str:
    """The figure's tables: its main metrics with the learners' sampled policy and the non-learning schemes,
    then the learners' deterministic decisions; the convergence figure: each run's last episodes."""
    if figure.trains_only:
        return _convergence_markdown(figure, rows)
    parts = []
    second = (("decision",), "Learners with their deterministic decision (rl.decision)")
    for actions, heading in ((MAIN_ACTIONS, ""), second):
        chosen = [s for s in summaries if s["action"] in actions]
        if not chosen:
            continue
        if heading:
            parts.append(f"{heading}:\n")
        parts.append(_flight_table(figure, chosen) if figure.name is FigureName.FLIGHT else _x_tables(figure, chosen))
    return "\n".join(parts)


def _x_tables(figure: FigureSpec, chosen: list[dict[str, Any]]) -> str:
    """One table per metric: a row per scheme (and series), a column per x-value."""
    xs = list(dict.fromkeys(s["x_value"] for s in chosen))
    out = []
    for metric in figure.metrics:
        cells: dict[str, dict[str, str]] = defaultdict(dict)
        for s in chosen:
            cells[row_name(s, figure)][s["x_value"]] = cell(s[f"{metric}_mean"], s[f"{metric}_ci95"])
        lines = [
            f"{metric_label(metric)} against {figure.x_label}:\n",
            "| scheme | " + " | ".join(f"{figure.x_name} = {x}" for x in xs) + " |",
            "|---|" + "---|" * len(xs),
        ]
        lines += [f"| {name} | " + " | ".join(by_x.get(x, "") for x in xs) + " |" for name, by_x in cells.items()]
        out.append("\n".join(lines) + "\n")
    return "\n".join(out)


def _flight_table(figure: FigureSpec, chosen: list[dict[str, Any]]) -> str:
    lines = [
        "| scheme | evaluated in | " + " | ".join(metric_label(m) for m in figure.metrics) + " |",
        "|---|---|" + "---|" * len(figure.metrics),
    ]
    for s in chosen:
        values = " | ".join(cell(s[f"{m}_mean"], s[f"{m}_ci95"]) for m in figure.metrics)
        lines.append(f"| {row_name(s, figure)} | {s['eval_flight']} | {values} |")
    return "\n".join(lines) + "\n"


def _convergence_markdown(figure: FigureSpec, rows: list[dict[str, Any]]) -> str:
    """Per learner: the mean over seeds (and 95 % CI) of each run's mean over its last LAST_EPISODES episodes."""
    per_run: dict[tuple[str, str], dict[int, list[dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        per_run[(r["label"], r["train_flight"])][r["seed"]].append(r)
    lines = [
        f"Each run's mean over its last {LAST_EPISODES} training episodes (sampled policy, as trained), mean ± 95 % "
        "CI over seeds:\n",
        "| scheme | flight | seeds | " + " | ".join(metric_label(m) for m in figure.metrics) + " |",
        "|---|---|---|" + "---|" * len(figure.metrics),
    ]
    for (label, flight), seeds in per_run.items():
        cells = []
        for metric in figure.metrics:
            tails = [np.mean([float(r[metric]) for r in episodes[-LAST_EPISODES:]]) for episodes in seeds.values()]
            cells.append(cell(*t_interval(tails)))
        lines.append(f"| {label} | {flight} | {len(seeds)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
