"""The MAVLink stream of a ``--flight ideal`` mission, synthesised: no vehicle flies it.

IDEAL mode is the paper's kinematics (docs/model.md "Flight") and has no MAVLink chain, so there is no link
to record. To give such a mission the same tools as a flown one, this module writes the stream a ground
station would have seen had the UAVs followed the paper's motion exactly, encoded with pymavlink over
in-memory links like the real chain's (the ground side records both directions):

    SET_POSITION_TARGET_LOCAL_NED  at the setpoint rate, the exact quadratic motion of the slot,
                                   q0 + v0 t + a t^2 / 2, v0 + a t, and a;
    LOCAL_POSITION_NED, GLOBAL_POSITION_INT, POSITION_TARGET_LOCAL_NED
                                   the same motion at the telemetry rates, without noise; at a slot's end
                                   the state the next slot starts from (the speed clipped to v_max);
    ATTITUDE                       the tilt a quadrotor facing north holds to produce a at constant
                                   altitude (roll, pitch from a / g; yaw and body rates 0);
    BATTERY_STATUS                 the pack drawn by the paper's flight energy, P(||v[n]||) over slot n;
    HEARTBEAT, NAMED_VALUE_FLOAT   as in a flown mission (the ground's HEARTBEAT too).

The acceleration of each slot is recovered from the slot's own start and end states,
a = 2 (q1 - q0 - v0 delta) / delta^2, which is exact for the paper's update. Because the paper's
acceleration is constant over a slot and jumps between slots, the stream's jerk is unbounded at the
boundaries and its speed may pass v_max inside a slot before the clip: ``missions.validate`` reports
that, which is the point of flying the chain instead. The export summary marks such a tlog as
synthesised.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from uavflight.energy import STANDARD_GRAVITY_MPS2, RotorcraftPowerParams, propulsion_power_w
from uavflight.fleet.chain import whole_number
from uavflight.fleet.config import FleetConfig
from uavflight.fleet.fleet import SlotFlight
from uavflight.frames import xyz_to_ned
from uavflight.mavlink.endpoint import MavEndpoint
from uavflight.mavlink.links import MemoryPipe
from uavflight.mavlink.messages import GROUND_COMPID, GROUND_SYSID, VEHICLE_COMPID, heartbeat_ground, setpoint_local_ned
from uavflight.mavlink.tlog import TlogWriter
from uavflight.vehicle.battery import BatteryState
from uavflight.vehicle.telemetry import STREAMS, TelemetryEncoder, VehicleState


class IdealStream:
    """M synthesised UAV links of one world (module docstring); sysids 1..M, the ground as system 255."""

    def __init__(
        self,
        num_uavs: int,
        *,
        slot_s: float,
        altitude_m: float,
        config: FleetConfig,
        power: RotorcraftPowerParams,
        recorder: TlogWriter,
    ) -> None:
        if isinstance(num_uavs, bool) or not isinstance(num_uavs, int) or not 1 <= num_uavs <= 254:
            raise ValueError(f"num_uavs = {num_uavs!r}: must be an integer in [1, 254] (one sysid each)")
        self.num_uavs = num_uavs
        self.sysids = list(range(1, num_uavs + 1))
        self.config = config
        self.slot_s = slot_s
        self.altitude_m = altitude_m
        self.power = power
        self._slot_us = whole_number(slot_s * 1e6, "slot_s in microseconds")
        self._sp_period_us = whole_number(1e6 / config.setpoint_rate_hz, "1e6 / setpoint_rate_hz (microseconds)")
        self._sp_per_slot = whole_number(self._slot_us / self._sp_period_us, "setpoints per slot")
        rates = config.telemetry.streams()
        self._periods_us = {name: round(1e6 / rates[name]) for name in STREAMS if rates[name] > 0}
        signing = config.signing()
        self._pipes = [MemoryPipe() for _ in self.sysids]
        self.ground = [
            MavEndpoint(
                p.ground,
                GROUND_SYSID,
                GROUND_COMPID,
                # distinct link ids: the ground endpoints share sysid and compid (see SigningConfig)
                signing=None if signing is None else dataclasses.replace(signing, link_id=i % 256),
                recorder=recorder,
            )
            for i, p in enumerate(self._pipes)
        ]
        self.vehicles = [
            MavEndpoint(p.vehicle, sysid, VEHICLE_COMPID, signing=signing)
            for p, sysid in zip(self._pipes, self.sysids, strict=True)
        ]
        self.setpoints_received = np.zeros(num_uavs, dtype=np.int64)
        self.telemetry = TelemetryEncoder(self.vehicles, config.home, config.start_time_us)
        self._gcs_heartbeat = heartbeat_ground()

    # -- episode ---------------------------------------------------------------------------------------
    def reset(self, pos_xy_m: NDArray) -> None:
        """UAVs at rest at pos_xy_m (M, 2) at the flight altitude, time 0; every stream reports once."""
        xy = np.asarray(pos_xy_m, dtype=np.float64)
        if xy.shape != (self.num_uavs, 2) or not np.all(np.isfinite(xy)):
            raise ValueError(f"pos_xy_m must be finite with shape ({self.num_uavs}, 2), got {xy.shape}")
        self.battery = BatteryState.fresh(self.num_uavs)
        self._energy_j = np.zeros(self.num_uavs)
        self._drawn_j = np.zeros(self.num_uavs)
        zeros = np.zeros((self.num_uavs, 2))
        hover_w = propulsion_power_w(np.zeros(self.num_uavs), self.power)
        self._send_telemetry(0, set(self._periods_us), xy, zeros, zeros, np.zeros(self.num_uavs), hover_w)

    def fly_slot(self, slot_index: int, flight: SlotFlight) -> None:
        """Send the setpoints and telemetry of one IDEAL-mode slot of world 0 (Fleet.step's SlotFlight)."""
        q0 = flight.flown_pos_xyz_m[0, :, 0, :2]
        q1 = flight.flown_pos_xyz_m[0, :, -1, :2]
        v0 = flight.flown_vel_xyz_mps[0, :, 0, :2]
        v1 = flight.flown_vel_xyz_mps[0, :, -1, :2]
        d = self.slot_s
        accel = 2.0 * (q1 - q0 - v0 * d) / (d * d)
        power_w = flight.energy_fly_j[0] / d  # the paper's E_fly = P(||v[n]||) delta
        start_us = slot_index * self._slot_us
        sp_offsets = np.arange(self._sp_per_slot, dtype=np.int64) * self._sp_period_us
        due: dict[int, set[str]] = {}
        for name, period in self._periods_us.items():
            # telemetry due at the slot's last instant belongs to the slot (as in uavflight.fleet.chain)
            first = start_us // period + 1
            for k in range(first, (start_us + self._slot_us) // period + 1):
                due.setdefault(k * period - start_us, set()).add(name)
        for offset in sorted(set(due) | set(sp_offsets.tolist())):
            tau = offset / 1e6
            if offset == self._slot_us:
                pos, vel = q1, v1
            else:
                pos, vel = q0 + v0 * tau + 0.5 * accel * tau * tau, v0 + accel * tau
            if offset in due:
                energy = self._energy_j + power_w * tau
                self._send_telemetry(start_us + offset, due[offset], pos, vel, accel, energy, power_w)
            if offset < self._slot_us and offset % self._sp_period_us == 0:
                self._send_setpoints(start_us + offset, pos, vel, accel)
        self._energy_j = self._energy_j + power_w * d

    def send_named_values(self, time_since_start_us: int, values: dict[str, NDArray]) -> None:
        """NAMED_VALUE_FLOAT from every UAV at time_since_start_us: name -> (M,) values."""
        t_us = self.config.start_time_us + time_since_start_us
        self.telemetry.send_named_values(t_us, {k: np.asarray(v).reshape(self.num_uavs) for k, v in values.items()})
        for endpoint in self.ground:
            endpoint.poll(t_us)

    def close(self) -> None:
        for pipe in self._pipes:
            pipe.close()

    # -- frames ----------------------------------------------------------------------------------------
    def _ned(self, pos_xy: NDArray, vel_xy: NDArray, acc_xy: NDArray) -> tuple[list, list, list]:
        n = self.num_uavs
        pos = xyz_to_ned(np.column_stack((pos_xy, np.full(n, self.altitude_m))))
        vel = xyz_to_ned(np.column_stack((vel_xy, np.zeros(n))))
        acc = xyz_to_ned(np.column_stack((acc_xy, np.zeros(n))))
        return pos, vel, acc

    def _send_setpoints(self, since_us: int, pos_xy: NDArray, vel_xy: NDArray, acc_xy: NDArray) -> None:
        t_us = self.config.start_time_us + since_us
        boot_ms = since_us // 1000
        pos, vel, acc = (a.tolist() for a in self._ned(pos_xy, vel_xy, acc_xy))
        for i, endpoint in enumerate(self.ground):
            endpoint.send(setpoint_local_ned(self.sysids[i], boot_ms, pos[i], vel[i], acc[i]), t_us)
        for i, endpoint in enumerate(self.vehicles):
            self.setpoints_received[i] += len(endpoint.poll(t_us))

    def _send_telemetry(
        self,
        since_us: int,
        due: set[str],
        pos_xy: NDArray,
        vel_xy: NDArray,
        acc_xy: NDArray,
        energy_j: NDArray,
        power_w: NDArray,
    ) -> None:
        t_us = self.config.start_time_us + since_us
        pos_ned, vel_ned, acc_ned = self._ned(pos_xy, vel_xy, acc_xy)
        state = VehicleState(pos_ned_m=pos_ned, vel_ned_mps=vel_ned)
        if "attitude" in due or "global_position" in due:
            tilt = acc_ned[:, :2] / STANDARD_GRAVITY_MPS2  # the tilt vector of uavflight.vehicle.dynamics
            pitch = -np.arctan(tilt[:, 0])
            roll = np.arctan2(tilt[:, 1], np.hypot(1.0, tilt[:, 0]))
            state.attitude_rad = np.column_stack((roll, pitch, np.zeros(self.num_uavs)))
            state.body_rates_radps = np.zeros((self.num_uavs, 3))
        if "battery" in due:
            self.battery.draw(energy_j - self._drawn_j, self.config.battery)
            self._drawn_j = energy_j.copy()
            volts = self.battery.voltage_v(self.config.battery)
            state.battery_energy_used_j = self.battery.energy_used_j
            state.battery_voltage_v = volts
            state.battery_current_a = power_w / volts
            state.battery_remaining_frac = self.battery.remaining_frac(self.config.battery)
            state.battery_charge_used_c = self.battery.charge_used_mah * 3.6
        state.target_pos_ned_m, state.target_vel_ned_mps, state.target_acc_ned_mps2 = pos_ned, vel_ned, acc_ned
        if "heartbeat" in due:
            for endpoint in self.ground:
                endpoint.send(self._gcs_heartbeat, t_us)
        self.telemetry.send(t_us, due, state)
        for endpoint in self.ground:
            endpoint.poll(t_us)
