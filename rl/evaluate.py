"""``python -m rl.evaluate``: evaluate a trained checkpoint (deterministic: Beta / Gaussian means) or a baseline.

``--checkpoint PATH`` evaluates the policy in the configuration it was trained in, or in the other flight
mode with ``--flight``. ``--policy random|heuristic`` evaluates a baseline on the default scenario (or
``--ues``/``--uavs``/``--flight``). The figures carry the names of the training metrics; ``--json``
prints them as one object (means over the episodes, and ``*_std``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from mec.core import EnvConfig
from rl.baselines import Baseline, controller_for
from rl.checkpoint import CheckpointError
from rl.rollout import PolicyController
from rl.trainer import evaluation_episode, load_policy, summarise
from uavflight.fleet import FlightMode


def build_parser() -> argparse.ArgumentParser:
    scenario = EnvConfig().params.scenario
    p = argparse.ArgumentParser(prog="python -m rl.evaluate", description=__doc__.split("\n\n")[0])
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", type=Path, help="a checkpoint.pt of python -m rl.train")
    source.add_argument("--policy", choices=[b.value for b in Baseline], help="a baseline instead")
    p.add_argument("--episodes", type=int, default=10, help="episodes (worlds of one batched episode), default 10")
    p.add_argument("--flight", choices=[f.value for f in FlightMode], help="flight mode (default: the checkpoint's)")
    p.add_argument("--ues", type=int, help=f"K for a baseline (default {scenario.num_ues})")
    p.add_argument("--uavs", type=int, help=f"M for a baseline (default {scenario.num_uavs})")
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation worlds (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def evaluate(args: argparse.Namespace) -> dict:
    if args.episodes < 1:
        raise ValueError(f"--episodes {args.episodes}: must be >= 1")
    if args.checkpoint is not None:
        if args.ues is not None or args.uavs is not None:
            raise ValueError("--ues/--uavs apply to baselines; a checkpoint runs the scenario it was trained on")
        config, ue, uav = load_policy(args.checkpoint)
        env = config.env
        controller = PolicyController(ue, uav, deterministic=True)
        label = {"checkpoint": str(args.checkpoint), "algo": config.algo.value}
    else:
        env = EnvConfig()
        scenario = env.params.scenario
        if args.ues is not None:
            scenario = dataclasses.replace(scenario, num_ues=args.ues)
        if args.uavs is not None:
            scenario = dataclasses.replace(scenario, num_uavs=args.uavs)
        env = dataclasses.replace(env, params=dataclasses.replace(env.params, scenario=scenario))
        controller = controller_for(Baseline(args.policy), args.seed)
        label = {"policy": args.policy}
    if args.flight:
        env = env.with_flight(FlightMode(args.flight))
    summary = evaluation_episode(env, controller, args.episodes, args.seed)
    return {**label, "flight": env.flight.value, **summarise(summary)}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        figures = evaluate(args)
    except CheckpointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        parser.error(str(exc))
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


if __name__ == "__main__":
    raise SystemExit(main())
