"""Rebuilding each UAV's reference and flown trajectory from a tlog.

The reference of UAV s is the SET_POSITION_TARGET_LOCAL_NED frames addressed to it (target_system = s),
at the tlog time each was sent: position, and velocity and acceleration where the frame's type mask says
they are used. The flown trajectory of UAV s is the LOCAL_POSITION_NED frames it sent (srcSystem = s):
its navigation solution, noisy GNSS-like fixes. Times are the tlog's record timestamps (Unix
microseconds); sysids come from the frames. Every frame is also counted, per message type and per
system, whichever direction it went.

A tlog holding a setpoint in a frame other than MAV_FRAME_LOCAL_NED, or two frames of one UAV's track
at the same instant, cannot be validated; ``read_tracks`` refuses it with a ValueError that says which.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from uavflight.mavlink.messages import IGNORE_ACC, IGNORE_VEL, MAV_FRAME_LOCAL_NED
from uavflight.mavlink.signing import SigningConfig
from uavflight.mavlink.tlog import read_tlog

_SETPOINT = "SET_POSITION_TARGET_LOCAL_NED"
_FIX = "LOCAL_POSITION_NED"


@dataclass(frozen=True)
class SetpointTrack:
    """The setpoints one UAV was sent, in time order. times_us (T,) int64 Unix microseconds; pos_ned_m,
    vel_ned_mps, acc_ned_mps2 (T, 3) as sent (float32 on the wire); type_mask (T,) int64."""

    sysid: int
    times_us: NDArray[np.int64]
    pos_ned_m: NDArray[np.float64]
    vel_ned_mps: NDArray[np.float64]
    acc_ned_mps2: NDArray[np.float64]
    type_mask: NDArray[np.int64]

    @property
    def velocity_used(self) -> bool:
        """Whether every setpoint carries a velocity that the vehicle uses (its mask does not ignore it)."""
        return bool(np.all(self.type_mask & IGNORE_VEL == 0))

    @property
    def acceleration_used(self) -> bool:
        return bool(np.all(self.type_mask & IGNORE_ACC == 0))


@dataclass(frozen=True)
class FixTrack:
    """The LOCAL_POSITION_NED fixes one UAV sent, in time order: times_us (T,) int64, pos_ned_m (T, 3)."""

    sysid: int
    times_us: NDArray[np.int64]
    pos_ned_m: NDArray[np.float64]


@dataclass(frozen=True)
class TlogTracks:
    """What a tlog says about the fleet. start_time_us: the first record's time (0 s of every report)."""

    path: Path
    records: int
    start_time_us: int
    end_time_us: int
    messages: dict[str, int]
    messages_by_system: dict[int, dict[str, int]]
    setpoints: dict[int, SetpointTrack] = field(default_factory=dict)
    fixes: dict[int, FixTrack] = field(default_factory=dict)

    @property
    def sysids(self) -> list[int]:
        """The UAVs of the log: every system that was sent setpoints or sent fixes, in increasing order."""
        return sorted(set(self.setpoints) | set(self.fixes))

    def seconds(self, times_us: NDArray[np.int64]) -> NDArray[np.float64]:
        """Unix microseconds -> seconds since the log's first record."""
        return (np.asarray(times_us, dtype=np.int64) - self.start_time_us) / 1e6


def read_tracks(path: str | Path, *, signing: SigningConfig | None = None) -> TlogTracks:
    """Read a tlog with pymavlink (``uavflight.mavlink.tlog.read_tlog``) and rebuild every UAV's tracks.

    ValueError when the file is not a tlog, is truncated or corrupt (read_tlog's message), fails the
    signature check with ``signing``, or holds setpoints that cannot be validated (module docstring).
    OSError when it cannot be opened.
    """
    path = Path(path)
    records = read_tlog(path, signing=signing)
    messages: Counter[str] = Counter()
    by_system: dict[int, Counter[str]] = {}
    sp_rows: list[tuple] = []
    sp_times: list[int] = []
    fix_rows: list[tuple] = []
    fix_times: list[int] = []
    for time_us, msg in records:
        kind = msg.get_type()
        messages[kind] += 1
        src = msg.get_srcSystem()
        by_system.setdefault(src, Counter())[kind] += 1
        if kind == _SETPOINT:
            if msg.coordinate_frame != MAV_FRAME_LOCAL_NED:
                raise ValueError(
                    f"{path}: a {_SETPOINT} to system {msg.target_system} at tlog time {time_us} us is in "
                    f"frame {msg.coordinate_frame}: only MAV_FRAME_LOCAL_NED ({MAV_FRAME_LOCAL_NED}) is validated"
                )
            sp_times.append(time_us)
            sp_rows.append(
                (
                    msg.target_system,
                    msg.type_mask,
                    msg.x,
                    msg.y,
                    msg.z,
                    msg.vx,
                    msg.vy,
                    msg.vz,
                    msg.afx,
                    msg.afy,
                    msg.afz,
                )
            )
        elif kind == _FIX:
            fix_times.append(time_us)
            fix_rows.append((src, msg.x, msg.y, msg.z))
    start = records[0][0] if records else 0
    end = records[-1][0] if records else 0
    setpoints = _setpoint_tracks(path, np.array(sp_times, dtype=np.int64), np.array(sp_rows, dtype=np.float64))
    fixes = _fix_tracks(path, np.array(fix_times, dtype=np.int64), np.array(fix_rows, dtype=np.float64))
    return TlogTracks(
        path=path,
        records=len(records),
        start_time_us=start,
        end_time_us=end,
        messages=dict(sorted(messages.items())),
        messages_by_system={s: dict(sorted(c.items())) for s, c in sorted(by_system.items())},
        setpoints=setpoints,
        fixes=fixes,
    )


def _groups(ids: NDArray) -> list[tuple[int, NDArray[np.intp]]]:
    """(id, row indices in their original order) for every distinct id, ids in increasing order."""
    if ids.size == 0:
        return []
    order = np.argsort(ids, kind="stable")
    values, starts = np.unique(ids[order], return_index=True)
    return [(int(v), rows) for v, rows in zip(values, np.split(order, starts[1:]), strict=True)]


def _require_increasing(path: Path, what: str, sysid: int, times_us: NDArray[np.int64]) -> None:
    same = np.flatnonzero(np.diff(times_us) <= 0)
    if same.size:
        raise ValueError(
            f"{path}: two {what} of system {sysid} at tlog time {times_us[same[0] + 1]} us: a trajectory "
            "needs one sample per instant, so this log cannot be validated"
        )


def _setpoint_tracks(path: Path, times: NDArray[np.int64], rows: NDArray) -> dict[int, SetpointTrack]:
    tracks = {}
    for sysid, idx in _groups(rows[:, 0].astype(np.int64) if rows.size else np.empty(0, dtype=np.int64)):
        t = times[idx]
        _require_increasing(path, _SETPOINT, sysid, t)
        r = rows[idx]
        tracks[sysid] = SetpointTrack(sysid, t, r[:, 2:5], r[:, 5:8], r[:, 8:11], r[:, 1].astype(np.int64))
    return tracks


def _fix_tracks(path: Path, times: NDArray[np.int64], rows: NDArray) -> dict[int, FixTrack]:
    tracks = {}
    for sysid, idx in _groups(rows[:, 0].astype(np.int64) if rows.size else np.empty(0, dtype=np.int64)):
        t = times[idx]
        _require_increasing(path, _FIX, sysid, t)
        tracks[sysid] = FixTrack(sysid, t, rows[idx, 1:4])
    return tracks
