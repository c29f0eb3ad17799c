"""``python -m rl.train``: train b-MAPPO (or Pure-MAPPO) on the MEC environment.

With no option it trains b-MAPPO for 300 episodes of 200 slots on the paper's scenario with the paper's
kinematics; ``--flight ruckig`` puts the whole flight chain in the loop. Every system parameter is
reachable with ``--set PATH=VALUE`` (e.g. ``--set env.params.channel.csi_error_rel=0.1``) or a JSON
``--config`` file (the ``config.json`` of an earlier run is one). The run folder gets config.json,
metrics.csv, TensorBoard scalars (tb/), checkpoint.pt (latest), checkpoint_best.pt and summary.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from mec.config_io import parse_override
from rl.checkpoint import CheckpointError
from rl.config import Algo, Device, TrainConfig, replace_env
from rl.trainer import Trainer
from uavflight.fleet import FlightMode


def build_parser() -> argparse.ArgumentParser:
    # Every option left out keeps TrainConfig's default; the help shows it from there.
    default = TrainConfig()
    scenario = default.env.params.scenario
    p = argparse.ArgumentParser(prog="python -m rl.train", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--algo",
        choices=[a.value for a in Algo],
        help=f"bmappo (Beta) or mappo (Gaussian); default {default.algo.value}",
    )
    p.add_argument(
        "--flight",
        choices=[f.value for f in FlightMode],
        help=f"ideal (the paper's kinematics) or ruckig; default {default.env.flight.value}",
    )
    p.add_argument("--episodes", type=int, help=f"training episodes in all (default {default.episodes})")
    p.add_argument("--episode-length", type=int, help=f"slots per episode (default {scenario.num_slots})")
    p.add_argument("--n-envs", type=int, help=f"worlds stepped together (default {default.n_envs})")
    p.add_argument("--ues", type=int, help=f"number of UEs K (default {scenario.num_ues})")
    p.add_argument("--uavs", type=int, help=f"number of UAVs M (default {scenario.num_uavs})")
    p.add_argument("--seed", type=int, help=f"seed (default {default.seed})")
    p.add_argument("--device", choices=[d.value for d in Device], help=f"cpu or cuda; default {default.device.value}")
    p.add_argument(
        "--eval-episodes",
        type=int,
        help=f"deterministic evaluation episodes at the end (default {default.eval_episodes})",
    )
    p.add_argument("--config", type=Path, help="JSON TrainConfig to start from (e.g. a run's config.json)")
    p.add_argument(
        "--set", action="append", default=[], metavar="PATH=VALUE", help="override any config field (repeatable)"
    )
    p.add_argument("--out", type=Path, help="run folder (default runs/ALGO-FLIGHT-seedS)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its checkpoint; with a larger --episodes, extend a finished run",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The TrainConfig the arguments describe (ValueError names what does not fit)."""
    config = TrainConfig.from_file(args.config) if args.config else TrainConfig()
    changes: dict = {}
    if args.algo:
        changes["algo"] = Algo(args.algo)
    for name in ("episodes", "n_envs", "seed", "eval_episodes"):
        if getattr(args, name) is not None:
            changes[name] = getattr(args, name)
    if args.device:
        changes["device"] = Device(args.device)
    if args.n_envs is not None and args.episodes is None and config.episodes % args.n_envs:
        raise ValueError(f"--n-envs {args.n_envs} does not divide the {config.episodes} episodes; give --episodes too")
    config = dataclasses.replace(config, **changes)
    params = config.env.params
    scenario = params.scenario
    if args.episode_length is not None:
        scenario = dataclasses.replace(scenario, num_slots=args.episode_length)
    if args.ues is not None:
        scenario = dataclasses.replace(scenario, num_ues=args.ues)
    if args.uavs is not None:
        scenario = dataclasses.replace(scenario, num_uavs=args.uavs)
    config = replace_env(config, params=dataclasses.replace(params, scenario=scenario))
    if args.flight:
        config = dataclasses.replace(config, env=config.env.with_flight(FlightMode(args.flight)))
    overrides = dict(parse_override(text) for text in args.set)
    return config.overridden(overrides) if overrides else config


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config = config_from_args(args)
    except (ValueError, TypeError) as exc:
        parser.error(str(exc))
    out = args.out or Path("runs") / f"{config.algo.value}-{config.env.flight.value}-seed{config.seed}"
    try:
        trainer = Trainer(config, out, resume=args.resume, progress=not args.no_progress)
        result = trainer.run()
    except CheckpointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    ev = result.evaluation
    print(
        f"done in {result.wall_s:.0f} s -> {result.out_dir}\n"
        f"evaluation ({ev['episodes']} episodes, deterministic): weighted energy {ev['weighted_energy_j']:.1f} J, "
        f"deadline met {ev['deadline_met_wc']:.3f} (worst case) / {ev['deadline_met_real']:.3f} (realised), "
        f"UE reward {ev['ue_reward']:.3f}, UAV reward {ev['uav_reward']:.3f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
