"""``python -m rl.evaluate``: evaluate a trained checkpoint (deterministic: Beta / Gaussian means) or a baseline.

``--checkpoint PATH`` evaluates the policy in the configuration it was trained in, or in the other flight
mode with ``--flight``. ``--policy random|heuristic|greedy`` evaluates a baseline (rl.baselines; greedy is
mec.greedy, the paper's Greedy benchmark) on the default scenario (or
``--ues``/``--uavs``/``--flight``, or ``--config``/``--set`` reaching ``env.*``: mec.cli). The figures carry
the names of the training metrics; ``--json`` prints them as one object (means over the episodes, and
``*_std``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mec.cli import (
    add_config_arguments,
    add_progress_arguments,
    add_scenario_arguments,
    configured,
    parse_count,
    run_cli,
)
from mec.core import EnvConfig
from mec.progress import Progress
from rl.baselines import Baseline, controller_for
from rl.rollout import PolicyController
from rl.trainer import evaluation_episode, load_policy, summarise
from uavflight.fleet.config import FlightMode

#: Where --set and --config reach in this CLI (mec.cli), for a baseline: the whole environment.
CONFIG_ROOT = "env"
PROG = "python -m rl.evaluate"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", type=Path, help="a checkpoint.pt of python -m rl.train")
    source.add_argument(
        "--policy",
        choices=[b.value for b in Baseline],
        help="a baseline instead: uniform random actions, the heuristic, or the paper's Greedy (mec.greedy)",
    )
    p.add_argument(
        "--episodes", type=parse_count, default=10, help="episodes (worlds of one batched episode), default 10"
    )
    p.add_argument("--flight", choices=[f.value for f in FlightMode], help="flight mode (default: the checkpoint's)")
    add_scenario_arguments(
        p, slots_flag=None, note=", for a baseline", seed_help="seed of the evaluation worlds (>= 0; default 0)"
    )
    add_config_arguments(p, root=CONFIG_ROOT)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_progress_arguments(p)
    return p


def evaluate(args: argparse.Namespace) -> dict:
    if args.checkpoint is not None:
        if args.ues is not None or args.uavs is not None or args.config is not None or args.set:
            raise ValueError(
                "--ues/--uavs/--config/--set apply to baselines; a checkpoint runs the configuration it was "
                "trained in (--flight excepted)"
            )
        config, ue, uav = load_policy(args.checkpoint)
        env = config.env
        controller = PolicyController(ue, uav, deterministic=True, partition=config.env.partition)
        label = {"checkpoint": str(args.checkpoint), "algo": config.algo.value}
    else:
        env = configured(args, EnvConfig, EnvConfig(), root=CONFIG_ROOT)
        controller = controller_for(Baseline(args.policy), args.seed)
        label = {"policy": args.policy}
    if args.flight:
        env = env.with_flight(FlightMode(args.flight))
    scenario = env.params.scenario
    what = label.get("checkpoint") or f"the {label['policy']} policy"
    print(
        f"{PROG}: evaluating {what} on {args.episodes} episodes ({env.flight.value} flight, {scenario.num_ues} UEs, "
        f"{scenario.num_uavs} UAVs, {scenario.num_slots} slots, seed {args.seed}); the figures go to stdout",
        file=sys.stderr,
        flush=True,
    )
    progress = Progress(
        scenario.num_slots, unit="slots", desc="evaluate", enabled=not args.no_progress, log_every_s=args.log_every
    )
    with progress:
        summary = evaluation_episode(env, controller, args.episodes, args.seed, progress)
    return {**label, "flight": env.flight.value, **summarise(summary)}


def _run(args: argparse.Namespace) -> int:
    figures = evaluate(args)
    if args.json:
        print(json.dumps(figures))
    else:
        width = max(len(k) for k in figures)
        for key, value in figures.items():
            if key.endswith("_std"):
                continue
            std = figures.get(f"{key}_std")
            shown = f"{value:.4g}" if isinstance(value, float) else str(value)
            print(f"{key:<{width}}  {shown}" + (f"  ± {std:.3g}" if std is not None else ""))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, _run)


if __name__ == "__main__":
    raise SystemExit(main())
