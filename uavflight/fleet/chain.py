"""The RUCKIG flight chain for one group of n UAVs (a slice of the fleet's worlds), in one process: a fleet backend.

Per slot (docs/design.md, one slot's data path, step 4): the separation guard backs off the commands that would
bring a pair of a world's UAVs under d_min (uavflight.guidance.separation, predicting on the reference); the
planner's jerk-limited reference of the commands it lets through, sampled at the
setpoint rate, goes out as SET_POSITION_TARGET_LOCAL_NED over each UAV's MAVLink link; the simulated multirotors
parse their frames and fly them at the physics rate; their telemetry comes back over the same links at the
telemetry rates; the ground parses it and fuses the position fixes in its Kalman filter; the propulsion
energy integrates P(||v_air||) over the flown samples.

Events run on the physics-step grid: the setpoints of a slot at its steps 0, k, 2k, ... (k = physics
steps per setpoint), each telemetry stream at the first step at or after it falls due. Telemetry due at
a slot's last instant belongs to that slot, so the estimate a slot ends with has seen its last fix.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from uavflight.energy import RotorcraftPowerParams, propulsion_energy_j
from uavflight.fleet.config import FleetConfig
from uavflight.fleet.slot_flight import SlotFlight
from uavflight.frames import ned_to_xyz, xyz_to_ned
from uavflight.ground.estimator import PositionEstimator
from uavflight.ground.station import GroundStation
from uavflight.guidance.fence import FenceMode, fence_command, intended_position
from uavflight.guidance.limits import KinematicLimits
from uavflight.guidance.planner import JerkLimitedPlanner
from uavflight.guidance.separation import ReferenceMotion, SeparationGuard
from uavflight.mavlink.codec import MavlinkCodec
from uavflight.mavlink.links import MemoryPipe
from uavflight.mavlink.tlog import TlogWriter
from uavflight.vehicle.dynamics import FlightRecord
from uavflight.vehicle.multirotor import SimulatedMultirotors


def whole_number(value: float, what: str) -> int:
    """value as an int, or a ValueError naming what it is when it is not a whole number >= 1."""
    n = round(value)
    if n < 1 or abs(value - n) > 1e-9 * max(1.0, abs(value)):
        raise ValueError(f"{what} = {value!r}: must be a whole number >= 1")
    return n


class FlightChain:
    """n UAVs flown through ruckig -> MAVLink -> vehicles -> telemetry -> filter (module docstring)."""

    in_process = True

    def __init__(
        self,
        sysids: list[int],
        *,
        num_uavs: int,
        limits: KinematicLimits,
        slot_s: float,
        power: RotorcraftPowerParams,
        config: FleetConfig,
        recorder: TlogWriter | None = None,
    ) -> None:
        self.sysids = list(sysids)
        self.n = len(sysids)
        if self.n % num_uavs:
            raise ValueError(f"{self.n} UAVs are not whole worlds of num_uavs = {num_uavs}")
        self.num_worlds, self.num_uavs = self.n // num_uavs, num_uavs
        self.limits, self.slot_s, self.power, self.config = limits, slot_s, power, config
        self.recorder = recorder
        rate = config.vehicle.physics_rate_hz
        self._dt_us = whole_number(1e6 / rate, "1e6 / physics_rate_hz (physics step in microseconds)")
        self._slot_steps = whole_number(slot_s * rate, "slot_s * physics_rate_hz (physics steps per slot)")
        self._sp_steps = whole_number(rate / config.setpoint_rate_hz, "physics_rate_hz / setpoint_rate_hz")
        self.planner = JerkLimitedPlanner(self.n, limits, slot_s, config.setpoint_rate_hz)
        # The separation guard of these worlds, on this planner's reference state (the ground's own plan), here in
        # the process that flies them: with worker processes each guards its slice of worlds at the same time
        # (pairs are within a world, so the slices change no decision).
        motion = ReferenceMotion(limits, slot_s, config.setpoint_rate_hz, config.fence)
        self.guard = SeparationGuard(self.num_worlds, num_uavs, config.separation, limits, slot_s, motion)
        self._record = FlightRecord(self.n, self._slot_steps + 1)
        self._periods_us = {name: round(1e6 / hz) for name, hz in config.telemetry.streams().items() if hz > 0}
        self.vehicles: SimulatedMultirotors | None = None
        self.ground: GroundStation | None = None
        self._pipes: list[MemoryPipe] = []
        self._pending: NDArray | None = None

    # -- episode ---------------------------------------------------------------------------------------
    def reset(
        self, uav_xy_m: NDArray, seeds: tuple[np.random.SeedSequence, ...]
    ) -> tuple[tuple[NDArray, NDArray], tuple[NDArray, NDArray]]:
        """UAVs at rest at uav_xy_m (n, 2), at the flight altitude, fresh links, time 0; the true and known
        (position, velocity) states, MEC frame. seeds: one per world of the chain's, in order."""
        cfg = self.config
        self.close()
        self._pipes = [MemoryPipe() for _ in range(self.n)]
        signing = cfg.signing()
        # a recorded chain (a tlog: pymavlink's) speaks through pymavlink on both sides, as a signed one does
        codec = cfg.codec if self.recorder is None else MavlinkCodec.PYMAVLINK
        self.vehicles = SimulatedMultirotors(
            [p.vehicle for p in self._pipes],
            self.sysids,
            params=cfg.vehicle,
            wind=cfg.wind,
            battery=cfg.battery,
            power=self.power,
            home=cfg.home,
            boot_time_us=cfg.start_time_us,
            seed=seeds,
            signing=signing,
            codec=codec,
            kernel=cfg.vehicle_kernel,
        )
        self.ground = GroundStation(
            [p.ground for p in self._pipes],
            self.sysids,
            PositionEstimator(self.n, cfg.estimator, cfg.vehicle.gnss),
            boot_time_us=cfg.start_time_us,
            signing=signing,
            recorder=self.recorder,
            codec=codec,
        )
        self.planner.reset(uav_xy_m)
        start_ned = xyz_to_ned(np.column_stack((uav_xy_m, np.full(self.n, self.limits.altitude_m))))
        self.vehicles.reset(start_ned)
        self.ground.estimator.reset(start_ned, np.zeros((self.n, 3)))
        self._step = 0
        self._next_due_us = dict.fromkeys(self._periods_us, 0)
        self._telemetry_at(0)
        return self.true_state_xyz(), self.known_state_xyz()

    # -- state -----------------------------------------------------------------------------------------
    def true_state_xyz(self) -> tuple[NDArray, NDArray]:
        dyn = self.vehicles.dynamics
        return ned_to_xyz(dyn.pos_ned_m), ned_to_xyz(dyn.vel_ned_mps)

    def known_state_xyz(self) -> tuple[NDArray, NDArray]:
        est = self.ground.estimator
        return ned_to_xyz(est.pos_ned_m), ned_to_xyz(est.vel_ned_mps)

    def time_us(self) -> int:
        return self.config.start_time_us + self._step * self._dt_us

    # -- one slot --------------------------------------------------------------------------------------
    def begin_step(self, accel_cmd_xy_mps2: NDArray) -> None:
        """Take the slot's commands (n, 2); the chain flies them in finish_step, in this process."""
        self._pending = accel_cmd_xy_mps2

    def finish_step(self) -> SlotFlight:
        pending, self._pending = self._pending, None
        if pending is None:
            raise RuntimeError("no slot in flight: call begin_step() first")
        return self.step(pending)

    def step(self, accel_cmd_xy_mps2: NDArray) -> SlotFlight:
        """Fly one slot from commands (n, 2) m/s^2 (checked by the caller), after the separation guard; its
        worlds' SlotFlight."""
        ref_pos, ref_vel, ref_acc = self.planner.state
        accel_cmd_xy_mps2, deconflicted = self.guard.deconflict(ref_pos, ref_vel, ref_acc, accel_cmd_xy_mps2)
        intended = intended_position(ref_pos, ref_vel, accel_cmd_xy_mps2, self.slot_s)
        command, fenced = accel_cmd_xy_mps2, np.zeros(self.n, dtype=bool)
        fence = self.config.fence
        if fence.mode is FenceMode.REGION:
            command, fenced = fence_command(
                ref_pos,
                ref_vel,
                ref_acc,
                accel_cmd_xy_mps2,
                self.slot_s,
                self.limits.region_size_m,
                self.limits.accel_max_mps2,
                self.limits.jerk_max_mps3,
                fence,
            )
        ref = self.planner.plan_slot(command)
        s0 = self._step
        end = s0 + self._slot_steps
        record = self._record
        record.clear()
        self.vehicles.dynamics.record_state(record)
        # The slot's setpoints in NED at once, (n, S, 3) each; the ground sends column sp_index at its instant.
        count = ref.pos_xy_m.shape[1]
        altitude, zeros = np.full((self.n, count, 1), self.limits.altitude_m), np.zeros((self.n, count, 1))
        sp_pos = xyz_to_ned(np.concatenate((ref.pos_xy_m, altitude), axis=-1))
        sp_vel = xyz_to_ned(np.concatenate((ref.vel_xy_mps, zeros), axis=-1))
        sp_acc = xyz_to_ned(np.concatenate((ref.accel_xy_mps2, zeros), axis=-1))
        sp_index, step = 0, s0
        while True:
            next_sp = s0 + sp_index * self._sp_steps
            target = min(next_sp if next_sp < end else end, max(self._next_telemetry_step(), step), end)
            if target > step:
                self.vehicles.advance(target - step, record)
                step = target
            if self._next_telemetry_step() <= step:
                self._telemetry_at(step)
            if step == next_sp and step < end:
                t_us = self.config.start_time_us + step * self._dt_us
                self.ground.send_setpoints(t_us, sp_pos[:, sp_index], sp_vel[:, sp_index], sp_acc[:, sp_index])
                self.vehicles.receive(t_us)
                sp_index += 1
            if step >= end and self._next_telemetry_step() > end:
                break
        self._step = end
        times = record.times_s.copy()
        flown_pos = ned_to_xyz(record.pos_ned_m).transpose(1, 0, 2)  # (n, T, 3)
        flown_vel = ned_to_xyz(record.vel_ned_mps).transpose(1, 0, 2)
        energy = propulsion_energy_j(times, record.horizontal_airspeed_mps(), self.power)
        t0 = s0 * self._dt_us / 1e6
        ref_xy, _, _ = ref.sample(times - t0)
        tracking = np.linalg.norm(flown_pos[..., :2] - ref_xy, axis=-1).max(axis=1)
        pos, vel = self.true_state_xyz()
        pos_est, vel_est = self.known_state_xyz()
        dyn = self.vehicles.dynamics

        def bm(rows: NDArray) -> NDArray:
            return rows.reshape(self.num_worlds, self.num_uavs, *rows.shape[1:])

        return SlotFlight(
            pos_xyz_m=bm(pos),
            vel_xyz_mps=bm(vel),
            pos_est_xyz_m=bm(pos_est),
            vel_est_xyz_mps=bm(vel_est),
            energy_fly_j=bm(energy),
            tracking_error_max_m=bm(tracking),
            times_s=times,
            flown_pos_xyz_m=bm(flown_pos),
            flown_vel_xyz_mps=bm(flown_vel),
            slot_start_s=t0,
            intended_xy_m=bm(intended),
            fenced=bm(fenced),
            reference=ref,
            failsafe_active=bm(dyn.failsafe_active),
            deconflicted=bm(deconflicted),
            flown_accel_xy_mps2=bm(accel_cmd_xy_mps2),
        )

    def _telemetry_at(self, step: int) -> None:
        """Send the telemetry due at this physics step and let the ground take it in."""
        since_us = step * self._dt_us
        due = set()
        for name, period in self._periods_us.items():
            if since_us >= self._next_due_us[name]:
                due.add(name)
                while self._next_due_us[name] <= since_us:
                    self._next_due_us[name] += period
        if due:
            t_us = self.config.start_time_us + since_us
            if "heartbeat" in due:
                self.ground.send_heartbeat(t_us)
            self.vehicles.send_telemetry(t_us, due)
            self.ground.receive(t_us)

    def _next_telemetry_step(self) -> int:
        return -(-min(self._next_due_us.values()) // self._dt_us)

    def send_named_values(self, values: dict[str, NDArray]) -> None:
        """NAMED_VALUE_FLOAT from every UAV now: name -> (n,) values."""
        t_us = self.time_us()
        self.vehicles.send_named_values(t_us, values)
        self.ground.receive(t_us)

    def link_counts(self) -> dict[str, NDArray]:
        """Per-UAV counters of both sides of the links (n,) each."""
        v, g = self.vehicles.counts, self.ground.counts
        vehicle_stats = self.vehicles.link_stats()
        ground_stats = self.ground.link_stats()
        return {
            "setpoints_accepted": v.setpoints_accepted.copy(),
            "setpoints_foreign": v.foreign.copy(),
            "uplink_unsupported": v.unsupported.copy(),
            "gcs_heartbeats": v.gcs_heartbeats.copy(),
            "uplink_bad_frames": np.array([s.frames_bad for s in vehicle_stats]),
            "uplink_unsigned_rejected": np.array(
                [s.frames_unsigned_rejected + s.frames_bad_signature for s in vehicle_stats]
            ),
            "fixes": g.fixes.copy(),
            "telemetry_other": g.other_telemetry.copy(),
            "downlink_bad_frames": np.array([s.frames_bad for s in ground_stats]),
        }

    def close(self) -> None:
        for pipe in self._pipes:
            pipe.close()
        self._pipes = []
