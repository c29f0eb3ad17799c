"""One flown slot of a group of worlds: what the fleet (and each of its flight chains) returns."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from uavflight.guidance.planner import SlotReference


@dataclass(frozen=True)
class SlotFlight:
    """One flown slot. World-major arrays: (B, M, ...); MEC frame (x east, y north, altitude up).

    pos_xyz_m, vel_xyz_mps: the true state at the slot's end. pos_est_xyz_m, vel_est_xyz_mps: what the
    ground knows then (the filter's estimate; the truth in IDEAL mode). energy_fly_j: propulsion energy
    of the slot. tracking_error_max_m: largest horizontal distance between flown and reference positions
    over the slot (0 in IDEAL mode). times_s (T,): the flown samples' times since reset, with
    flown_pos_xyz_m, flown_vel_xyz_mps (B, M, T, 3). reference: the slot's jerk-limited reference (RUCKIG
    only; its arrays are (B*M, ...), world-major). intended_xy_m (B, M, 2): where the commands alone
    would have taken the UAVs (q + v delta + a delta^2 / 2, from the reference state in RUCKIG mode),
    what the out-of-region penalty scores; fenced (B, M): the geofence acted (uavflight.guidance.fence).
    The separation guard (uavflight.guidance.separation) runs before the slot is flown: in the RUCKIG chain,
    which then fills deconflicted and flown_accel_xy_mps2, or in the Fleet (IDEAL), which fills them for
    IdealKinematics (left None by that backend alone); the Fleet fills unguarded_xy_m in either mode:
    deconflicted (B, M), the guard changed the UAV's command; flown_accel_xy_mps2 (B, M, 2), the commands
    flown, the guard's; unguarded_xy_m (B, M, 2), the end position moved by what the guard took from the
    command, on the paper's kinematics (+ (a_commanded - a_flown) delta^2 / 2; the end position itself where
    the guard did not act), what the collision penalty scores. intended_xy_m, from the Fleet, is that of the
    command as the agent gave it (a backend's is that of the command it flew).
    """

    pos_xyz_m: NDArray[np.float64]
    vel_xyz_mps: NDArray[np.float64]
    pos_est_xyz_m: NDArray[np.float64]
    vel_est_xyz_mps: NDArray[np.float64]
    energy_fly_j: NDArray[np.float64]
    tracking_error_max_m: NDArray[np.float64]
    times_s: NDArray[np.float64]
    flown_pos_xyz_m: NDArray[np.float64]
    flown_vel_xyz_mps: NDArray[np.float64]
    slot_start_s: float
    intended_xy_m: NDArray[np.float64]
    fenced: NDArray[np.bool_]
    reference: SlotReference | None = None
    failsafe_active: NDArray[np.bool_] | None = None
    deconflicted: NDArray[np.bool_] | None = None
    unguarded_xy_m: NDArray[np.float64] | None = None
    flown_accel_xy_mps2: NDArray[np.float64] | None = None

    @classmethod
    def concatenate(cls, parts: list[SlotFlight]) -> SlotFlight:
        """The slots of consecutive world groups flown together, as one (worlds in the order given)."""
        shared = {"times_s", "slot_start_s", "reference"}
        joined = {
            f.name: np.concatenate([getattr(p, f.name) for p in parts])
            for f in dataclasses.fields(cls)
            if f.name not in shared and getattr(parts[0], f.name) is not None
        }
        reference = None if parts[0].reference is None else SlotReference.concatenate([p.reference for p in parts])
        return cls(times_s=parts[0].times_s, slot_start_s=parts[0].slot_start_s, reference=reference, **joined)
