"""The paper's kinematics as a fleet backend (docs/model.md "Flight"): no MAVLink, no vehicle.

q <- q + v delta + a delta^2 / 2, v <- v + a delta with the speed clipped to v_max, the geofence clipping the
position and the outward velocity, E_fly = P(||v[n]||) delta. What the ground knows is the truth.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from uavflight.energy import RotorcraftPowerParams, propulsion_power_w
from uavflight.fleet.slot_flight import SlotFlight
from uavflight.guidance.fence import FenceMode, FenceParams, fence_ideal, intended_position
from uavflight.guidance.limits import KinematicLimits


class IdealKinematics:
    """B x M UAVs flown by the paper's kinematics (``uavflight.fleet.backend.FlightBackend``)."""

    in_process = True

    def __init__(
        self,
        num_worlds: int,
        num_uavs: int,
        *,
        limits: KinematicLimits,
        slot_s: float,
        power: RotorcraftPowerParams,
        fence: FenceParams,
    ) -> None:
        self.num_worlds, self.num_uavs = num_worlds, num_uavs
        self.n = num_worlds * num_uavs
        self.limits, self.slot_s, self.power, self.fence = limits, slot_s, power, fence
        self._pos = np.zeros((self.n, 3))
        self._vel = np.zeros((self.n, 3))
        self._slot_index = 0
        self._pending: SlotFlight | None = None

    def reset(
        self, uav_xy_m: NDArray[np.float64], seeds: tuple[np.random.SeedSequence, ...]
    ) -> tuple[tuple[NDArray, NDArray], tuple[NDArray, NDArray]]:
        # The paper's kinematics draw nothing: the seeds go unused.
        self._pos = np.column_stack((uav_xy_m, np.full(self.n, self.limits.altitude_m)))
        self._vel = np.zeros((self.n, 3))
        self._slot_index = 0
        return (self._pos.copy(), self._vel.copy()), (self._pos.copy(), self._vel.copy())

    def begin_step(self, accel_cmd_xy_mps2: NDArray[np.float64]) -> None:
        # The kinematics cost microseconds: fly the slot now.
        self._pending = self._fly(accel_cmd_xy_mps2)

    def finish_step(self) -> SlotFlight:
        flight, self._pending = self._pending, None
        if flight is None:
            raise RuntimeError("no slot in flight: call begin_step() first")
        return flight

    def _fly(self, a: NDArray[np.float64]) -> SlotFlight:
        d, v_max = self.slot_s, self.limits.speed_max_mps
        q0, v0 = self._pos[:, :2], self._vel[:, :2]
        intended = intended_position(q0, v0, a, d)
        v1 = v0 + a * d
        speed = np.linalg.norm(v1, axis=-1, keepdims=True)
        v1 = np.where(speed > v_max, v1 * (v_max / np.maximum(speed, 1e-300)), v1)
        if self.fence.mode is FenceMode.REGION:
            q1, v1, fenced = fence_ideal(intended, v1, self.limits.region_size_m)
        else:
            q1, fenced = intended, np.zeros(self.n, dtype=bool)
        energy = propulsion_power_w(np.linalg.norm(v0, axis=-1), self.power) * d
        start_pos, start_vel = self._pos, self._vel
        self._pos = np.column_stack((q1, start_pos[:, 2]))
        self._vel = np.column_stack((v1, np.zeros(self.n)))
        t0 = self._slot_index * d
        self._slot_index += 1
        bm = self._bm
        return SlotFlight(
            pos_xyz_m=bm(self._pos.copy()),
            vel_xyz_mps=bm(self._vel.copy()),
            pos_est_xyz_m=bm(self._pos.copy()),
            vel_est_xyz_mps=bm(self._vel.copy()),
            energy_fly_j=bm(energy),
            tracking_error_max_m=np.zeros((self.num_worlds, self.num_uavs)),
            times_s=np.array([t0, t0 + d]),
            flown_pos_xyz_m=bm(np.stack((start_pos, self._pos), axis=1)),
            flown_vel_xyz_mps=bm(np.stack((start_vel, self._vel), axis=1)),
            slot_start_s=t0,
            intended_xy_m=bm(intended),
            fenced=bm(fenced),
        )

    def _bm(self, rows: NDArray) -> NDArray:
        return rows.reshape(self.num_worlds, self.num_uavs, *rows.shape[1:])

    def send_named_values(self, values: dict[str, NDArray[np.float64]]) -> None:
        raise ValueError("named values travel over MAVLink: only in RUCKIG mode")

    def link_counts(self) -> dict[str, NDArray[np.int64]]:
        raise ValueError("link counters exist only in RUCKIG mode")

    def close(self) -> None:
        self._pending = None
