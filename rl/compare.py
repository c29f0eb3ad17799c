"""``python -m rl.compare RUN_DIR ... [--last 20] [--baselines] [--json]``: the results table of several runs.

Runs are grouped by algorithm, flight mode and the PPO settings they changed from the defaults (their config.json's
``mappo`` fields; ``bmappo/ruckig/ue_actor=autoregressive``, say), and runs of one group must differ in nothing but
the seed; for each group the table gives, per figure (FIGURES: the UE and UAV rewards, E_total and its parts, the
deadline shares), the mean and standard deviation over the group's seeds of each run's mean over its last
``--last`` training episodes (the issue's "mean +- std of the last 20 episodes"). ``--baselines`` adds the
baselines of ``rl.baselines``, the uniform-random policy, the heuristic of ``mec.inspect`` and the paper's Greedy
(``mec.greedy``), evaluated on the same scenario and flight mode (``--baseline-episodes`` worlds, seeds 0..2,
rl.trainer.evaluation_episode's worlds), with progress on stderr; and the best-response rows of
``mec.best_response`` (its UEs-and-UAVs row, ``ue_uav_best``, with the UAVs hovering at their starts and at their
UEs' centroids, full knowledge per slot: ``best_response_start``, ``best_response_centroids``) on those very worlds
(rl.score; they total the energies without parting them: n/a there). The convergence curves themselves: ``python -m
rl.plot RUN_DIR ... --out curves.png`` (the same grouping), or each run's TensorBoard scalars (``tensorboard
--logdir runs``).

Every row also has ``ue_score``, the normalised UE score S = (R - R_random) / (R_ceiling - R_random) of rl.score
(R_ceiling: best_response_centroids' UE reward, a per-slot full-knowledge reference, not a bound: S > 1 is
possible). A baseline's S (and a best-response row's) is per seed on the very worlds of its own rows. A
learner's rows are training episodes, whose worlds change with every iteration; its S uses R_random and
R_ceiling over the baselines' worlds of its scenario (seeds 0..2 x ``--baseline-episodes``), the same
distribution of worlds, not the same draws (with 20 worlds a seed, the random policy's UE reward varies by
+- 0.004 from seed to seed: docs/results.md). The references are cached (rl.score, ``--reference-cache``)
and cost, the first time, one random evaluation and some 40-60 s per world-episode of best responses (60
world-episodes at the defaults; ``--baselines`` adds 60 more at the starts); ``--no-score`` leaves S out.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from mec.best_response import Placement
from mec.cli import add_progress_arguments, parse_count, run_cli
from mec.config_io import to_jsonable
from mec.core import EnvConfig
from mec.episode_stats import SUMMARY_KEYS
from mec.progress import Progress
from rl.baselines import Baseline, controller_for
from rl.config import TrainConfig, config_differences
from rl.distributions import PolicyDistribution
from rl.maddpg import MaddpgConfig
from rl.mappo import MappoConfig
from rl.score import (
    CEILING,
    CEILING_ROW,
    ReferenceCache,
    References,
    add_score_arguments,
    best_response_worlds,
    missing_best_response_slots,
    missing_world_slots,
    normalised_score,
    random_worlds,
    references,
)
from rl.trainer import CONFIG, METRICS, evaluation_episode

#: The rewards, then an episode summary's energies and deadline shares (the first of mec.episode_stats' keys).
FIGURES = ("ue_reward", "uav_reward", *SUMMARY_KEYS[: SUMMARY_KEYS.index("deadline_met_real") + 1])
#: The FIGURES mec.best_response's rows do not have (it totals the energies without parting them): n/a there.
BEST_RESPONSE_LACKS = ("energy_ue_local_j", "energy_ue_offload_j", "energy_uav_compute_j", "energy_uav_fly_j")
#: The normalised UE score of every row (rl.score), beside FIGURES.
SCORE = "ue_score"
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


#: The PPO settings that act on Beta heads only: a Gaussian (Pure-MAPPO) run's values of them change nothing.
BETA_ONLY_SETTINGS = ("beta_raw_scale", "beta_min_concentration")


def acting_config(config: TrainConfig) -> TrainConfig:
    """config with the settings that do not act on its algorithm at their defaults (BETA_ONLY_SETTINGS for a
    Gaussian policy), so that runs which train alike share a row whatever those settings say."""
    if not config.algo.is_mappo or config.algo.distribution is not PolicyDistribution.GAUSSIAN:
        return config
    default = MappoConfig()
    inert = {name: getattr(default, name) for name in BETA_ONLY_SETTINGS}
    return dataclasses.replace(config, mappo=dataclasses.replace(config.mappo, **inert))


def group_name(config: TrainConfig) -> str:
    """algorithm/flight mode, then each PPO setting (``mappo.*``) the run changed from its default, as
    ``field=value``: a variant (another UE actor, another lambda) is a row of its own, named by how to get
    it with ``--set mappo.FIELD=VALUE``; for MADDPG its own settings (``maddpg.*``) instead. Settings that do
    not act on the algorithm (acting_config) are not named."""
    config = acting_config(config)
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
        differences = config_differences(
            dataclasses.replace(acting_config(other), seed=0), dataclasses.replace(acting_config(config), seed=0)
        )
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
    env: EnvConfig,
    baseline: Baseline,
    episodes: int,
    seeds: int,
    progress: Progress | None = None,
    cache: ReferenceCache | None = None,
) -> list[dict[str, float]]:
    """The FIGURES of a baseline per seed, each the mean over that seed's evaluation worlds; the random
    policy's read from (or stored in) the cache of rl.score's references, which are its very numbers."""
    out = []
    for seed in range(seeds):
        if baseline is Baseline.RANDOM and cache is not None:
            worlds = random_worlds(env, episodes, seed, cache)
            out.append({key: float(np.mean([w[key] for w in worlds])) for key in FIGURES})
            if progress is not None:
                progress.update(env.params.scenario.num_slots)
            continue
        summary = evaluation_episode(env, controller_for(baseline, seed), episodes, seed, progress)
        out.append({key: float(np.mean(getattr(summary, key))) for key in FIGURES})
    return out


#: The best-response rows of --baselines: name -> where the UAVs hover (mec.best_response.Placement).
BEST_RESPONSE_ROWS = {"best_response_start": Placement.START, "best_response_centroids": Placement.CENTROIDS}


def best_response_figures(
    env: EnvConfig, placement: Placement, episodes: int, seeds: int, cache: ReferenceCache, progress: Progress | None
) -> list[dict[str, float]]:
    """mec.best_response's ue_uav_best row per seed on the baselines' evaluation worlds (rl.score), FIGURES each
    the mean over the worlds."""
    config = dataclasses.replace(CEILING, placement=placement)
    out = []
    for seed in range(seeds):
        worlds = best_response_worlds(env, episodes, seed, config, cache, progress)
        out.append(
            {
                key: None if key in BEST_RESPONSE_LACKS else float(np.mean([w[CEILING_ROW][key] for w in worlds]))
                for key in FIGURES
            }
        )
    return out


def table(groups: dict[str, list[dict[str, Any]]]) -> str:
    """The markdown table: FIGURES, then ue_score where the rows have it ("n/a" where S is undefined)."""
    keys = FIGURES + ((SCORE,) if any(SCORE in r for runs in groups.values() for r in runs) else ())
    lines = ["| policy | seeds | " + " | ".join(keys) + " |", "|---|---|" + "---|" * len(keys)]
    for name, runs in groups.items():
        cells = []
        for key in keys:
            if any(r.get(key) is None for r in runs):
                cells.append("n/a")
                continue
            values = np.array([r[key] for r in runs])
            digits = 3 if abs(values.mean()) < 10 else 0
            cells.append(f"{values.mean():.{digits}f} ± {values.std():.{digits}f}")
        lines.append(f"| {name} | {len(runs)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def env_key(env: EnvConfig) -> str:
    """One text per scenario (the environment the baselines are evaluated in), to group runs by."""
    return json.dumps(to_jsonable(env), sort_keys=True)


def pooled_score(r: float, references: list[References]) -> float | None:
    """S of a training figure r against the references of several seeds' worlds, pooled (their means over
    all the worlds); None where S is undefined (rl.score.normalised_score)."""
    r_random = float(np.mean([w["ue_reward"] for refs in references for w in refs.random]))
    r_ceiling = float(np.mean([w["ue_reward"] for refs in references for w in refs.ceiling]))
    try:
        return normalised_score(r, r_random, r_ceiling)
    except ValueError:
        return None


def seed_score(r: float, references: References) -> float | None:
    """S of a figure r of one seed's evaluation worlds against that seed's references; None where undefined."""
    try:
        return normalised_score(r, references.random_ue_reward, references.ceiling_ue_reward)
    except ValueError:
        return None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="run folders of python -m rl.train")
    p.add_argument("--last", type=parse_count, default=20, help="training episodes averaged at the end of each run")
    p.add_argument(
        "--baselines",
        action="store_true",
        help="add the random policy, the heuristic and Greedy (rl.baselines) and mec.best_response's rows",
    )
    p.add_argument("--baseline-episodes", type=parse_count, default=20, help="worlds per baseline evaluation seed")
    p.add_argument("--json", action="store_true", help="print the groups as JSON instead of a table")
    add_score_arguments(p)
    add_progress_arguments(p)
    return p


def _references(args: argparse.Namespace, envs: dict[str, EnvConfig], cache: ReferenceCache) -> dict[str, list]:
    """rl.score's references of every scenario among the runs, per baseline seed: {env_key: [References]}."""
    out: dict[str, list[References]] = {}
    episodes = args.baseline_episodes
    missing = sum(missing_world_slots(env, episodes, s, cache) for env in envs.values() for s in range(BASELINE_SEEDS))
    if missing:
        print(
            f"{PROG}: computing the normalised score's references (rl.score: the random policy and mec.best_response, "
            f"some 40-60 s per world-episode of the default scenario) for {len(envs)} scenario(s), {BASELINE_SEEDS} "
            f"seeds x {episodes} worlds; cached in {args.reference_cache} (--no-score leaves them out)",
            file=sys.stderr,
            flush=True,
        )
    enabled = bool(missing) and not args.no_progress
    with Progress(missing, unit="world-slots", desc="references", enabled=enabled, log_every_s=args.log_every) as p:
        for key, env in envs.items():
            out[key] = [references(env, episodes, s, cache, p) for s in range(BASELINE_SEEDS)]
    return out


def _run(args: argparse.Namespace) -> int:
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    configs, learners = [], []
    for run in args.runs:
        name, figures, config = run_figures(run, args.last)
        groups[name].append(figures)
        configs.append(config)
        learners.append((figures, _baseline_env(config)))
    check_one_config_per_group(args.runs, configs)
    envs = baseline_envs(args.runs, configs) if args.baselines else {}
    cache = ReferenceCache(args.reference_cache)
    scenarios = {} if args.no_score else {env_key(env): env for _, env in learners}
    references = _references(args, scenarios, cache)
    for figures, env in learners if references else ():
        figures[SCORE] = pooled_score(figures["ue_reward"], references[env_key(env)])
    if envs:
        print(
            f"{PROG}: evaluating the baselines ({', '.join(b.value for b in Baseline)}) in the runs' "
            f"{' and '.join(envs)} environments, {BASELINE_SEEDS} seeds x {args.baseline_episodes} episodes each, "
            f"and mec.best_response's rows ({', '.join(BEST_RESPONSE_ROWS)}) on the same worlds; the table goes to "
            "stdout",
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
                    env, baseline, args.baseline_episodes, BASELINE_SEEDS, progress, cache
                )
    for flight, env in envs.items():
        for row, placement in BEST_RESPONSE_ROWS.items():
            config = dataclasses.replace(CEILING, placement=placement)
            episodes = args.baseline_episodes
            missing = sum(missing_best_response_slots(env, episodes, s, config, cache) for s in range(BASELINE_SEEDS))
            enabled = bool(missing) and not args.no_progress
            with Progress(missing, unit="world-slots", desc=row, enabled=enabled, log_every_s=args.log_every) as p:
                groups[f"{row}/{flight}"] = best_response_figures(
                    env, placement, args.baseline_episodes, BASELINE_SEEDS, cache, p
                )
        if references:
            for name in [f"{b.value}/{flight}" for b in Baseline] + [f"{r}/{flight}" for r in BEST_RESPONSE_ROWS]:
                for seed, figures in enumerate(groups[name]):
                    figures[SCORE] = seed_score(figures["ue_reward"], references[env_key(env)][seed])
    if args.json:
        print(json.dumps(groups))
    else:
        print(table(groups))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, _run)


if __name__ == "__main__":
    raise SystemExit(main())
