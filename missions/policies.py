"""Who flies an exported mission: the export policies, all ``mec.controllers.Controller``s.

``heuristic``  mec.heuristic's UE decisions (nearest UAV by the positions the ground knows, the optimal
               partition rho*) and CPU (all of f_u,max, split equally among the served UEs), with the
               UAVs flown by ``CentroidPilot`` toward the centroid of the UEs they serve.
``hover``      the same UE and CPU decisions; the UAVs command zero acceleration and hold their start
               (``rl.baselines.HeuristicController``).
``random``     uniform actions over the boxes (``rl.baselines.RandomController``).
``greedy``     the paper's Greedy benchmark (``mec.greedy.GreedyController``): every slot the least planned
               energy on what the agents know, the UAVs flying the cheapest command of a discrete set.
``checkpoint`` a trained policy (``rl.rollout.PolicyController``), acting as ``--action`` says
               (rl.policy_action: by default sampled, as trained, from a stream seeded by the episode seed).

How the centroid pilot behaves. Nearest-UAV association makes "the UEs a UAV serves" its Voronoi cell
among the UEs, so flying every UAV to the centroid of its cell is Lloyd's iteration: the UAVs spread
over the UEs and settle where each one's cell is centred on it, well apart from each other (cells of
K = 20 UEs over 1 km^2 for M = 5 UAVs are some 400 m across). The pilot turns the offset to the
centroid into a desired velocity along it, capped three ways: the cruise speed, a linear approach
(k * distance) and a braking profile sqrt(2 a_b distance) that stops at the centroid; the command is the
acceleration that reaches that velocity in a time constant tau, limited to a_max in norm. A UAV closer
than a buffer (2 d_min) to another is also pushed straight away from it, so that two UAVs whose
centroids come close (or an idle UAV in another's path) keep the separation. A UAV that serves nobody
has no centroid: it brakes and holds where it is.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from mec.controllers import SlotView
from mec.greedy import GreedyController
from mec.heuristic import served_centroids
from rl.baselines import HeuristicController, RandomController, full_cpu_uav_actions
from uavflight.checks import require_in_range, require_positive


class ExportPolicy(Enum):
    """The policies ``python -m missions.export`` can fly (see the module docstring)."""

    HEURISTIC = "heuristic"
    HOVER = "hover"
    RANDOM = "random"
    GREEDY = "greedy"
    CHECKPOINT = "checkpoint"


@dataclass(frozen=True)
class CentroidPilotParams:
    """Gains of the centroid pilot (SI units). None of these is in the paper; each says where it is from."""

    # Cruise near the speed of least propulsion power: docs/model.md, P(V) has its minimum (97.7 W) near
    # 9.7 m/s, so this is the cheapest speed to travel at, and half of v_max.
    cruise_speed_mps: float = 9.7
    # Linear approach v = k d inside ~50 m: a 5 s time constant, five slots, slow against the one-slot
    # decision period so the sampled loop stays well damped.
    approach_gain_per_s: float = 0.2
    # Braking profile sqrt(2 a_b d) at a fifth of a_max: the rest of a_max absorbs the jerk-limited
    # ramp (a_max / j_max = 1 s) and the one-slot lag of the command, so the UAV stops without overshoot.
    brake_accel_mps2: float = 1.0
    # a = (v_des - v) / tau: two slots, the velocity loop a decision every slot can hold.
    velocity_time_constant_s: float = 2.0
    # Push apart inside buffer = factor * d_min; 2 leaves a full d_min of margin before the limit.
    separation_buffer_factor: float = 2.0

    def __post_init__(self) -> None:
        require_positive(
            self, ("cruise_speed_mps", "approach_gain_per_s", "brake_accel_mps2", "velocity_time_constant_s")
        )
        require_in_range(self, "separation_buffer_factor", 1.0, 100.0, low_open=True)


def centroid_accel_mps2(
    uav_xy_m: NDArray,
    uav_vel_xy_mps: NDArray,
    centroid_xy_m: NDArray,
    *,
    accel_max_mps2: float,
    separation_min_m: float,
    params: CentroidPilotParams = CentroidPilotParams(),
) -> NDArray[np.float64]:
    """The pilot's acceleration command (B, M, 2) m/s^2, norm <= accel_max_mps2 (module docstring).

    uav_xy_m, uav_vel_xy_mps: (B, M, 2) the UAV states the ground knows; centroid_xy_m: (B, M, 2), NaN
    rows for UAVs that serve nobody (they brake and hold).
    """
    q = np.asarray(uav_xy_m, dtype=np.float64)
    v = np.asarray(uav_vel_xy_mps, dtype=np.float64)
    c = np.asarray(centroid_xy_m, dtype=np.float64)
    if q.ndim != 3 or q.shape[2] != 2 or v.shape != q.shape or c.shape != q.shape:
        raise ValueError(
            f"uav_xy_m, uav_vel_xy_mps, centroid_xy_m must share a (B, M, 2) shape: {q.shape}, {v.shape}, {c.shape}"
        )
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
        raise ValueError("uav_xy_m and uav_vel_xy_mps must be finite")
    p = params
    has_target = np.all(np.isfinite(c), axis=-1)
    offset = np.where(has_target[..., None], c - q, 0.0)
    dist = np.linalg.norm(offset, axis=-1)
    speed = np.minimum.reduce(
        (np.full_like(dist, p.cruise_speed_mps), p.approach_gain_per_s * dist, np.sqrt(2.0 * p.brake_accel_mps2 * dist))
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        v_des = np.where(dist[..., None] > 0.0, offset * (speed / dist)[..., None], 0.0)
    v_des = v_des + _repulsion_mps(q, separation_min_m, p)
    v_des = _limit_norm(v_des, p.cruise_speed_mps)
    return _limit_norm((v_des - v) / p.velocity_time_constant_s, accel_max_mps2)


def _repulsion_mps(q: NDArray, separation_min_m: float, p: CentroidPilotParams) -> NDArray[np.float64]:
    """(B, M, 2): for each neighbour inside the buffer, up to the cruise speed straight away from it,
    growing linearly from 0 at the buffer to the full speed at d_min and below."""
    buffer_m = p.separation_buffer_factor * separation_min_m
    m = q.shape[1]
    away = q[:, :, None, :] - q[:, None, :, :]  # (B, M, M, 2): from j to i
    dist = np.linalg.norm(away, axis=-1)
    dist[:, np.arange(m), np.arange(m)] = np.inf
    strength = np.clip((buffer_m - dist) / max(buffer_m - separation_min_m, 1e-9), 0.0, 1.0)
    # Coincident UAVs have no direction apart; they are pushed along +x and -x by their index order.
    fallback = np.sign(np.arange(m)[:, None] - np.arange(m)[None, :])[None, :, :, None] * np.array([1.0, 0.0])
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(dist[..., None] > 1e-9, away / dist[..., None], fallback)
    unit = np.where(np.isfinite(dist)[..., None], unit, 0.0)
    return p.cruise_speed_mps * np.einsum("bij,bijc->bic", strength, unit)


def _limit_norm(x: NDArray, limit: float) -> NDArray[np.float64]:
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(norm > limit, limit / norm, 1.0)
    return x * scale


class CentroidHeuristicController:
    """The ``heuristic`` export policy: mec.heuristic for UEs and CPU, the centroid pilot for flight."""

    def __init__(self, params: CentroidPilotParams = CentroidPilotParams()) -> None:
        self.params = params
        self._decisions = HeuristicController()

    def reset(self, view: SlotView) -> None:
        self._decisions.reset(view)

    def ue_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray[np.float64]:
        return self._decisions.ue_actions(observations, view)

    def uav_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray[np.float64]:
        if view.ue_decisions is None:
            raise ValueError("the UAVs act after the UEs: the view must hold this slot's UE decisions")
        limits = view.params.flight
        centroid, _ = served_centroids(view.ue_xy_m, view.ue_decisions.association, view.params.num_uavs)
        accel = centroid_accel_mps2(
            view.uav_xy_known_m,
            view.uav_vel_known_mps,
            centroid,
            accel_max_mps2=limits.accel_max_mps2,
            separation_min_m=limits.separation_min_m,
            params=self.params,
        )
        return full_cpu_uav_actions(view, accel)  # CPU share 1, equal split


def hover_controller() -> HeuristicController:
    """The ``hover`` export policy: heuristic UE and CPU decisions, zero acceleration (UAVs hold their start)."""
    return HeuristicController()


def random_controller(seed: int) -> RandomController:
    """The ``random`` export policy: uniform actions from a generator seeded with ``seed``."""
    return RandomController(seed)


def greedy_controller() -> GreedyController:
    """The ``greedy`` export policy: mec.greedy's Greedy scheme with its default grids."""
    return GreedyController()
