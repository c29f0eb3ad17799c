"""The vehicles' uplink rule over the compiled codec's frames: which setpoints each autopilot takes, and the counts.

``SimulatedMultirotors.receive`` reads each message pymavlink gives it and keeps, per vehicle, the latest
SET_POSITION_TARGET_LOCAL_NED addressed to it (target_system its sysid) in MAV_FRAME_LOCAL_NED with the
position + velocity + acceleration type mask; it counts a setpoint for another sysid as foreign, another frame or
mask or any other message as unsupported, and a HEARTBEAT apart. ``take_setpoints`` applies the same rule to a
whole ``FrameBatch`` in one kernel.
"""

from __future__ import annotations

import time

import numba
import numpy as np
from numpy.typing import NDArray

from uavflight.mavlink.batch import FrameBatch, MemoryEndpoints
from uavflight.mavlink.batch_messages import HEARTBEAT, SETPOINT, setpoints
from uavflight.mavlink.fastcodec import LINK, MSGID, columns_kernel
from uavflight.mavlink.links import MemoryPipe
from uavflight.mavlink.messages import MAV_FRAME_LOCAL_NED, TYPE_MASK_POS_VEL_ACC

# The fields read, in the kernel's order: the address, frame and mask, then position, velocity, acceleration.
_SPEC = SETPOINT.spec_of(
    "target_system", "coordinate_frame", "type_mask", "x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz"
)


@numba.njit(cache=True, nogil=True)
def _take(
    data: NDArray[np.uint8],
    good: NDArray[np.int64],
    spec: NDArray[np.int64],
    setpoint_id: int,
    heartbeat_id: int,
    frame: int,
    type_mask: int,
    sysids: NDArray[np.int64],
    counts: NDArray[np.int64],
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    acc: NDArray[np.float64],
    taken: NDArray[np.bool_],
) -> None:
    _, values = columns_kernel(data, good, setpoint_id, spec)  # the setpoints' fields, in arrival order
    k = 0
    for g in range(good.shape[0]):
        lk = good[g, LINK]
        mid = good[g, MSGID]
        if mid != setpoint_id:
            counts[3 if mid == heartbeat_id else 2, lk] += 1
            continue
        v = values[k]
        k += 1
        if v[0] != sysids[lk]:
            counts[1, lk] += 1
        elif v[1] != frame or v[2] != type_mask:
            counts[2, lk] += 1
        else:
            counts[0, lk] += 1
            for j in range(3):  # a later setpoint of the same vehicle overwrites: the latest is taken
                pos[lk, j] = v[3 + j]
                vel[lk, j] = v[6 + j]
                acc[lk, j] = v[9 + j]
            taken[lk] = True


def take_setpoints(
    frames: FrameBatch,
    sysids: NDArray[np.int64],
    counts: NDArray[np.int64],
    pos_ned_m: NDArray[np.float64],
    vel_ned_mps: NDArray[np.float64],
    acc_ned_mps2: NDArray[np.float64],
    taken: NDArray[np.bool_],
) -> None:
    """Apply the uplink rule to ``frames`` (link i: the vehicle of sysids[i]): counts (4, n) += setpoints taken,
    foreign, unsupported, heartbeats; each taking vehicle's row of the (n, 3) NED arrays gets its latest setpoint,
    and taken (n,) is set for it."""
    _take(
        frames.parsed.data, frames.parsed.good, _SPEC, SETPOINT.msgid, HEARTBEAT.msgid, MAV_FRAME_LOCAL_NED,
        TYPE_MASK_POS_VEL_ACC, sysids, counts, pos_ned_m, vel_ned_mps, acc_ned_mps2, taken,
    )  # fmt: skip


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernel, on one setpoint through a MemoryPipe; the seconds it took."""
    t0 = time.perf_counter()
    pipe = MemoryPipe()
    ground = MemoryEndpoints([pipe.ground], [255], [190])
    vehicle = MemoryEndpoints([pipe.vehicle], [1], [1])
    zeros = np.zeros((1, 3))
    ground.send(SETPOINT, setpoints(np.ones(1, np.int64), 0, zeros, zeros, zeros))
    rows = [np.zeros((1, 3)) for _ in range(3)]
    take_setpoints(vehicle.poll(), np.ones(1, np.int64), np.zeros((4, 1), np.int64), *rows, np.zeros(1, bool))
    return time.perf_counter() - t0
