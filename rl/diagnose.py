"""``python -m rl.diagnose --checkpoint PATH [--episodes 4] [--flight F] [--seed 0] [--deterministic] [--json]``:
what a trained policy does, and what each of its decisions costs it against the heuristic's way.

Behaviour, over every UE-slot and UAV-slot of the episodes (the policy sampled as in training, or its
means with ``--deterministic``):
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
is one the learner did not find; the README's "Training results" reads its checkpoints this way.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np
import torch

from mec.core import MecCore
from mec.heuristic import nearest_uav
from rl.checkpoint import CheckpointError
from rl.rollout import PolicyController
from rl.trainer import evaluation_episode, load_policy, summarise
from uavflight.fleet import FlightMode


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

    def ue_actions(self, core: MecCore, obs: np.ndarray) -> np.ndarray:
        actions = np.array(self.policy.ue_actions(core, obs), dtype=np.float64)
        m = core.params.num_uavs
        self._nearest = nearest_uav(core.ue_xy_m, core.fleet.known_xy_m())
        if self.override.nearest:
            actions[..., :m] = 0.0
            np.put_along_axis(actions[..., :m], self._nearest[..., None], 1.0, axis=-1)
        if self.override is Override.LOCAL:
            actions[..., m] = 0.0  # rho_hat = -epsilon, so rho = 0
        return actions

    def uav_actions(self, core: MecCore, obs: np.ndarray) -> np.ndarray:
        # act_ues has run: core.association and core.rho are this slot's UE decisions.
        assert self._nearest is not None
        actions = np.array(self.policy.uav_actions(core, obs), dtype=np.float64)
        if self.override.full_cpu:
            actions[..., 2:] = 1.0
        record = self.behaviour
        record.ue_slots += core.association.size
        record.nearest += int((core.association == self._nearest).sum())
        record.rho_sum += float(core.rho.sum())
        record.local += int((core.rho == 0.0).sum())
        clipped = np.clip(actions, 0.0, 1.0)
        record.uav_slots += clipped.shape[0] * clipped.shape[1]
        record.cpu_share_sum += float(clipped[..., 2].sum())
        record.split_ratios.extend(split_min_ratio(core.association, clipped[..., 3:]).tolist())
        return actions


def diagnose(
    checkpoint: Path, episodes: int, seed: int, flight: FlightMode | None = None, deterministic: bool = False
) -> dict[str, dict[str, float]]:
    """{override name: figures} for the policy itself and every counterfactual (module docstring)."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes = {episodes!r}: must be a whole number >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed = {seed!r}: must be a whole number >= 0")
    config, ue, uav = load_policy(checkpoint)
    env = config.env
    if flight is not None:
        env = env.with_flight(flight)
    policy = PolicyController(ue, uav, deterministic=deterministic)
    out: dict[str, dict[str, float]] = {}
    for override in Override:
        torch.manual_seed(seed)  # the same policy samples in every row, where the decisions allow
        controller = DiagnosticController(policy, override)
        figures = summarise(evaluation_episode(env, controller, episodes, seed))
        out[override.value] = {**controller.behaviour.figures(), **figures}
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
    p = argparse.ArgumentParser(prog="python -m rl.diagnose", description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", type=Path, required=True, help="a checkpoint.pt of python -m rl.train")
    p.add_argument("--episodes", type=int, default=4, help="worlds of the one batched episode per row (default 4)")
    p.add_argument("--flight", choices=[f.value for f in FlightMode], help="flight mode (default: the checkpoint's)")
    p.add_argument("--seed", type=int, default=0, help="seed of the worlds and of the policy's samples (default 0)")
    p.add_argument("--deterministic", action="store_true", help="the policy's mean actions instead of samples")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def format_table(rows: dict[str, dict[str, float]]) -> str:
    width = max(len(k) for k in ROW_KEYS)
    lines = [f"{'':<{width}}" + "".join(f"{name:>11}" for name in rows)]
    for key in ROW_KEYS:
        lines.append(f"{key:<{width}}" + "".join(f"{row[key]:>11.4g}" for row in rows.values()))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        flight = FlightMode(args.flight) if args.flight else None
        rows = diagnose(args.checkpoint, args.episodes, args.seed, flight, args.deterministic)
    except CheckpointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        parser.error(str(exc))
    print(json.dumps(rows) if args.json else format_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
