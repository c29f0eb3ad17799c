"""The agents' rewards of docs/model.md "Agents": the penalty P, the UE reward and the UAV reward.

Basis: the realised energies (what the slot spent) and the worst-case delay (the robust constraint
the design is judged on), see mec.outcome.

    P(r, p, q) = 2 - exp(-[(r - p) / q]^+)                   in [1, 2); HINGE or CEILING reads [.]^+
    UE k:   r_k = -E_k^w P(t_k^wc, t^max, t^max),  E_k^w = E^l_k + E^o_k + omega (E^u_m + E^fly_m), m k's UAV
    UAV m:  r_m = -(kappa1 E~_m + kappa2 P(||q_m - centroid_m||, d_th, X)) P_T P_o P_c
            E~_m = mean over its UEs of [E^o + E^l] + varpi (E^u_m + E^fly_m)
            P_T  = mean over its UEs of P(t_k^wc, t^max, t^max)
            P_o  = 1 + ||q_m - clip(q_m, 0, X)|| / v_max, q_m where the command would take the UAV
                   (the fleet's geofence keeps the UAV itself inside; see uavflight.guidance.fence)
            P_c  = product (or mean) over j != m of P(d_min, ||q_m - q_j||, d_min), q where the commands
                   as given would have led (the fleet's separation guard keeps the UAVs themselves apart;
                   see uavflight.guidance.separation)
A UAV serving nobody: E~_m = varpi (E^u_m + E^fly_m), no centroid term, P_T = 1. A safe UAV (every
neighbour >= d_min away) has P_c = 1 exactly, and so has every UAV when d_min = 0 or M = 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mec.outcome import SlotDecisions, SlotOutcome
from mec.params import CollisionCombine, PenaltyShape, SystemParams


def penalty(r: ArrayLike, p: ArrayLike, q: ArrayLike, shape: PenaltyShape) -> NDArray[np.float64]:
    """P(r, p, q) = 2 - exp(-[(r - p) / q]^+), elementwise with broadcasting; q > 0.

    HINGE: [x]^+ = max(x, 0). CEILING: max(ceil(x), 0). r = +inf (a task that never finishes) gives 2.
    """
    if not isinstance(shape, PenaltyShape):
        raise ValueError(f"shape = {shape!r}: must be a PenaltyShape")
    q_arr = np.asarray(q, dtype=np.float64)
    if not (q_arr > 0).all():
        raise ValueError("q must be > 0 (it scales the violation)")
    x = np.asarray(np.subtract(r, p, dtype=np.float64) / q_arr)  # a new array, worked on in place
    if np.isnan(x).any():
        raise ValueError("penalty arguments hold NaN")
    if shape is PenaltyShape.CEILING:
        np.ceil(x, out=x)
    np.maximum(x, 0.0, out=x)
    np.negative(x, out=x)
    np.exp(x, out=x)
    np.subtract(2.0, x, out=x)
    return x if x.ndim else x[()]


@dataclass(frozen=True)
class RewardTerms:
    """Rewards and the factors that make them. UE arrays (B, K), UAV arrays (B, M).

    ue_weighted_energy_j: E_k^w. ue_penalty: P(t_k^wc, t^max, t^max). uav_energy_term: E~_m (J).
    uav_centroid_penalty: P(||q_m - centroid||, d_th, X), 0 for a UAV serving nobody (no such term).
    uav_deadline_penalty: P_T. uav_region_penalty: P_o. uav_collision_penalty: P_c.
    """

    ue_reward: NDArray[np.float64]
    uav_reward: NDArray[np.float64]
    ue_weighted_energy_j: NDArray[np.float64]
    ue_penalty: NDArray[np.float64]
    uav_energy_term: NDArray[np.float64]
    uav_centroid_penalty: NDArray[np.float64]
    uav_deadline_penalty: NDArray[np.float64]
    uav_region_penalty: NDArray[np.float64]
    uav_collision_penalty: NDArray[np.float64]


def collision_penalty(uav_xy_m: NDArray, params: SystemParams) -> NDArray[np.float64]:
    """P_c per UAV: (B, M) from positions (B, M, 2), combined per params.reward.collision_combine."""
    b, m, _ = uav_xy_m.shape
    d_min = params.flight.separation_min_m
    if m < 2 or d_min == 0.0:
        return np.ones((b, m))
    pair = penalty(d_min, pair_distances_m(uav_xy_m), d_min, params.reward.penalty_shape)  # (B, M, M)
    off_diagonal = ~np.eye(m, dtype=bool)
    if params.reward.collision_combine is CollisionCombine.PRODUCT:
        return np.where(off_diagonal, pair, 1.0).prod(axis=2)
    return np.where(off_diagonal, pair, 0.0).sum(axis=2) / (m - 1)


def _norm_xy(v: NDArray) -> NDArray[np.float64]:
    """||v|| over a last axis of 2: the numbers of np.linalg.norm(v, axis=-1), in fewer calls."""
    x, y = v[..., 0], v[..., 1]
    return np.sqrt(x * x + y * y)


def pair_distances_m(xy_m: NDArray) -> NDArray[np.float64]:
    """(B, M, M) horizontal distances between every two of the positions (B, M, 2), metres."""
    x, y = xy_m[..., 0], xy_m[..., 1]
    dx = x[:, :, None] - x[:, None, :]
    dy = y[:, :, None] - y[:, None, :]
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx, out=dx)


def compute_rewards(
    params: SystemParams,
    outcome: SlotOutcome,
    decisions: SlotDecisions,
    ue_xy_m: NDArray,
    uav_xy_m: NDArray,
    energy_fly_j: NDArray,
    *,
    intended_xy_m: NDArray | None = None,
    collision_xy_m: NDArray | None = None,
) -> RewardTerms:
    """Every UE's and UAV's reward for one slot (see the module docstring).

    ue_xy_m: (B, K, 2); uav_xy_m: (B, M, 2), the positions the reward scores (the caller passes the true
    positions at the end of the slot); energy_fly_j: (B, M) propulsion energy of the slot, joules.
    intended_xy_m: (B, M, 2), where the UAVs' commands alone would have taken them; with a geofence
    (uavflight.guidance.fence) the UAVs stay inside the region and P_o scores this instead (default: uav_xy_m).
    collision_xy_m: (B, M, 2), the positions P_c scores; with the separation guard
    (uavflight.guidance.separation) no pair comes under d_min, and P_c scores where the commands as given
    would have led instead (SlotFlight.unguarded_xy_m; default: uav_xy_m).
    """
    ue = np.asarray(ue_xy_m, dtype=np.float64)
    uav = np.asarray(uav_xy_m, dtype=np.float64)
    intended = uav if intended_xy_m is None else np.asarray(intended_xy_m, dtype=np.float64)
    scored = uav if collision_xy_m is None else np.asarray(collision_xy_m, dtype=np.float64)
    fly = np.asarray(energy_fly_j, dtype=np.float64)
    b, k = outcome.delay_wc_s.shape
    m = outcome.num_served.shape[1]
    assoc = np.asarray(decisions.association)
    for name, got, want in (
        ("ue_xy_m", ue.shape, (b, k, 2)),
        ("uav_xy_m", uav.shape, (b, m, 2)),
        ("intended_xy_m", intended.shape, (b, m, 2)),
        ("collision_xy_m", scored.shape, (b, m, 2)),
        ("energy_fly_j", fly.shape, (b, m)),
        ("decisions.association", assoc.shape, (b, k)),
    ):
        if got != want:
            raise ValueError(f"{name} must have shape {want}, got {got}")
    if not all(np.isfinite(x).all() for x in (uav, ue, intended, scored)):
        raise ValueError("ue_xy_m, uav_xy_m, intended_xy_m and collision_xy_m must be finite")
    if not ((fly >= 0) & (fly < np.inf)).all():  # NaN fails both
        raise ValueError("energy_fly_j must be finite and >= 0")
    rw = params.reward
    t_max = params.deadline_s

    uav_energy_j = outcome.energy_uav_compute_j + fly  # E^u_m + E^fly_m, (B, M)
    ue_energy_j = outcome.energy_local_j + outcome.energy_offload_j  # E^l + E^o, (B, K)
    ue_penalty = penalty(outcome.delay_wc_s, t_max, t_max, rw.penalty_shape)
    # Each UE's (world, UAV) row of the (B M) per-UAV figures.
    own_uav = (np.arange(b)[:, None] * m + assoc).ravel()
    ue_weighted = ue_energy_j + rw.energy_weight * uav_energy_j.ravel()[own_uav].reshape(b, k)
    ue_reward = -ue_weighted * ue_penalty

    count = outcome.num_served.astype(np.float64)
    has_ues = count > 0
    per_ue = np.maximum(count, 1.0)

    def sum_over_served(x: NDArray) -> NDArray:
        # Per UAV, the sum over its UEs: the numbers of summing the (B, K, M) array that is x where served
        # and 0 elsewhere over k. numpy adds along k one UE after the other when M > 1 (k is not the
        # contiguous axis), as bincount does; with M = 1 it is the pairwise sum of all of x.
        if m == 1:
            return x.sum(axis=1, keepdims=True)
        return np.bincount(own_uav, weights=x.ravel(), minlength=b * m).reshape(b, m)

    energy_term = sum_over_served(ue_energy_j) / per_ue + rw.uav_energy_weight * uav_energy_j
    if m == 1:  # numpy's einsum then sums the positions its own way; keep its numbers
        centroid = np.einsum("bkm,bkc->bmc", np.ones((b, k, 1)), ue) / per_ue[..., None]
    else:
        centroid = np.empty((b, m, 2))
        centroid[..., 0] = sum_over_served(ue[..., 0])
        centroid[..., 1] = sum_over_served(ue[..., 1])
        centroid /= per_ue[..., None]
    centroid_dist = _norm_xy(uav - centroid)
    centroid_penalty = np.where(
        has_ues, penalty(centroid_dist, rw.centroid_threshold_m, params.region_size_m, rw.penalty_shape), 0.0
    )
    deadline_penalty = np.where(has_ues, sum_over_served(ue_penalty) / per_ue, 1.0)
    outside = _norm_xy(intended - np.clip(intended, 0.0, params.region_size_m))
    region_penalty = 1.0 + outside / params.flight.speed_max_mps
    collision = collision_penalty(scored, params)
    # kappa1 = 0 drops the energy term; written out so that an infinite energy cannot make 0 * inf.
    scaled_energy = rw.uav_energy_coef * energy_term if rw.uav_energy_coef != 0 else np.zeros_like(energy_term)
    uav_reward = (
        -(scaled_energy + rw.uav_distance_coef * centroid_penalty) * deadline_penalty * region_penalty * collision
    )
    return RewardTerms(
        ue_reward=ue_reward,
        uav_reward=uav_reward,
        ue_weighted_energy_j=ue_weighted,
        ue_penalty=ue_penalty,
        uav_energy_term=energy_term,
        uav_centroid_penalty=centroid_penalty,
        uav_deadline_penalty=deadline_penalty,
        uav_region_penalty=region_penalty,
        uav_collision_penalty=collision,
    )
