"""Baseline controllers over the same action boxes as the learners: uniform random and the heuristic.

The heuristic is ``mec.heuristic`` (nearest UAV, rho* on conservative worst-case rates, every UAV at full
CPU split equally) expressed as actions that map back onto exactly its decisions; its UAVs command zero
acceleration, so they hold the velocity they have: at rest from the start, they hover, as in
``python -m mec.inspect``.
"""

from __future__ import annotations

from enum import Enum

import numpy as np

from mec.core import MecCore
from mec.heuristic import heuristic_decisions


class Baseline(Enum):
    RANDOM = "random"
    HEURISTIC = "heuristic"


class RandomController:
    """Uniform actions over the boxes."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def ue_actions(self, core: MecCore, obs: np.ndarray) -> np.ndarray:
        return self.rng.uniform(0.0, 1.0, size=(core.num_worlds, core.layout.num_ues, core.layout.ue_action_dim))

    def uav_actions(self, core: MecCore, obs: np.ndarray) -> np.ndarray:
        return self.rng.uniform(0.0, 1.0, size=(core.num_worlds, core.layout.num_uavs, core.layout.uav_action_dim))


class HeuristicController:
    """mec.heuristic's decisions as actions; UAVs command zero acceleration and use all of their CPU."""

    def ue_actions(self, core: MecCore, obs: np.ndarray) -> np.ndarray:
        p = core.params
        decisions = heuristic_decisions(p, core.ue_xy_m, core.fleet.known_xy_m(), core.channel, core.tasks)
        b, k, m = core.num_worlds, p.num_ues, p.num_uavs
        actions = np.zeros((b, k, m + 1))
        actions[np.arange(b)[:, None], np.arange(k)[None, :], decisions.association] = 1.0
        eps = p.agent.rho_hat_margin
        # rho_hat = -eps + (1 + eps) x reproduces rho exactly for rho > 0, and rho = 0 at x = eps / (1 + eps).
        actions[..., m] = (decisions.rho + eps) / (1.0 + eps)
        return actions

    def uav_actions(self, core: MecCore, obs: np.ndarray) -> np.ndarray:
        b, m = core.num_worlds, core.params.num_uavs
        actions = np.ones((b, m, core.layout.uav_action_dim))
        actions[..., 0] = 0.0  # no acceleration
        actions[..., 1] = 0.0
        return actions


def controller_for(baseline: Baseline, seed: int) -> RandomController | HeuristicController:
    if baseline is Baseline.RANDOM:
        return RandomController(seed)
    return HeuristicController()
