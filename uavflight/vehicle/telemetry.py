"""Encoding a vehicle's telemetry streams from its state arrays, for N vehicles on N MAVLink endpoints.

One encoder for every source of vehicle state: the simulated multirotors (``vehicle.multirotor``) and the
paper's kinematics synthesised into a stream (``missions.ideal_stream``) hand it arrays and it sends the
streams that are due, reusing one message object per vehicle and stream (pymavlink packs at once).

    heartbeat        HEARTBEAT (quadrotor, ArduCopter GUIDED, armed)
    local_position   LOCAL_POSITION_NED from pos_ned_m, vel_ned_mps
    global_position  GLOBAL_POSITION_INT, the same position geodetic from the home point
    attitude         ATTITUDE from attitude_rad (roll, pitch, yaw) and body_rates_radps
    battery          BATTERY_STATUS from the battery readings
    position_target  POSITION_TARGET_LOCAL_NED from the setpoint being tracked
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from uavflight.frames import GeoHome, ned_to_geodetic
from uavflight.mavlink import batch_messages
from uavflight.mavlink.batch import MemoryEndpoints
from uavflight.mavlink.endpoint import MavEndpoint
from uavflight.mavlink.messages import (
    attitude,
    battery_status,
    global_position_int_geodetic,
    heartbeat_vehicle,
    local_position_ned,
    named_value_float,
    position_target_local_ned,
)

#: The streams, in the order they are sent within one telemetry tick.
STREAMS = ("heartbeat", "local_position", "global_position", "attitude", "battery", "position_target")


@dataclass
class VehicleState:
    """What the telemetry reports, (N, ...) arrays in NED. Fields a due stream needs must be set."""

    pos_ned_m: NDArray | None = None
    vel_ned_mps: NDArray | None = None
    attitude_rad: NDArray | None = None
    body_rates_radps: NDArray | None = None
    target_pos_ned_m: NDArray | None = None
    target_vel_ned_mps: NDArray | None = None
    target_acc_ned_mps2: NDArray | None = None
    battery_energy_used_j: NDArray | None = None
    battery_voltage_v: NDArray | None = None
    battery_current_a: NDArray | None = None
    battery_remaining_frac: NDArray | None = None
    battery_charge_used_c: NDArray | None = None


class TelemetryEncoder:
    """Sends the due telemetry streams of N vehicles on their endpoints."""

    def __init__(self, endpoints: list[MavEndpoint], home: GeoHome, boot_time_us: int) -> None:
        self.endpoints = endpoints
        self.home = home
        self.boot_time_us = boot_time_us
        self._heartbeat = heartbeat_vehicle()
        self._cache: dict[str, list] = {}

    def _reused(self, name: str, make: Callable[[], object]) -> list:
        cache = self._cache.get(name)
        if cache is None:
            cache = [make() for _ in self.endpoints]
            self._cache[name] = cache
        return cache

    def send(self, time_us: int, due: set[str], state: VehicleState) -> None:
        """Encode and send the streams in due, at time_us (Unix microseconds)."""
        unknown = due - set(STREAMS)
        if unknown:
            raise ValueError(f"unknown telemetry streams {sorted(unknown)}; known: {STREAMS}")
        boot_ms = (time_us - self.boot_time_us) // 1000
        endpoints = self.endpoints
        if "heartbeat" in due:
            for endpoint in endpoints:
                endpoint.send(self._heartbeat, time_us)
        if "local_position" in due or "global_position" in due:
            pos_rows, vel_rows = state.pos_ned_m.tolist(), state.vel_ned_mps.tolist()
            if "local_position" in due:
                cache = self._reused("local_position", lambda: local_position_ned(0, (0, 0, 0), (0, 0, 0)))
                for i, endpoint in enumerate(endpoints):
                    endpoint.send(local_position_ned(boot_ms, pos_rows[i], vel_rows[i], into=cache[i]), time_us)
            if "global_position" in due:
                lat, lon, alt = (a.tolist() for a in ned_to_geodetic(state.pos_ned_m, self.home))
                rel = (-state.pos_ned_m[:, 2]).tolist()
                cache = self._reused(
                    "global_position", lambda: global_position_int_geodetic(0, 0.0, 0.0, 0.0, 0.0, (0, 0, 0), 0.0)
                )
                yaw = state.attitude_rad[:, 2].tolist() if state.attitude_rad is not None else [0.0] * len(endpoints)
                for i, endpoint in enumerate(endpoints):
                    msg = global_position_int_geodetic(
                        boot_ms, lat[i], lon[i], alt[i], rel[i], vel_rows[i], yaw[i], into=cache[i]
                    )
                    endpoint.send(msg, time_us)
        if "attitude" in due:
            att, rates = state.attitude_rad.tolist(), state.body_rates_radps.tolist()
            cache = self._reused("attitude", lambda: attitude(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            for i, endpoint in enumerate(endpoints):
                endpoint.send(attitude(boot_ms, *att[i], *rates[i], into=cache[i]), time_us)
        if "battery" in due:
            used = state.battery_energy_used_j.tolist()
            volts = state.battery_voltage_v.tolist()
            current = state.battery_current_a.tolist()
            remaining = state.battery_remaining_frac.tolist()
            charge = state.battery_charge_used_c.tolist()
            for i, endpoint in enumerate(endpoints):
                msg = battery_status(used[i], volts[i], current[i], remaining[i], charge_consumed_c=charge[i])
                endpoint.send(msg, time_us)
        if "position_target" in due:
            pos = state.target_pos_ned_m.tolist()
            vel = state.target_vel_ned_mps.tolist()
            acc = state.target_acc_ned_mps2.tolist()
            cache = self._reused(
                "position_target", lambda: position_target_local_ned(0, (0, 0, 0), (0, 0, 0), (0, 0, 0))
            )
            for i, endpoint in enumerate(endpoints):
                endpoint.send(position_target_local_ned(boot_ms, pos[i], vel[i], acc[i], into=cache[i]), time_us)

    def send_named_values(self, time_us: int, values: dict[str, NDArray]) -> None:
        """NAMED_VALUE_FLOAT per vehicle for each name (at most 10 characters) -> (N,) values."""
        boot_ms = (time_us - self.boot_time_us) // 1000
        for name, array in values.items():
            rows = np.asarray(array, dtype=np.float64).tolist()
            for i, endpoint in enumerate(self.endpoints):
                endpoint.send(named_value_float(boot_ms, name, rows[i]), time_us)


class BatchTelemetryEncoder:
    """TelemetryEncoder's streams for N vehicles on the compiled codec's speakers: one batch per stream.

    Each due stream goes out on every link in one call, in the order of STREAMS, so every link carries the frames
    TelemetryEncoder would send on it, in the same order, with the same sequence numbers.
    """

    def __init__(self, bank: MemoryEndpoints, home: GeoHome, boot_time_us: int) -> None:
        self.bank = bank
        self.home = home
        self.boot_time_us = boot_time_us
        self._heartbeats = batch_messages.heartbeats(heartbeat_vehicle(), bank.num_links)

    def send(self, time_us: int, due: set[str], state: VehicleState) -> None:
        """Encode and send the streams in due, at time_us (Unix microseconds)."""
        unknown = due - set(STREAMS)
        if unknown:
            raise ValueError(f"unknown telemetry streams {sorted(unknown)}; known: {STREAMS}")
        boot_ms = (time_us - self.boot_time_us) // 1000
        bank = self.bank
        if "heartbeat" in due:
            bank.send(batch_messages.HEARTBEAT, self._heartbeats)
        if "local_position" in due:
            bank.send(
                batch_messages.LOCAL_POSITION,
                batch_messages.local_positions(boot_ms, state.pos_ned_m, state.vel_ned_mps),
            )
        if "global_position" in due:
            pos = state.pos_ned_m
            lat, lon, alt = ned_to_geodetic(pos, self.home)
            yaw = state.attitude_rad[:, 2] if state.attitude_rad is not None else np.zeros(len(pos))
            records = batch_messages.global_positions(boot_ms, lat, lon, alt, -pos[:, 2], state.vel_ned_mps, yaw)
            bank.send(batch_messages.GLOBAL_POSITION, records)
        if "attitude" in due:
            bank.send(
                batch_messages.ATTITUDE,
                batch_messages.attitudes(boot_ms, state.attitude_rad, state.body_rates_radps),
            )
        if "battery" in due:
            records = batch_messages.batteries(
                state.battery_energy_used_j,
                state.battery_voltage_v,
                state.battery_current_a,
                state.battery_remaining_frac,
                state.battery_charge_used_c,
            )
            bank.send(batch_messages.BATTERY, records)
        if "position_target" in due:
            records = batch_messages.position_targets(
                boot_ms, state.target_pos_ned_m, state.target_vel_ned_mps, state.target_acc_ned_mps2
            )
            bank.send(batch_messages.POSITION_TARGET, records)

    def send_named_values(self, time_us: int, values: dict[str, NDArray]) -> None:
        """NAMED_VALUE_FLOAT per vehicle for each name (at most 10 characters) -> (N,) values."""
        boot_ms = (time_us - self.boot_time_us) // 1000
        for name, array in values.items():
            records = batch_messages.named_values(boot_ms, name, np.asarray(array, dtype=np.float64))
            self.bank.send(batch_messages.NAMED_VALUE_FLOAT, records)
