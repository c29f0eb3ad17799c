"""Per-slot figures of every agent, and the per-world episode summary they add up to.

SlotInfo holds one slot of B worlds as arrays (the batched core's infos); the PettingZoo views turn a
world of it into per-agent dicts. EpisodeTotals accumulates slots and closes into EpisodeSummary at
truncation: per world, the weighted energy of the objective and its split, deadline-met shares, safety
counts and the flight figures.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from mec.outcome import SlotOutcome
from mec.params import SystemParams
from mec.rewards import RewardTerms, pair_distances_m


@dataclass(frozen=True)
class SlotInfo:
    """One slot's figures. UE arrays (B, K), UAV arrays (B, M)."""

    # UEs
    ue_energy_local_j: NDArray
    ue_energy_offload_j: NDArray
    ue_energy_uav_compute_j: NDArray  # the UAV's compute energy spent on this UE's task
    ue_energy_uav_fly_j: NDArray  # the flight energy of the UE's UAV this slot
    ue_delay_wc_s: NDArray
    ue_delay_real_s: NDArray
    ue_deadline_met_wc: NDArray
    ue_deadline_met_real: NDArray
    ue_rate_wc_bps: NDArray
    ue_rate_real_bps: NDArray
    ue_association: NDArray
    ue_rho: NDArray
    ue_csi_rel_error: NDArray  # ||h - h_hat|| / ||h_hat|| on the associated link
    ue_csi_error_exceeded: NDArray  # that error above the robust bound epsilon
    ue_actions_clipped: NDArray  # action components outside [0, 1] that were clipped
    ue_weighted_energy_j: NDArray  # E_k^omega of the reward
    ue_penalty: NDArray
    ue_reward: NDArray
    # UAVs
    uav_energy_compute_j: NDArray
    uav_energy_fly_j: NDArray
    uav_num_served: NDArray
    uav_tracking_error_max_m: NDArray  # flown vs reference, horizontal, over the slot (0 in ideal mode)
    uav_estimate_error_m: NDArray  # ||estimated - true|| horizontal at the slot's end (0 in ideal mode)
    uav_collision: NDArray  # some other UAV closer than d_min at the slot's end
    uav_region_exit: NDArray  # outside [0, X]^2 at the slot's end
    uav_fenced: NDArray  # the geofence changed the UAV's command or stopped it at a wall
    uav_deconflicted: NDArray  # the separation guard changed the UAV's command
    uav_actions_clipped: NDArray
    uav_energy_term_j: NDArray
    uav_centroid_penalty: NDArray
    uav_deadline_penalty: NDArray
    uav_region_penalty: NDArray
    uav_collision_penalty: NDArray
    uav_reward: NDArray
    # Per world (B,): UAV pairs closer than d_min at the slot's end.
    close_pairs: NDArray

    def world(self, b: int) -> dict[str, NDArray]:
        """World b's arrays, name -> (K,) or (M,)."""
        return {f.name: getattr(self, f.name)[b] for f in fields(self)}


def build_slot_info(
    params: SystemParams,
    outcome: SlotOutcome,
    terms: RewardTerms,
    association: NDArray,
    rho: NDArray,
    energy_fly_j: NDArray,
    tracking_error_max_m: NDArray,
    estimate_error_m: NDArray,
    uav_xy_end_m: NDArray,
    ue_clipped: NDArray,
    uav_clipped: NDArray,
    fenced: NDArray,
    deconflicted: NDArray | None = None,
) -> SlotInfo:
    """One slot's figures (SlotInfo); deconflicted (B, M): where the separation guard acted (None: nowhere)."""
    b = association.shape[0]
    d_min = params.flight.separation_min_m
    m = uav_xy_end_m.shape[1]
    dist = pair_distances_m(uav_xy_end_m)
    dist[:, np.arange(m), np.arange(m)] = np.inf  # nobody is too close to itself
    x = params.region_size_m
    outside = ((uav_xy_end_m < 0.0) | (uav_xy_end_m > x)).any(axis=-1)
    return SlotInfo(
        ue_energy_local_j=outcome.energy_local_j,
        ue_energy_offload_j=outcome.energy_offload_j,
        ue_energy_uav_compute_j=outcome.energy_uav_compute_ue_j,
        ue_energy_uav_fly_j=np.take_along_axis(np.asarray(energy_fly_j), association, axis=1),
        ue_delay_wc_s=outcome.delay_wc_s,
        ue_delay_real_s=outcome.delay_real_s,
        ue_deadline_met_wc=outcome.deadline_met_wc,
        ue_deadline_met_real=outcome.deadline_met_real,
        ue_rate_wc_bps=outcome.rate_wc_bps,
        ue_rate_real_bps=outcome.rate_real_bps,
        ue_association=association.copy(),
        ue_rho=rho.copy(),
        ue_csi_rel_error=outcome.csi_rel_error,
        ue_csi_error_exceeded=outcome.csi_rel_error > params.channel.csi_error_rel * (1.0 + 1e-9),
        ue_actions_clipped=ue_clipped,
        ue_weighted_energy_j=terms.ue_weighted_energy_j,
        ue_penalty=terms.ue_penalty,
        ue_reward=terms.ue_reward,
        uav_energy_compute_j=outcome.energy_uav_compute_j,
        uav_energy_fly_j=energy_fly_j,
        uav_num_served=outcome.num_served,
        uav_tracking_error_max_m=tracking_error_max_m,
        uav_estimate_error_m=estimate_error_m,
        uav_collision=(dist < d_min).any(axis=-1) if m > 1 else np.zeros((b, m), dtype=bool),
        uav_region_exit=outside,
        uav_fenced=np.asarray(fenced, dtype=bool),
        uav_deconflicted=(
            np.zeros((b, m), dtype=bool) if deconflicted is None else np.asarray(deconflicted, dtype=bool)
        ),
        uav_actions_clipped=uav_clipped,
        uav_energy_term_j=terms.uav_energy_term,
        uav_centroid_penalty=terms.uav_centroid_penalty,
        uav_deadline_penalty=terms.uav_deadline_penalty,
        uav_region_penalty=terms.uav_region_penalty,
        uav_collision_penalty=terms.uav_collision_penalty,
        uav_reward=terms.uav_reward,
        close_pairs=(np.triu(dist < d_min, k=1)).sum(axis=(1, 2)) if m > 1 else np.zeros(b, dtype=np.int64),
    )


#: The figures of an episode summary, in the order metrics files list them.
SUMMARY_KEYS = (
    "weighted_energy_j",
    "ue_energy_j",
    "uav_energy_j",
    "energy_ue_local_j",
    "energy_ue_offload_j",
    "energy_uav_compute_j",
    "energy_uav_fly_j",
    "deadline_met_wc",
    "deadline_met_real",
    "collisions",
    "region_exits",
    "fence_interventions",
    "separation_interventions",
    "ue_reward",
    "uav_reward",
    "csi_error_exceeded",
    "tracking_error_max_m",
    "actions_clipped",
)


@dataclass(frozen=True)
class EpisodeSummary:
    """One value per world (B,) for each of SUMMARY_KEYS.

    weighted_energy_j: the objective E_total = sum over slots of E_l + E_o + omega (E_u + E_fly).
    ue_energy_j = E_l + E_o, uav_energy_j = E_u + E_fly (unweighted), and the four terms apart.
    deadline_met_*: shares of UE-slots. collisions: UAV pairs closer than d_min, counted per slot.
    region_exits: UAV-slots ending outside the region. fence_interventions: UAV-slots in which the
    geofence acted (uavflight.guidance.fence). separation_interventions: UAV-slots in which the separation
    guard changed the command (uavflight.guidance.separation). ue_reward, uav_reward: mean per agent per slot.
    csi_error_exceeded: share of UE-slots whose realised CSI error exceeded epsilon.
    tracking_error_max_m: worst flown-vs-reference error of the episode. actions_clipped: components.
    """

    weighted_energy_j: NDArray
    ue_energy_j: NDArray
    uav_energy_j: NDArray
    energy_ue_local_j: NDArray
    energy_ue_offload_j: NDArray
    energy_uav_compute_j: NDArray
    energy_uav_fly_j: NDArray
    deadline_met_wc: NDArray
    deadline_met_real: NDArray
    collisions: NDArray
    region_exits: NDArray
    fence_interventions: NDArray
    separation_interventions: NDArray
    ue_reward: NDArray
    uav_reward: NDArray
    csi_error_exceeded: NDArray
    tracking_error_max_m: NDArray
    actions_clipped: NDArray
    slots: int

    def world(self, b: int) -> dict[str, float]:
        out = {key: float(getattr(self, key)[b]) for key in SUMMARY_KEYS}
        out["slots"] = self.slots
        return out

    def mean(self) -> dict[str, float]:
        """Each figure averaged over the worlds."""
        out = {key: float(np.mean(getattr(self, key))) for key in SUMMARY_KEYS}
        out["slots"] = self.slots
        return out


class EpisodeTotals:
    """Running sums over the slots of an episode, per world."""

    def __init__(self, params: SystemParams, num_worlds: int) -> None:
        self._omega = params.reward.energy_weight
        self._b = num_worlds
        self.reset()

    def reset(self) -> None:
        z = np.zeros(self._b)
        self._sums = {key: z.copy() for key in SUMMARY_KEYS}
        self._slots = 0
        self._ue_slots = 0
        self._uav_slots = 0

    def add(self, info: SlotInfo) -> None:
        s = self._sums
        local = info.ue_energy_local_j.sum(axis=1)
        offload = info.ue_energy_offload_j.sum(axis=1)
        compute = info.uav_energy_compute_j.sum(axis=1)
        fly = info.uav_energy_fly_j.sum(axis=1)
        s["energy_ue_local_j"] += local
        s["energy_ue_offload_j"] += offload
        s["energy_uav_compute_j"] += compute
        s["energy_uav_fly_j"] += fly
        s["ue_energy_j"] += local + offload
        s["uav_energy_j"] += compute + fly
        s["weighted_energy_j"] += local + offload + self._omega * (compute + fly)
        s["deadline_met_wc"] += info.ue_deadline_met_wc.sum(axis=1)
        s["deadline_met_real"] += info.ue_deadline_met_real.sum(axis=1)
        # A close pair shows in both UAVs' flags; count pairs, not flags.
        s["collisions"] += info.close_pairs
        s["region_exits"] += info.uav_region_exit.sum(axis=1)
        s["fence_interventions"] += info.uav_fenced.sum(axis=1)
        s["separation_interventions"] += info.uav_deconflicted.sum(axis=1)
        s["ue_reward"] += info.ue_reward.sum(axis=1)
        s["uav_reward"] += info.uav_reward.sum(axis=1)
        s["csi_error_exceeded"] += info.ue_csi_error_exceeded.sum(axis=1)
        s["tracking_error_max_m"] = np.maximum(s["tracking_error_max_m"], info.uav_tracking_error_max_m.max(axis=1))
        s["actions_clipped"] += info.ue_actions_clipped.sum(axis=1) + info.uav_actions_clipped.sum(axis=1)
        self._slots += 1
        self._ue_slots += info.ue_reward.shape[1]
        self._uav_slots += info.uav_reward.shape[1]

    def summary(self) -> EpisodeSummary:
        s = {key: value.copy() for key, value in self._sums.items()}
        ue_slots = max(self._ue_slots, 1)
        uav_slots = max(self._uav_slots, 1)
        for key in ("deadline_met_wc", "deadline_met_real", "ue_reward", "csi_error_exceeded"):
            s[key] /= ue_slots
        s["uav_reward"] /= uav_slots
        return EpisodeSummary(**s, slots=self._slots)
