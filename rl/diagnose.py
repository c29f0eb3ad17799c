"""``python -m rl.diagnose --checkpoint PATH [--episodes 4] [--flight F] [--seed 0] [--action A] [--json]``:
what a trained policy does, and what each of its decisions costs it against the heuristic's way.

Behaviour, over every UE-slot and UAV-slot of the episodes (the policy acting as ``--action`` says,
rl.policy_action: sampled as in training by default, from the stream of ``--seed`` that rl.evaluate samples
from, so the policy row is rl.evaluate's; ``--action decision`` or ``mean`` for the deterministic actions;
``--deterministic`` is ``--action mean``):
  nearest_share       UEs that pick the UAV nearest to them by the positions they observe (chance: 1/M)
  rho_mean            the offloaded share rho; local_share: UEs computing wholly locally (rho = 0)
  cpu_share_mean      the share of f_u,max the UAVs use (the heuristic uses 1)
  cpu_split_min_ratio for UAVs serving two UEs or more, the smallest share a served UE gets times their
                      number: 1 for an equal split, towards 0 when one UE is starved

Counterfactuals: the same policy on the same worlds, every random stream the same, with one part of its
decisions replaced through the actions (so the environment sees nothing but actions):
  nearest    every UE's association by its nearest UAV (``mec.heuristic.nearest_uav``, known positions)
  full_cpu   every UAV at its whole CPU, split equally among the UEs it serves
  both       both of these
  local      rho = 0 for every UE (no offloading at all)
Each row has the evaluation figures of ``rl.evaluate``. A decision whose replacement lifts the UE reward
is one the learner did not find; docs/results.md reads its checkpoints this way.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mec.action_codec import ActionCodec
from mec.cli import add_progress_arguments, add_seed_argument, parse_count, run_cli
from mec.controllers import SlotView
from mec.heuristic import nearest_uav
from mec.progress import Progress
from rl.policy_action import DEFAULT_ACTION, PolicyAction
from rl.rollout import PolicyController
from rl.trainer import evaluation_episode, load_policy, policy_controller, summarise
from uavflight.fleet.config import FlightMode

PROG = "python -m rl.diagnose"


class Override(Enum):
    """Which of the policy's decisions a counterfactual replaces."""

    NONE = "policy"
    NEAREST = "nearest"
    FULL_CPU = "full_cpu"
    BOTH = "both"
    LOCAL = "local"

    @property
    def nearest(self) -> bool:
        return self in (Override.NEAREST, Override.BOTH)

    @property
    def full_cpu(self) -> bool:
        return self in (Override.FULL_CPU, Override.BOTH)


@dataclass
class Behaviour:
    """Sums over the slots of an episode, for the figures of the module docstring."""

    ue_slots: int = 0
    nearest: int = 0
    rho_sum: float = 0.0
    local: int = 0
    uav_slots: int = 0
    cpu_share_sum: float = 0.0
    split_ratios: list[float] = field(default_factory=list)

    def figures(self) -> dict[str, float]:
        return {
            "nearest_share": self.nearest / self.ue_slots,
            "rho_mean": self.rho_sum / self.ue_slots,
            "local_share": self.local / self.ue_slots,
            "cpu_share_mean": self.cpu_share_sum / self.uav_slots,
            "cpu_split_min_ratio": float(np.mean(self.split_ratios)) if self.split_ratios else float("nan"),
        }


def split_min_ratio(association: np.ndarray, split: np.ndarray) -> np.ndarray:
    """For each (world, UAV) serving >= 2 UEs: n times the smallest normalised weight among its UEs.

    association (B, K) int, split (B, M, K) weights >= 0 (the UAV action's split part). Returns a flat
    array, one entry per such UAV; a UAV whose served weights are all 0 counts 0 (it starves them all).
    """
    m = split.shape[1]
    served = association[:, None, :] == np.arange(m)[None, :, None]  # (B, M, K)
    busy = served.sum(axis=-1) >= 2
    served, weights = served[busy], split[busy]  # (U, K) for the U busy UAVs
    total = np.where(served, weights, 0.0).sum(axis=-1)
    smallest = np.where(served, weights, np.inf).min(axis=-1)
    ratio = served.sum(axis=-1) * smallest / np.where(total > 0, total, 1.0)
    return np.where(total > 0, ratio, 0.0)


class DiagnosticController:
    """A trained policy with some of its decisions replaced (Override), recording what it decides."""

    def __init__(self, policy: PolicyController, override: Override) -> None:
        self.policy, self.override = policy, override
        self.behaviour = Behaviour()
        self._nearest: np.ndarray | None = None

    def reset(self, view: SlotView) -> None:
        self.policy.reset(view)

    def ue_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray[np.float64]:
        # The overrides write the policy's own actions (field by field), so what the policy chose elsewhere,
        # clipping included, reaches the core unchanged.
        actions = np.array(self.policy.ue_actions(observations, view), dtype=np.float64)
        codec = ActionCodec.of(view.params)
        self._nearest = nearest_uav(view.ue_xy_m, view.uav_xy_known_m)
        if self.override.nearest:
            actions[..., codec.ue_scores] = codec.association_scores(self._nearest)
        if self.override is Override.LOCAL:
            actions[..., codec.ue_rho] = 0.0  # rho_hat = -epsilon, so rho = 0
        return actions

    def uav_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray[np.float64]:
        assert self._nearest is not None and view.ue_decisions is not None
        actions = np.array(self.policy.uav_actions(observations, view), dtype=np.float64)
        codec = ActionCodec.of(view.params)
        if self.override.full_cpu:
            actions[..., codec.uav_cpu_share] = 1.0
            actions[..., codec.uav_split] = 1.0
        record = self.behaviour
        ue = view.ue_decisions
        record.ue_slots += ue.association.size
        record.nearest += int((ue.association == self._nearest).sum())
        record.rho_sum += float(ue.rho.sum())
        record.local += int((ue.rho == 0.0).sum())
        uav = codec.decode_uav(np.clip(actions, 0.0, 1.0))  # as the core reads them
        record.uav_slots += uav.cpu_share.size
        record.cpu_share_sum += float(uav.cpu_share.sum())
        record.split_ratios.extend(split_min_ratio(ue.association, uav.cpu_split).tolist())
        return actions


def diagnose(
    checkpoint: Path,
    episodes: int,
    seed: int,
    flight: FlightMode | None = None,
    action: PolicyAction = DEFAULT_ACTION,
    progress: Callable[[int], Progress] | None = None,
) -> dict[str, dict[str, Any]]:
    """{override name: figures} for the policy itself and every counterfactual (module docstring), the policy
    acting as `action` says; progress, if given, makes the Progress that counts the slots of every row from
    their number."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes = {episodes!r}: must be a whole number >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed = {seed!r}: must be a whole number >= 0")
    config, ue, uav = load_policy(checkpoint)
    env = config.env
    if flight is not None:
        env = env.with_flight(flight)
    # Its sampling stream restarts at every episode: the same policy samples in every row, where the decisions
    # allow, and the policy row is rl.evaluate's.
    policy = policy_controller(ue, uav, action, config.env.partition, seed)
    out: dict[str, dict[str, Any]] = {}
    with contextlib.ExitStack() as stack:
        slots = len(Override) * env.params.scenario.num_slots
        counter = None if progress is None else stack.enter_context(progress(slots))
        for override in Override:
            controller = DiagnosticController(policy, override)
            figures = summarise(evaluation_episode(env, controller, episodes, seed, counter))
            out[override.value] = {"action": action.value, **controller.behaviour.figures(), **figures}
    return out


ROW_KEYS = (
    "nearest_share",
    "rho_mean",
    "local_share",
    "cpu_share_mean",
    "cpu_split_min_ratio",
    "ue_reward",
    "uav_reward",
    "weighted_energy_j",
    "deadline_met_wc",
    "deadline_met_real",
)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", type=Path, required=True, help="a checkpoint.pt of python -m rl.train")
    p.add_argument(
        "--episodes", type=parse_count, default=4, help="worlds of the one batched episode per row (default 4)"
    )
    p.add_argument("--flight", choices=[f.value for f in FlightMode], help="flight mode (default: the checkpoint's)")
    add_seed_argument(p, help_text="seed of the worlds and of the policy's samples (>= 0; default 0)")
    acting = p.add_mutually_exclusive_group()
    acting.add_argument(
        "--action",
        choices=[a.value for a in PolicyAction],
        default=DEFAULT_ACTION.value,
        help="how the policy acts (rl.policy_action; default %(default)s: sampled, as trained, from the stream of "
        "--seed that rl.evaluate samples from)",
    )
    acting.add_argument(
        "--deterministic",
        action="store_const",
        const=PolicyAction.MEAN.value,
        dest="action",
        help="the policy's mean actions: --action mean",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_progress_arguments(p)
    return p


def format_table(rows: dict[str, dict[str, Any]]) -> str:
    width = max(len(k) for k in ROW_KEYS)
    lines = [f"{'':<{width}}" + "".join(f"{name:>11}" for name in rows)]
    for key in ROW_KEYS:
        lines.append(f"{key:<{width}}" + "".join(f"{row[key]:>11.4g}" for row in rows.values()))
    actions = sorted({str(row.get("action")) for row in rows.values()})
    lines.append(f"(the policy acting by --action {', '.join(actions)})")
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
    flight = FlightMode(args.flight) if args.flight else None

    def progress(slots: int) -> Progress:
        # Called once the checkpoint has been read: a bad one gets its error alone.
        print(
            f"{PROG}: {len(Override)} rows ({', '.join(o.value for o in Override)}) of {args.episodes} episodes "
            f"each for {args.checkpoint}, seed {args.seed}; the table goes to stdout",
            file=sys.stderr,
            flush=True,
        )
        return Progress(slots, unit="slots", desc="diagnose", enabled=not args.no_progress, log_every_s=args.log_every)

    rows = diagnose(args.checkpoint, args.episodes, args.seed, flight, PolicyAction(args.action), progress)
    print(json.dumps(rows) if args.json else format_table(rows))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, _run)


if __name__ == "__main__":
    raise SystemExit(main())
