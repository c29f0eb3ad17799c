"""``python -m rl.evaluate``: evaluate a trained checkpoint or a baseline, with the normalised UE score S.

``--checkpoint PATH`` evaluates the policy in the configuration it was trained in, or in the other flight
mode with ``--flight``; ``--action`` says how it acts (rl.policy_action): ``sample`` (the default: the
policy as trained, sampled from a stream seeded by ``--seed``, so the figures are those of the training
curve's policy and the same run after run), ``decision`` (the deterministic decision of rl.decision) or
``mean`` (every component's mean, the deterministic action before issue 17, which is far worse).
``--policy random|heuristic|greedy`` evaluates a baseline (rl.baselines; greedy is mec.greedy, the paper's
Greedy benchmark) on the default scenario (or ``--ues``/``--uavs``/``--flight``, or ``--config``/``--set``
reaching ``env.*``: mec.cli). The figures carry the names of the training metrics; ``--json`` prints them as
one object (means over the episodes, and ``*_std``), with ``action`` for a checkpoint.

Beside them, the normalised UE score ``ue_score`` S = (R - R_random) / (R_ceiling - R_random) on the same
worlds, with ``ue_reward_random`` and ``ue_reward_ceiling`` (rl.score: R_ceiling is mec.best_response's UEs-
and-UAVs row with the UAVs at their UEs' centroids, a per-slot full-knowledge reference, not a bound). Its
references are computed once per scenario and seed (some 40-60 s per world-episode of the default scenario)
and cached (``--reference-cache``); ``--no-score`` leaves them out.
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
from rl.policy_action import DEFAULT_ACTION, PolicyAction
from rl.score import ReferenceCache, add_score_arguments, evaluation_references, score_fields
from rl.trainer import evaluation_episode, load_policy, policy_controller, summarise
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
    p.add_argument(
        "--action",
        choices=[a.value for a in PolicyAction],
        help=f"how a checkpoint's policy acts (rl.policy_action; default {DEFAULT_ACTION.value}: sampled, as trained, "
        "from a stream seeded by --seed)",
    )
    add_scenario_arguments(
        p, slots_flag=None, note=", for a baseline", seed_help="seed of the evaluation worlds (>= 0; default 0)"
    )
    add_config_arguments(p, root=CONFIG_ROOT)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_score_arguments(p)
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
        action = PolicyAction(args.action) if args.action else DEFAULT_ACTION
        controller = policy_controller(ue, uav, action, config.env.partition, args.seed)
        label = {"checkpoint": str(args.checkpoint), "algo": config.algo.value, "action": action.value}
        acting = f" acting by --action {action.value}"
    else:
        if args.action is not None:
            raise ValueError("--action applies to a checkpoint's policy; a baseline acts its own way")
        env = configured(args, EnvConfig, EnvConfig(), root=CONFIG_ROOT)
        controller = controller_for(Baseline(args.policy), args.seed)
        label = {"policy": args.policy}
        acting = ""
    if args.flight:
        env = env.with_flight(FlightMode(args.flight))
    scenario = env.params.scenario
    what = label.get("checkpoint") or f"the {label['policy']} policy"
    print(
        f"{PROG}: evaluating {what}{acting} on {args.episodes} episodes ({env.flight.value} flight, "
        f"{scenario.num_ues} UEs, {scenario.num_uavs} UAVs, {scenario.num_slots} slots, seed {args.seed}); the "
        "figures go to stdout",
        file=sys.stderr,
        flush=True,
    )
    progress = Progress(
        scenario.num_slots, unit="slots", desc="evaluate", enabled=not args.no_progress, log_every_s=args.log_every
    )
    with progress:
        summary = evaluation_episode(env, controller, args.episodes, args.seed, progress)
    figures = {**label, "flight": env.flight.value, **summarise(summary)}
    if not args.no_score:

        def reference_progress(world_slots: int) -> Progress:
            if world_slots:
                print(
                    f"{PROG}: computing the score's references on the same {args.episodes} worlds (the random "
                    f"policy, and mec.best_response at some 40-60 s per world-episode of the default scenario); "
                    f"cached in {args.reference_cache}",
                    file=sys.stderr,
                    flush=True,
                )
            return Progress(
                world_slots,
                unit="world-slots",
                desc="references",
                enabled=bool(world_slots) and not args.no_progress,
                log_every_s=args.log_every,
            )

        cache = ReferenceCache(args.reference_cache)
        references = evaluation_references(env, args.episodes, args.seed, cache, reference_progress)
        figures.update(score_fields(figures["ue_reward"], references))
    return figures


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
