"""``python -m rl.compare RUN_DIR ... [--last 20] [--baselines] [--json]``: the results table of several runs.

Runs are grouped by algorithm, flight mode and the PPO settings they changed from the defaults (their
config.json's ``mappo`` fields; ``bmappo/ruckig/ue_actor=autoregressive``, say), and runs of one group must
differ in nothing but the seed; for each group the table gives, per
figure, the mean and standard deviation over the group's seeds of each run's mean over its last
``--last`` training episodes (the issue's "mean +- std of the last 20 episodes"). ``--baselines``
adds the baselines of ``rl.baselines``, the uniform-random policy, the heuristic of ``mec.inspect`` and the
paper's Greedy (``mec.greedy``), evaluated on the same scenario and flight mode (``--baseline-episodes``
worlds, seeds 0..2), with progress on stderr. The convergence curves
themselves: ``python -m rl.plot RUN_DIR ... --out curves.png`` (the same grouping), or each run's TensorBoard
scalars (``tensorboard --logdir runs``).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from mec.cli import add_progress_arguments, parse_count, run_cli
from mec.config_io import to_jsonable
from mec.core import EnvConfig
from mec.progress import Progress
from rl.baselines import Baseline, controller_for
from rl.config import TrainConfig, config_differences
from rl.maddpg import MaddpgConfig
from rl.mappo import MappoConfig
from rl.trainer import CONFIG, METRICS, evaluation_episode

FIGURES = ("weighted_energy_j", "ue_energy_j", "uav_energy_j", "deadline_met_wc", "deadline_met_real", "ue_reward")
PROG = "python -m rl.compare"
BASELINE_SEEDS = 3  # seeds 0..2 (module docstring)


def run_figures(run: Path, last: int) -> tuple[str, dict[str, float], TrainConfig]:
    config_path, metrics_path = run / CONFIG, run / METRICS
    if not config_path.is_file() or not metrics_path.is_file():
        raise ValueError(f"{run}: not a run folder (needs {CONFIG} and {METRICS})")
    config = TrainConfig.from_json(config_path.read_text(), str(config_path))
    with metrics_path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    if len(rows) < last:
        raise ValueError(f"{run}: {len(rows)} episodes in {METRICS}, fewer than --last {last}")
    tail = rows[-last:]
    figures = {key: float(np.mean([float(r[key]) for r in tail])) for key in FIGURES}
    return group_name(config), figures, config


def group_name(config: TrainConfig) -> str:
    """algorithm/flight mode, then each PPO setting (``mappo.*``) the run changed from its default, as
    ``field=value``: a variant (another UE actor, another lambda) is a row of its own, named by how to get
    it with ``--set mappo.FIELD=VALUE``; for MADDPG its own settings (``maddpg.*``) instead."""
    name = f"{config.algo.value}/{config.env.flight.value}"
    own, default = (config.mappo, MappoConfig()) if config.algo.is_mappo else (config.maddpg, MaddpgConfig())
    default = to_jsonable(default)
    for key, value in to_jsonable(own).items():
        if value != default[key]:
            name += f"/{key}={','.join(map(str, value)) if isinstance(value, list) else value}"
    return name


def check_one_config_per_group(runs: list[Path], configs: list[TrainConfig]) -> None:
    """Refuse runs that would be averaged in one row but differ in more than their seed."""
    first: dict[str, tuple[Path, TrainConfig]] = {}
    for run, config in zip(runs, configs, strict=True):
        name = group_name(config)
        if name not in first:
            first[name] = (run, config)
            continue
        other_run, other = first[name]
        differences = config_differences(dataclasses.replace(other, seed=0), dataclasses.replace(config, seed=0))
        if differences:
            raise ValueError(
                f"{run} and {other_run} would share the row {name} but differ in more than the seed: "
                + "; ".join(differences[:3])
            )


def _baseline_env(config: TrainConfig) -> EnvConfig:
    """The run's environment as the baselines are evaluated in it (one in-process fleet: same numbers)."""
    return dataclasses.replace(config.env, fleet=dataclasses.replace(config.env.fleet, workers=1))


def baseline_envs(runs: list[Path], configs: list[TrainConfig]) -> dict[str, EnvConfig]:
    """One environment per flight mode among the runs; runs of one flight mode on different scenarios
    are refused, since one baseline row could not stand for both."""
    envs: dict[str, tuple[Path, EnvConfig]] = {}
    for run, config in zip(runs, configs, strict=True):
        env = _baseline_env(config)
        flight = env.flight.value
        if flight in envs and envs[flight][1] != env:
            raise ValueError(
                f"{run} and {envs[flight][0]}: {flight} runs on different environments; compare them apart "
                "or without --baselines"
            )
        envs.setdefault(flight, (run, env))
    return {flight: env for flight, (_, env) in envs.items()}


def baseline_figures(
    env: EnvConfig, baseline: Baseline, episodes: int, seeds: int, progress: Progress | None = None
) -> list[dict[str, float]]:
    out = []
    for seed in range(seeds):
        summary = evaluation_episode(env, controller_for(baseline, seed), episodes, seed, progress)
        out.append({key: float(np.mean(getattr(summary, key))) for key in FIGURES})
    return out


def table(groups: dict[str, list[dict[str, float]]]) -> str:
    lines = ["| policy | seeds | " + " | ".join(FIGURES) + " |", "|---|---|" + "---|" * len(FIGURES)]
    for name, runs in groups.items():
        cells = []
        for key in FIGURES:
            values = np.array([r[key] for r in runs])
            digits = 3 if abs(values.mean()) < 10 else 0
            cells.append(f"{values.mean():.{digits}f} ± {values.std():.{digits}f}")
        lines.append(f"| {name} | {len(runs)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="run folders of python -m rl.train")
    p.add_argument("--last", type=parse_count, default=20, help="training episodes averaged at the end of each run")
    p.add_argument(
        "--baselines", action="store_true", help="add the random policy, the heuristic and Greedy (rl.baselines)"
    )
    p.add_argument("--baseline-episodes", type=parse_count, default=20, help="worlds per baseline evaluation seed")
    p.add_argument("--json", action="store_true", help="print the groups as JSON instead of a table")
    add_progress_arguments(p)
    return p


def _run(args: argparse.Namespace) -> int:
    groups: dict[str, list[dict[str, float]]] = defaultdict(list)
    configs = []
    for run in args.runs:
        name, figures, config = run_figures(run, args.last)
        groups[name].append(figures)
        configs.append(config)
    check_one_config_per_group(args.runs, configs)
    envs = baseline_envs(args.runs, configs) if args.baselines else {}
    if envs:
        print(
            f"{PROG}: evaluating the baselines ({', '.join(b.value for b in Baseline)}) in the runs' "
            f"{' and '.join(envs)} environments, {BASELINE_SEEDS} seeds x {args.baseline_episodes} episodes each; "
            "the table goes to stdout",
            file=sys.stderr,
            flush=True,
        )
    slots = sum(env.params.scenario.num_slots for env in envs.values()) * len(Baseline) * BASELINE_SEEDS
    with Progress(
        slots, unit="slots", desc="baselines", enabled=bool(envs) and not args.no_progress, log_every_s=args.log_every
    ) as progress:
        for flight, env in envs.items():
            for baseline in Baseline:
                groups[f"{baseline.value}/{flight}"] = baseline_figures(
                    env, baseline, args.baseline_episodes, BASELINE_SEEDS, progress
                )
    if args.json:
        print(json.dumps(groups))
    else:
        print(table(groups))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, _run)


if __name__ == "__main__":
    raise SystemExit(main())
