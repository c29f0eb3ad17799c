"""The ground station's downlink rule over the compiled codec's frames: the position fixes, and the counts.

``GroundStation.receive`` reads each message pymavlink gives it: a frame from a system other than the link's UAV
is foreign, a LOCAL_POSITION_NED from it is a fix (the latest of a poll is the one the filter takes), anything
else from it is other telemetry. ``take_fixes`` applies the same rule to a whole ``FrameBatch`` in one kernel.
"""

from __future__ import annotations

import time

import numba
import numpy as np
from numpy.typing import NDArray

from uavflight.mavlink.batch import FrameBatch, MemoryEndpoints
from uavflight.mavlink.batch_messages import LOCAL_POSITION, local_positions
from uavflight.mavlink.fastcodec import LINK, MSGID, SRC_SYSTEM, columns_kernel
from uavflight.mavlink.links import MemoryPipe

# The fields read, in the kernel's order.
_SPEC = LOCAL_POSITION.spec_of("time_boot_ms", "x", "y", "z")


@numba.njit(cache=True, nogil=True)
def _take(
    data: NDArray[np.uint8],
    good: NDArray[np.int64],
    spec: NDArray[np.int64],
    fix_id: int,
    sysids: NDArray[np.int64],
    counts: NDArray[np.int64],
    fix: NDArray[np.float64],
    fix_time_ms: NDArray[np.int64],
    got: NDArray[np.bool_],
) -> None:
    _, values = columns_kernel(data, good, fix_id, spec)  # the fixes' fields, in arrival order
    k = 0
    for g in range(good.shape[0]):
        lk = good[g, LINK]
        is_fix = good[g, MSGID] == fix_id
        if is_fix:
            k += 1
        if good[g, SRC_SYSTEM] != sysids[lk]:
            counts[2, lk] += 1
        elif is_fix:
            counts[0, lk] += 1
            v = values[k - 1]
            fix_time_ms[lk] = np.int64(v[0])
            for j in range(3):  # a later fix of the same UAV overwrites: the latest is taken
                fix[lk, j] = v[1 + j]
            got[lk] = True
        else:
            counts[1, lk] += 1


def take_fixes(
    frames: FrameBatch,
    sysids: NDArray[np.int64],
    counts: NDArray[np.int64],
    fix_ned_m: NDArray[np.float64],
    fix_time_ms: NDArray[np.int64],
    got: NDArray[np.bool_],
) -> None:
    """Apply the downlink rule to ``frames`` (link i: the UAV of sysids[i]): counts (3, n) += fixes, other
    telemetry, foreign frames; each UAV's latest fix goes into its row of fix_ned_m (n, 3) and fix_time_ms (n,)
    (time_boot_ms), and got (n,) is set for it."""
    _take(
        frames.parsed.data, frames.parsed.good, _SPEC, LOCAL_POSITION.msgid, sysids, counts, fix_ned_m, fix_time_ms,
        got,
    )  # fmt: skip


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernel, on one fix through a MemoryPipe; the seconds it took."""
    t0 = time.perf_counter()
    pipe = MemoryPipe()
    vehicle = MemoryEndpoints([pipe.vehicle], [1], [1])
    ground = MemoryEndpoints([pipe.ground], [255], [190])
    vehicle.send(LOCAL_POSITION, local_positions(0, np.zeros((1, 3)), np.zeros((1, 3))))
    fix, fix_time = np.zeros((1, 3)), np.zeros(1, np.int64)
    take_fixes(ground.poll(), np.ones(1, np.int64), np.zeros((3, 1), np.int64), fix, fix_time, np.zeros(1, bool))
    return time.perf_counter() - t0
