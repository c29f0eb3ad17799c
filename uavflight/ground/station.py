"""The ground side of the fleet's links: setpoints out, telemetry in, position fixes into the filter.

One MAVLink 2 endpoint per UAV link, all as system 255 (the ground station) with distinct signing link
ids; with the compiled codec (``uavflight.mavlink.codec``) one ``MemoryEndpoints`` speaks for all of them, the
same frames packed and parsed for every link in one call. It sends its own HEARTBEAT (MAV_TYPE_GCS) at the
vehicles' heartbeat rate. Setpoints are SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED with position,
velocity and acceleration used (``TYPE_MASK_POS_VEL_ACC``). Received LOCAL_POSITION_NED frames are the position
fixes the Kalman filter (``uavflight.ground.estimator``) fuses; the rest of the telemetry is counted.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from uavflight.ground.downlink import take_fixes
from uavflight.ground.estimator import PositionEstimator
from uavflight.mavlink import batch_messages
from uavflight.mavlink.batch import MemoryEndpoints
from uavflight.mavlink.codec import MavlinkCodec, uses_compiled
from uavflight.mavlink.endpoint import LinkStats, MavEndpoint
from uavflight.mavlink.links import Link
from uavflight.mavlink.messages import (
    GROUND_COMPID,
    GROUND_SYSID,
    heartbeat_ground,
    local_position_ned,
    setpoint_local_ned,
)
from uavflight.mavlink.signing import SigningConfig
from uavflight.mavlink.tlog import TlogWriter


@dataclass
class GroundCounts:
    """Per-UAV counts of what the ground side received (N,) int."""

    fixes: NDArray[np.int64]
    other_telemetry: NDArray[np.int64]
    foreign: NDArray[np.int64]  # frames from a system other than the link's UAV


class GroundStation:
    """N ground endpoints, the setpoint encoder and the telemetry decoder feeding one PositionEstimator."""

    def __init__(
        self,
        links: list[Link],
        sysids: list[int],
        estimator: PositionEstimator,
        *,
        boot_time_us: int,
        signing: SigningConfig | None = None,
        recorder: TlogWriter | None = None,
        codec: MavlinkCodec = MavlinkCodec.PYMAVLINK,
    ) -> None:
        n = len(links)
        self.num_vehicles = n
        self.sysids = list(sysids)
        self.estimator = estimator
        self.boot_time_us = boot_time_us
        # the counts' arrays are the rows of one (3, n) array, which the compiled downlink (downlink.py) adds to
        self._count_rows = np.zeros((3, n), dtype=np.int64)
        self.counts = GroundCounts(*self._count_rows)
        self._heartbeat = heartbeat_ground()
        self._fix = np.zeros((n, 3))
        self._fix_mask = np.zeros(n, dtype=bool)
        self.last_fix_time_ms = np.full(n, -1, dtype=np.int64)
        #: the compiled codec's speakers, or None: one pymavlink endpoint per link (``endpoints``)
        self.bank: MemoryEndpoints | None = None
        self.endpoints: list[MavEndpoint] = []
        if uses_compiled(codec, signed=signing is not None, recorded=recorder is not None):
            self.bank = MemoryEndpoints(links, [GROUND_SYSID] * n, [GROUND_COMPID] * n)
            self._targets = np.array(self.sysids, dtype=np.int64)
            self._heartbeats = batch_messages.heartbeats(self._heartbeat, n)
            return
        self.endpoints = [
            MavEndpoint(
                link,
                GROUND_SYSID,
                GROUND_COMPID,
                signing=None if signing is None else dataclasses.replace(signing, link_id=i % 256),
                recorder=recorder,
            )
            for i, link in enumerate(links)
        ]
        self._setpoints = [
            setpoint_local_ned(sysid, 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) for sysid in sysids
        ]
        self._local_type = type(local_position_ned(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))

    def send_heartbeat(self, time_us: int) -> None:
        """The ground station's HEARTBEAT (MAV_TYPE_GCS) on every link, as MAVProxy and QGC send it at 1 Hz."""
        if self.bank is not None:
            self.bank.send(batch_messages.HEARTBEAT, self._heartbeats)
            return
        for endpoint in self.endpoints:
            endpoint.send(self._heartbeat, time_us)

    def send_setpoints(self, time_us: int, pos_ned_m: NDArray, vel_ned_mps: NDArray, acc_ned_mps2: NDArray) -> None:
        """One setpoint to each UAV: rows of (N, 3) NED arrays, at time_us (Unix microseconds)."""
        boot_ms = (time_us - self.boot_time_us) // 1000
        if self.bank is not None:
            records = batch_messages.setpoints(self._targets, boot_ms, pos_ned_m, vel_ned_mps, acc_ned_mps2)
            self.bank.send(batch_messages.SETPOINT, records)
            return
        pos, vel, acc = pos_ned_m.tolist(), vel_ned_mps.tolist(), acc_ned_mps2.tolist()
        for i, endpoint in enumerate(self.endpoints):
            msg = setpoint_local_ned(self.sysids[i], boot_ms, pos[i], vel[i], acc[i], into=self._setpoints[i])
            endpoint.send(msg, time_us)

    def receive(self, time_us: int) -> NDArray[np.bool_]:
        """Parse every link; fuse the newest LOCAL_POSITION_NED fix of each UAV at its own time.

        Returns the mask of UAVs that delivered a fix.
        """
        mask = self._fix_mask
        mask[:] = False
        if self.bank is not None:
            self._receive_batch()
        else:
            self._receive_each(time_us)
        if mask.any():
            # Fixes of one poll were all sent at one telemetry tick; the filter takes them at that time.
            fix_time_s = float(self.last_fix_time_ms[mask].max()) / 1000.0
            self.estimator.update(fix_time_s, mask.copy(), self._fix)
        return mask.copy()

    def _receive_each(self, time_us: int) -> None:
        mask = self._fix_mask
        local_type = self._local_type
        fix_time_ms = self.last_fix_time_ms
        for i, endpoint in enumerate(self.endpoints):
            sysid = self.sysids[i]
            for msg in endpoint.poll(time_us):
                if msg.get_srcSystem() != sysid:
                    self.counts.foreign[i] += 1
                elif type(msg) is local_type:
                    self._fix[i] = (msg.x, msg.y, msg.z)
                    fix_time_ms[i] = msg.time_boot_ms
                    mask[i] = True
                    self.counts.fixes[i] += 1
                else:
                    self.counts.other_telemetry[i] += 1

    def _receive_batch(self) -> None:
        """What _receive_each does, for every link at once from the compiled codec's frames."""
        frames = self.bank.poll()
        if len(frames):
            take_fixes(frames, self._targets, self._count_rows, self._fix, self.last_fix_time_ms, self._fix_mask)

    def link_stats(self) -> list[LinkStats]:
        """Each link's counters (``MavEndpoint.stats``)."""
        if self.bank is not None:
            return self.bank.link_stats()
        return [endpoint.stats for endpoint in self.endpoints]
