"""What a learning algorithm is to the trainer: one iteration (an episode in each world, then its learning)
and its part of the checkpoint; rl.trainer.Trainer owns everything else of a run (the run folder, metrics,
checkpoints, resume, interrupts, the final evaluation).

Two learners implement it: MAPPO's (rl.trainer.MappoLearner: rollout, GAE, PPO updates of both groups) and
MADDPG's (rl.maddpg.MaddpgLearner: exploration, the replay buffer, off-policy updates). Both hold their two
agent groups as ``ue`` and ``uav``, each with ``act(obs, deterministic) -> (actions, ...)``, which is how
rl.rollout.PolicyController acts with either.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from torch import nn

from mec.core import MecCore
from mec.episode_stats import EpisodeSummary


@dataclass(frozen=True)
class IterationStats:
    """One iteration: the episode summary of its worlds, its slot count, where its time went (seconds), and
    the learning figures named as rl.trainer's metric columns (``ue_*``, ``uav_*`` of rl.mappo.UpdateStats)."""

    episode: EpisodeSummary
    steps: int
    env_s: float
    inference_s: float
    update_s: float
    losses: dict[str, float]


class Learner(Protocol):
    """An algorithm as the trainer drives it (module docstring)."""

    ue: nn.Module
    uav: nn.Module

    def iteration(self, core: MecCore, iteration: int, seed: int) -> IterationStats:
        """Iteration `iteration` (from 0): an episode in every world of core, reset with seed, then learning."""
        ...

    def payload(self, resumable: bool) -> dict[str, Any]:
        """The learner's part of a checkpoint: its groups under "ue" and "uav" (what rl.trainer.load_policy
        reads), and with resumable everything else an exact resume needs."""
        ...

    def load_payload(self, payload: dict[str, Any]) -> None:
        """Restore payload(resumable=True)'s parts; KeyError, RuntimeError or ValueError if they do not fit."""
        ...
