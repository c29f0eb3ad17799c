"""``python -m rl.train``: train b-MAPPO (or Pure-MAPPO, DRL+CVX, MADDPG: ``--algo``) on the MEC environment.

With no option it trains b-MAPPO for 300 episodes of 200 slots on the paper's scenario with the paper's
kinematics; ``--flight ruckig`` puts the whole flight chain in the loop. Every system parameter is
reachable with ``--set PATH=VALUE`` (e.g. ``--set env.params.channel.csi_error_rel=0.1``) or a JSON
``--config`` file (the ``config.json`` of an earlier run is one); these and the scenario flags (``--ues``,
``--uavs``, ``--episode-length`` alias ``--slots``, ``--seed``) are mec.cli's. The run folder gets config.json,
metrics.csv, TensorBoard scalars (tb/), checkpoint.pt (latest), checkpoint_best.pt and summary.json.

One process at a time holds a run folder (``run.lock``, rl.run_lock): a second start into it is refused with
exit 2. ``--out RUN --resume`` alone continues RUN in the configuration of its own config.json (a flag beside
it that changes the run is refused, a larger ``--episodes`` extends it). Ctrl-C or SIGTERM stops it between
checkpoints' files, never inside them, with one line naming the episodes under way, the checkpoint that holds
the rest and the command that resumes it (exit 130 or 143: mec.cli).
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
from pathlib import Path

from mec.cli import (
    add_config_arguments,
    add_progress_arguments,
    add_scenario_arguments,
    apply_scenario_arguments,
    apply_set_arguments,
    load_config,
    parse_count,
    run_cli,
)
from rl.config import Algo, Device, TrainConfig
from rl.trainer import CHECKPOINT, CONFIG, METRICS, Trainer
from uavflight.fleet.config import FlightMode

PROG = "python -m rl.train"


def build_parser() -> argparse.ArgumentParser:
    # Every option left out keeps TrainConfig's default; the help shows it from there.
    default = TrainConfig()
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--algo",
        choices=[a.value for a in Algo],
        help="bmappo (Beta), mappo (Gaussian), bmappo-cvx (b-MAPPO with rho from the convex step, DRL+CVX) or "
        f"maddpg (deterministic actors, replay buffer: rl.maddpg); default {default.algo.value}",
    )
    p.add_argument(
        "--flight",
        choices=[f.value for f in FlightMode],
        help=f"ideal (the paper's kinematics) or ruckig; default {default.env.flight.value}",
    )
    p.add_argument("--episodes", type=parse_count, help=f"training episodes in all (default {default.episodes})")
    p.add_argument("--n-envs", type=parse_count, help=f"worlds stepped together (default {default.n_envs})")
    # --episode-length first: rl.train's name since its first version; --slots is every other CLI's.
    add_scenario_arguments(
        p, slots_flag="--episode-length", seed_default=None, seed_help=f"seed (>= 0; default {default.seed})"
    )
    p.add_argument("--device", choices=[d.value for d in Device], help=f"cpu or cuda; default {default.device.value}")
    p.add_argument(
        "--eval-episodes",
        type=parse_count,
        help=f"episodes of the evaluation at the end, the policy sampled as trained (summary.json; default "
        f"{default.eval_episodes})",
    )
    add_config_arguments(p)
    p.add_argument("--out", type=Path, help="run folder (default runs/ALGO-FLIGHT-seedS)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its checkpoint, in the configuration of its config.json (flags that "
        "would change it are refused); with a larger --episodes, extend a finished run",
    )
    add_progress_arguments(p)
    return p


def _resumed_config_file(args: argparse.Namespace) -> Path | None:
    """The run's own config.json, which `--resume` starts from unless --config names another file."""
    if not args.resume or args.config is not None or args.out is None:
        return None
    path = args.out / CONFIG
    if not path.is_file():
        raise ValueError(f"--resume: {args.out} holds no run to resume (no {CONFIG}); start one there without --resume")
    return path


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The TrainConfig the arguments describe (ValueError names what does not fit); with --resume --out RUN
    and no --config, RUN/config.json is the starting point, as if given as --config."""
    own = _resumed_config_file(args)
    if own is not None:
        args = argparse.Namespace(**{**vars(args), "config": own})
    config = load_config(args, TrainConfig, TrainConfig())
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
    if args.algo:
        # The algorithm decides who sets rho (rl.config.Algo.partition): DRL+CVX is b-MAPPO on the convex step.
        changes["env"] = dataclasses.replace(config.env, partition=Algo(args.algo).partition)
    config = apply_scenario_arguments(dataclasses.replace(config, **changes), args)
    if args.flight:
        config = dataclasses.replace(config, env=config.env.with_flight(FlightMode(args.flight)))
    return apply_set_arguments(config, args)


def _run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    out = args.out or Path("runs") / f"{config.algo.value}-{config.env.flight.value}-seed{config.seed}"
    # A CheckpointError (a ValueError) when --resume finds no run that fits; RunFolderBusy when another holds out.
    trainer = Trainer(config, out, resume=args.resume, progress=not args.no_progress, log_every_s=args.log_every)
    try:
        stale = trainer.lock.describe_stale()
        if stale is not None:
            print(f"{PROG}: note: {stale}", file=sys.stderr)
        print(_starting(trainer), file=sys.stderr, flush=True)
        result = trainer.run()
    finally:
        trainer.close()
    ev = result.evaluation
    print(
        f"done in {result.wall_s:.0f} s -> {result.out_dir}\n"
        f"evaluation ({ev['episodes']} episodes, --action {ev['action']}): weighted energy "
        f"{ev['weighted_energy_j']:.1f} J, "
        f"deadline met {ev['deadline_met_wc']:.3f} (worst case) / {ev['deadline_met_real']:.3f} (realised), "
        f"UE reward {ev['ue_reward']:.3f}, UAV reward {ev['uav_reward']:.3f}\n"
        f"curves: python -m rl.plot {shlex.quote(str(result.out_dir))} --out "
        f"{shlex.quote(str(result.out_dir / 'curves.png'))}"
    )
    return 0


def _starting(trainer: Trainer) -> str:
    """Where the run goes, said before it starts (so TensorBoard can be pointed at it at once)."""
    cfg, out = trainer.config, trainer.out_dir
    scenario = cfg.env.params.scenario
    done = trainer.start_iteration * cfg.n_envs
    what = f"resuming after episode {done} of {cfg.episodes}" if done else f"training {cfg.episodes} episodes"
    return (
        f"{PROG}: {what} ({cfg.algo.value}, {cfg.env.flight.value} flight, {scenario.num_ues} UEs, "
        f"{scenario.num_uavs} UAVs, {scenario.num_slots} slots, seed {cfg.seed}) into {out}: {METRICS} and "
        f"{CHECKPOINT} after every {cfg.n_envs} episodes; curves live: tensorboard --logdir "
        f"{shlex.quote(str(out / 'tb'))}"
    )


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, _run)


if __name__ == "__main__":
    raise SystemExit(main())
