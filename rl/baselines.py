"""Baseline controllers (``mec.controllers.Controller``) over the learners' action boxes: uniform random,
the heuristic and Greedy.

The heuristic is ``mec.heuristic`` (nearest UAV, rho* on conservative worst-case rates, every UAV at full
CPU split equally) encoded by ``mec.action_codec`` into actions that decode to exactly its decisions, from
what its view lets it know (estimated UAV positions and CSI, worst-case complexities); its UAVs command zero
acceleration, so they hold the velocity they have: at rest from the start, they hover, as in
``python -m mec.inspect``.

Greedy is ``mec.greedy.GreedyController`` with its default grids (the paper's benchmark: every slot the
least planned energy on what the agents know, the UAVs flying the cheapest command of a discrete set).
"""

from __future__ import annotations

from enum import Enum

import numpy as np
from numpy.typing import NDArray

from mec.action_codec import ActionCodec, UavDecisions, UeDecisions
from mec.controllers import Controller, SlotView
from mec.greedy import GreedyController
from mec.heuristic import heuristic_decisions
from mec.spaces import Layout
from uavflight.streams import child_seed, world_seed_sequences


class Baseline(Enum):
    RANDOM = "random"
    HEURISTIC = "heuristic"
    GREEDY = "greedy"


#: The child of a world's seed sequence that seeds the random baseline's actions (mec.streams uses 0 and 1).
RANDOM_ACTIONS_CHILD = 2


class RandomController:
    """Uniform actions over the boxes, world i drawing from its own generator (seeded from world i's seed
    sequence of ``seed``, so that a world's actions do not depend on the batch it is in); every episode
    continues the streams."""

    def __init__(self, seed: int) -> None:
        self.seed = seed
        self._rngs: list[np.random.Generator] = []

    def reset(self, view: SlotView) -> None:
        if len(self._rngs) != view.num_worlds:
            worlds = world_seed_sequences(self.seed, view.num_worlds)
            self._rngs = [np.random.default_rng(child_seed(s, RANDOM_ACTIONS_CHILD)) for s in worlds]

    def _draw(self, shape: tuple[int, int]) -> NDArray[np.float64]:
        return np.stack([rng.uniform(0.0, 1.0, size=shape) for rng in self._rngs])

    def ue_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray[np.float64]:
        lay = Layout.of(view.params)
        return self._draw((lay.num_ues, lay.ue_action_dim))

    def uav_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray[np.float64]:
        lay = Layout.of(view.params)
        return self._draw((lay.num_uavs, lay.uav_action_dim))


def full_cpu_uav_actions(view: SlotView, accel_xy_mps2: NDArray) -> NDArray[np.float64]:
    """The heuristic's UAV actions: every UAV runs all of f_u,max split equally among the UEs it serves
    (equal weights), flying the acceleration command accel_xy_mps2 (B, M, 2)."""
    b, m, k = view.num_worlds, view.params.num_uavs, view.params.num_ues
    decisions = UavDecisions(accel_xy_mps2, cpu_share=np.ones((b, m)), cpu_split=np.ones((b, m, k)))
    return ActionCodec.of(view.params).encode_uav(decisions)


class HeuristicController:
    """mec.heuristic's decisions as actions; UAVs command zero acceleration and use all of their CPU."""

    def reset(self, view: SlotView) -> None:
        pass

    def ue_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray[np.float64]:
        p = view.params
        decisions = heuristic_decisions(p, view.ue_xy_m, view.uav_xy_known_m, view.csi, view.tasks)
        return ActionCodec.of(p).encode_ue(UeDecisions(decisions.association, decisions.rho))

    def uav_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray[np.float64]:
        return full_cpu_uav_actions(view, np.zeros((view.num_worlds, view.params.num_uavs, 2)))


def controller_for(baseline: Baseline, seed: int) -> Controller:
    """The controller of a baseline; seed seeds the random one (the others draw nothing)."""
    if baseline is Baseline.RANDOM:
        return RandomController(seed)
    if baseline is Baseline.GREEDY:
        return GreedyController()
    return HeuristicController()
