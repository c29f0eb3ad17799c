"""The service region as a geofence: the UAVs are kept inside [0, X]^2, and what they tried is reported.

The paper's UAVs serve a square region, and its out-of-region penalty P_o = 1 + ||q - clip(q, 0, X)|| /
v_max measures a distance on the scale of one slot's flight: the distance by which the slot's motion
would have left the region. Without a fence, an untrained policy drifts out in its first minute and
spends the episode kilometres away, every UAV reward pinned at the clip of [-5, 5] with nothing left to
learn from. A fence is also what a real fleet flies with (ArduPilot's AC_Fence, FENCE_ACTION brake).

IDEAL mode (the paper's kinematics): the slot's end position is clipped to the region and the velocity
component that points out of it through a wall the UAV stands on is zeroed.

RUCKIG mode: the fence acts on the commanded target velocity before the jerk-limited planner sees it.
Towards each wall the target's outward component is held to sqrt(2 a_brake (d - margin)), the speed
from which the UAV can still stop at a_brake short of the wall, so braking starts early enough for
the jerk limit; the resulting command is scaled back under a_max if it has to be.

Either way ``intended_xy_m``, where the agent's command alone would have taken the UAV
(q + v delta + a delta^2 / 2), is what the out-of-region penalty scores, and every intervention is
counted. In IDEAL mode a UAV clipped at a wall that keeps pushing is penalised for it; in RUCKIG mode
the fence starts braking so far out (about 170 m from a wall at 20 m/s) that a command's one-slot reach
stays inside and P_o stays 1: the fence, not the penalty, keeps the UAV in.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from uavflight.checks import require_enum, require_nonnegative, require_positive


class FenceMode(Enum):
    """REGION keeps the UAVs inside the service region; NONE lets them fly anywhere."""

    REGION = "region"
    NONE = "none"


@dataclass(frozen=True)
class FenceParams:
    mode: FenceMode = FenceMode.REGION
    # Braking at a quarter of a_max leaves the jerk-limited reference room to reach that deceleration
    # along the wall's normal whatever its plan does along the wall (measured: at half of a_max random
    # commands took the reference up to 12 m past the wall).
    brake_accel_frac: float = 0.25
    # Stop this far inside the wall. What a validator reads are the telemetry's fixes, which carry the GNSS
    # noise (sigma 2.1 m per horizontal axis): the margin covers the reference's overshoot past its braking
    # point (at most 2.6 m measured), the tracking error (at most 0.6 m) and 6 sigma of the noise (12.7 m),
    # so that a UAV held against a wall all episode never has a fix outside it (as the altitude tolerance's
    # 6 sigma; at 10 m the exported missions of policies that hug a wall failed on fixes 0.1-1.7 m out).
    # It is the separation guard's margin too (uavflight.guidance.separation).
    margin_m: float = 20.0

    def __post_init__(self) -> None:
        require_enum(self, "mode", FenceMode)
        require_positive(self, ("brake_accel_frac",))
        require_nonnegative(self, ("margin_m",))
        if self.brake_accel_frac > 1.0:
            raise ValueError(f"FenceParams.brake_accel_frac = {self.brake_accel_frac!r}: must be <= 1")


def intended_position(pos_xy_m: NDArray, vel_xy_mps: NDArray, accel_xy_mps2: NDArray, slot_s: float) -> NDArray:
    """q + v delta + a delta^2 / 2: where the command alone takes each UAV, (N, 2)."""
    return pos_xy_m + vel_xy_mps * slot_s + 0.5 * accel_xy_mps2 * slot_s * slot_s


def fence_ideal(
    pos_xy_m: NDArray, vel_xy_mps: NDArray, region_m: float
) -> tuple[NDArray, NDArray, NDArray[np.bool_]]:
    """Clip the end positions (N, 2) into [0, X]^2 and zero the outward velocity at the walls touched.

    Returns (position, velocity, fenced (N,) bool).
    """
    clipped = np.clip(pos_xy_m, 0.0, region_m)
    low = pos_xy_m <= 0.0
    high = pos_xy_m >= region_m
    vel = np.where((low & (vel_xy_mps < 0.0)) | (high & (vel_xy_mps > 0.0)), 0.0, vel_xy_mps)
    fenced = np.any(clipped != pos_xy_m, axis=-1) | np.any(vel != vel_xy_mps, axis=-1)
    return clipped, vel, fenced


def fence_command(
    pos_xy_m: NDArray,
    vel_xy_mps: NDArray,
    accel_xy_mps2: NDArray,
    accel_cmd_xy_mps2: NDArray,
    slot_s: float,
    region_m: float,
    accel_max_mps2: float,
    jerk_max_mps3: float,
    params: FenceParams,
) -> tuple[NDArray, NDArray[np.bool_]]:
    """The command (N, 2) that keeps each target velocity inside the fence's speed allowance.

    pos_xy_m, vel_xy_mps, accel_xy_mps2: the reference state the planner starts from (N, 2). An
    acceleration towards a wall keeps carrying the reference towards it until the jerk limit has
    brought it to zero (for a / j_max), so the room to that wall is counted from where that leaves the
    reference. Returns (command, fenced (N,)).
    """
    a_brake = params.brake_accel_frac * accel_max_mps2
    target = vel_xy_mps + accel_cmd_xy_mps2 * slot_s
    # Distance the reference still covers towards each wall while its acceleration decays: the upper
    # wall sees the positive components, the lower wall the negative ones.
    up_t = np.maximum(accel_xy_mps2, 0.0) / jerk_max_mps3
    down_t = np.maximum(-accel_xy_mps2, 0.0) / jerk_max_mps3
    carry_up = np.maximum(vel_xy_mps, 0.0) * up_t + 0.5 * np.maximum(accel_xy_mps2, 0.0) * up_t * up_t
    carry_down = np.maximum(-vel_xy_mps, 0.0) * down_t + 0.5 * np.maximum(-accel_xy_mps2, 0.0) * down_t * down_t
    room_high = np.maximum(region_m - params.margin_m - pos_xy_m - carry_up, 0.0)
    room_low = np.maximum(pos_xy_m - params.margin_m - carry_down, 0.0)
    allowed_high = np.sqrt(2.0 * a_brake * room_high)
    allowed_low = -np.sqrt(2.0 * a_brake * room_low)
    fenced_target = np.clip(target, allowed_low, allowed_high)
    fenced = np.any(fenced_target != target, axis=-1)
    command = (fenced_target - vel_xy_mps) / slot_s
    norm = np.linalg.norm(command, axis=-1, keepdims=True)
    scale = np.minimum(1.0, accel_max_mps2 / np.maximum(norm, 1e-300))
    command = np.where(fenced[:, None], command * scale, accel_cmd_xy_mps2)
    return command, fenced
