"""Simulated multirotors on MAVLink links: they read their setpoints from the link, fly, report telemetry.

Each of the N vehicles (B worlds x M UAVs) owns one MAVLink 2 endpoint (its sysid, the autopilot's
component id) on its own link. On every poll it parses what arrived, keeps the SET_POSITION_TARGET_LOCAL_NED
frames addressed to it in MAV_FRAME_LOCAL_NED with the position + velocity + acceleration type mask,
and counts and ignores everything else (foreign sysids, other frames or masks; malformed bytes are
counted by the endpoint; the ground station's HEARTBEAT is counted apart). The physics and the autopilot
are ``MultirotorBatch``; the telemetry it sends, at the rates of ``TelemetryRates``:

    HEARTBEAT                   quadrotor, ArduCopter GUIDED, armed
    LOCAL_POSITION_NED          the navigation solution: true position + GNSS-like fix noise, true velocity
    GLOBAL_POSITION_INT         the same solution, geodetic from the home point
    ATTITUDE                    roll, pitch, yaw and body rates
    BATTERY_STATUS              energy drawn by the propulsion model, pack voltage and current
    POSITION_TARGET_LOCAL_NED   the setpoint the autopilot is tracking now (its advanced copy)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from uavflight.checks import require_nonnegative
from uavflight.energy import RotorcraftPowerParams
from uavflight.frames import GeoHome
from uavflight.mavlink.batch import MemoryEndpoints
from uavflight.mavlink.codec import MavlinkCodec, uses_compiled
from uavflight.mavlink.endpoint import LinkStats, MavEndpoint
from uavflight.mavlink.links import Link
from uavflight.mavlink.messages import (
    MAV_FRAME_LOCAL_NED,
    TYPE_MASK_POS_VEL_ACC,
    VEHICLE_COMPID,
    heartbeat_vehicle,
    setpoint_local_ned,
)
from uavflight.mavlink.signing import SigningConfig
from uavflight.streams import WorldNormals, child_seed
from uavflight.vehicle.battery import BatteryParams, BatteryState
from uavflight.vehicle.dynamics import FlightRecord, MultirotorBatch
from uavflight.vehicle.params import MultirotorParams, VehicleKernel
from uavflight.vehicle.sensors import draw_position_fix_noise
from uavflight.vehicle.telemetry import BatchTelemetryEncoder, TelemetryEncoder, VehicleState
from uavflight.vehicle.uplink import take_setpoints
from uavflight.vehicle.wind import WindParams


@dataclass(frozen=True)
class TelemetryRates:
    """Rates (Hz) of the vehicles' telemetry; 0 turns a stream off.

    What a 57600-baud telemetry radio carries for a handful of vehicles. HEARTBEAT at 1 Hz is MAVLink's
    convention; 4 Hz for LOCAL_POSITION_NED is MAVProxy's default stream rate (``set streamrate 4``),
    and it is what the ground filter fuses; the others are at the 1-2 Hz a ground station displays.
    """

    heartbeat_hz: float = 1.0
    local_position_hz: float = 4.0
    global_position_hz: float = 2.0
    attitude_hz: float = 2.0
    battery_hz: float = 1.0
    position_target_hz: float = 1.0

    def __post_init__(self) -> None:
        require_nonnegative(
            self,
            (
                "heartbeat_hz",
                "local_position_hz",
                "global_position_hz",
                "attitude_hz",
                "battery_hz",
                "position_target_hz",
            ),
        )
        if self.local_position_hz <= 0:
            raise ValueError("TelemetryRates.local_position_hz = 0: the ground filter needs LOCAL_POSITION_NED fixes")

    def streams(self) -> dict[str, float]:
        return {
            "heartbeat": self.heartbeat_hz,
            "local_position": self.local_position_hz,
            "global_position": self.global_position_hz,
            "attitude": self.attitude_hz,
            "battery": self.battery_hz,
            "position_target": self.position_target_hz,
        }


@dataclass
class VehicleLinkCounts:
    """Per-vehicle counts of what the vehicle side did with incoming frames (N,) int."""

    setpoints_accepted: NDArray[np.int64]
    foreign: NDArray[np.int64]  # addressed to another sysid
    unsupported: NDArray[np.int64]  # other messages, frames or type masks
    gcs_heartbeats: NDArray[np.int64]  # the ground station's HEARTBEAT


class SimulatedMultirotors:
    """N MultirotorBatch vehicles behind N MAVLink endpoints (see the module docstring)."""

    def __init__(
        self,
        links: list[Link],
        sysids: list[int],
        *,
        params: MultirotorParams,
        wind: WindParams,
        battery: BatteryParams,
        power: RotorcraftPowerParams,
        home: GeoHome,
        boot_time_us: int,
        seed: np.random.SeedSequence | Sequence[np.random.SeedSequence],
        signing: SigningConfig | None = None,
        codec: MavlinkCodec = MavlinkCodec.PYMAVLINK,
        kernel: VehicleKernel = VehicleKernel.NUMBA,
    ) -> None:
        """seed: one SeedSequence for all N vehicles (one world), or one per world of N / len(seed)
        vehicles (world-major), each world's gusts and GNSS noise from its own children 0 and 1.
        codec: the compiled codec speaks for every vehicle at once where it may (``mavlink.codec.uses_compiled``);
        ``endpoints`` is then empty and ``bank`` holds the speakers.
        kernel: what steps the physics (``VehicleKernel``: the compiled kernel, or numpy, its reference)."""
        n = len(links)
        if len(sysids) != n:
            raise ValueError(f"{n} links but {len(sysids)} sysids")
        worlds = (seed,) if isinstance(seed, np.random.SeedSequence) else tuple(seed)
        dyn_seed = [child_seed(s, 0) for s in worlds]
        noise_seed = [child_seed(s, 1) for s in worlds]
        self.num_vehicles = n
        self.sysids = list(sysids)
        self.bank: MemoryEndpoints | None = None
        self.endpoints: list[MavEndpoint] = []
        if uses_compiled(codec, signed=signing is not None, recorded=False):
            self.bank = MemoryEndpoints(links, self.sysids, [VEHICLE_COMPID] * n)
        else:
            self.endpoints = [
                MavEndpoint(link, sysid, VEHICLE_COMPID, signing=signing)
                for link, sysid in zip(links, sysids, strict=True)
            ]
        # The batch flies on the packs and draws their energy as it steps (kernel: what steps it).
        self.dynamics = MultirotorBatch(
            n, params, wind, seed=dyn_seed, rotorcraft=power, battery=battery, kernel=kernel
        )
        self.fix_noise = params.gnss
        self.battery_params = battery
        self.power = power
        self.home = home
        self.boot_time_us = boot_time_us
        self._noise = WorldNormals.of(noise_seed, n)
        self.battery: BatteryState = self.dynamics.battery
        # the counts' arrays are the rows of one (4, n) array, which the compiled uplink (uplink.py) adds to
        self._count_rows = np.zeros((4, n), dtype=np.int64)
        self.counts = VehicleLinkCounts(*self._count_rows)
        self._heartbeat = heartbeat_vehicle()
        self.telemetry: TelemetryEncoder | BatchTelemetryEncoder = (
            TelemetryEncoder(self.endpoints, home, boot_time_us)
            if self.bank is None
            else BatchTelemetryEncoder(self.bank, home, boot_time_us)
        )
        self._power_w = self.dynamics.power_w  # the batch keeps it up to date in place
        self._setpoint_type = type(setpoint_local_ned(1, 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        self._sp_pos = np.zeros((n, 3))
        self._sp_vel = np.zeros((n, 3))
        self._sp_acc = np.zeros((n, 3))
        self._sp_mask = np.zeros(n, dtype=bool)
        self._sysid_array = np.array(self.sysids, dtype=np.int64)
        self.last_fix_ned_m = np.zeros((n, 3))

    def reset(self, pos_ned_m: NDArray, vel_ned_mps: NDArray | None = None) -> None:
        self.dynamics.reset(pos_ned_m, vel_ned_mps)  # the packs too, in place

    # -- uplink --------------------------------------------------------------------------------------
    def receive(self, time_us: int) -> NDArray[np.bool_]:
        """Parse every vehicle's link; hand the latest valid setpoint of each to its autopilot.

        Returns the mask of vehicles that took a new setpoint.
        """
        mask = self._sp_mask
        mask[:] = False
        if self.bank is not None:
            self._receive_batch()
            if mask.any():
                self.dynamics.set_setpoints(mask, self._sp_pos, self._sp_vel, self._sp_acc)
            return mask.copy()
        setpoint_type = self._setpoint_type
        heartbeat_type = type(self._heartbeat)
        for i, endpoint in enumerate(self.endpoints):
            sysid = self.sysids[i]
            for msg in endpoint.poll(time_us):
                if type(msg) is not setpoint_type:
                    if type(msg) is heartbeat_type:
                        self.counts.gcs_heartbeats[i] += 1
                    else:
                        self.counts.unsupported[i] += 1
                    continue
                if msg.target_system != sysid:
                    self.counts.foreign[i] += 1
                    continue
                if msg.coordinate_frame != MAV_FRAME_LOCAL_NED or msg.type_mask != TYPE_MASK_POS_VEL_ACC:
                    self.counts.unsupported[i] += 1
                    continue
                self._sp_pos[i] = (msg.x, msg.y, msg.z)
                self._sp_vel[i] = (msg.vx, msg.vy, msg.vz)
                self._sp_acc[i] = (msg.afx, msg.afy, msg.afz)
                mask[i] = True
                self.counts.setpoints_accepted[i] += 1
        if mask.any():
            self.dynamics.set_setpoints(mask, self._sp_pos, self._sp_vel, self._sp_acc)
        return mask.copy()

    def _receive_batch(self) -> None:
        """What receive does with each message, for every vehicle at once from the compiled codec's frames."""
        frames = self.bank.poll()
        if len(frames):
            take_setpoints(
                frames, self._sysid_array, self._count_rows, self._sp_pos, self._sp_vel, self._sp_acc, self._sp_mask
            )

    def link_stats(self) -> list[LinkStats]:
        """Each vehicle link's counters (``MavEndpoint.stats``)."""
        if self.bank is not None:
            return self.bank.link_stats()
        return [endpoint.stats for endpoint in self.endpoints]

    # -- physics ---------------------------------------------------------------------------------------
    def advance(self, num_steps: int, record: FlightRecord) -> None:
        """Fly num_steps physics steps, recording each, and draw their propulsion energy from the packs."""
        self.dynamics.advance(num_steps, record)

    # -- downlink --------------------------------------------------------------------------------------
    def send_telemetry(self, time_us: int, due: set[str]) -> None:
        """Encode and send the due streams of every vehicle at time_us (Unix microseconds)."""
        if not due:
            return
        dyn = self.dynamics
        state = VehicleState()
        if "local_position" in due or "global_position" in due:
            # The navigation solution: the true position with GNSS-like fix noise, the true velocity.
            fix = dyn.pos_ned_m + draw_position_fix_noise(self._noise, self.num_vehicles, self.fix_noise)
            self.last_fix_ned_m = fix
            state.pos_ned_m, state.vel_ned_mps = fix, dyn.vel_ned_mps
        if "attitude" in due or "global_position" in due:
            state.attitude_rad, state.body_rates_radps = dyn.attitude_rad, dyn.body_rates_radps
        if "battery" in due:
            volts = self.battery.voltage_v(self.battery_params)
            state.battery_energy_used_j = self.battery.energy_used_j
            state.battery_voltage_v = volts
            state.battery_current_a = self._power_w / volts
            state.battery_remaining_frac = self.battery.remaining_frac(self.battery_params)
            state.battery_charge_used_c = self.battery.charge_used_mah * 3.6
        if "position_target" in due:
            state.target_pos_ned_m, state.target_vel_ned_mps, state.target_acc_ned_mps2 = dyn.reference_ned()
        self.telemetry.send(time_us, due, state)

    def send_named_values(self, time_us: int, values: dict[str, NDArray]) -> None:
        """NAMED_VALUE_FLOAT per vehicle for each name (at most 10 characters) -> (N,) values."""
        self.telemetry.send_named_values(time_us, values)
