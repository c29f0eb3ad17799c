"""The separation guard's arithmetic compiled: its pruning, tracks, pair distances and back-off search.

``SeparationGuard`` (separation.py) runs here with ``SeparationKernel.NUMBA`` (the default); with
``SeparationKernel.NUMPY`` it runs separation.py's array code, which stays the reference
(tests/test_separation_kernel.py holds the two together over whole episodes in both flight modes). The rule,
the batches and every number a decision reads are the reference's:

* IDEAL (``deconflict_ideal``): one call per slot does everything, the paper's kinematics with the fence
  included, so a slot without a close pair costs a few microseconds;
* RUCKIG: the predictions need ruckig, which only Python can call, so separation.py's driver plans each
  predicted slot with ``JerkLimitedPlanner.plan_states`` (the planner's own numbers) and hands the plans to
  one call here per planned slot (``stops_step``), which writes the tracks, prunes and gathers the next
  braking commands, fenced as ``uavflight.guidance.fence.fence_command`` fences them (bit for bit).

Every operation is the reference's, in its order, so the tracks, the bounds and the pair distances are its
numbers bit for bit, with one exception: the least distance on an IDEAL arc needs the real roots of a cubic,
which the reference takes as eigenvalues of its companion matrix (LAPACK) and this module by bracketing
each root between the critical points of the cubic and refining it by safeguarded Newton steps. Either
lands on the root to rounding, where the distance is stationary, so the two minima agree to ~1e-15 m; a
decision could differ only for a pair whose distance lies within that of a threshold (the tests find none
over whole episodes).

Why: the reference is a few hundred small numpy operations a slot, and in RUCKIG mode a planner reset and
plan with their checks per predicted slot; at B = 8 worlds that cost about as much as flying the slot
(docs/performance.md). Compiled once per machine and cached (``cache=True``, as uavflight.vehicle.kernel);
``warm_up`` compiles everything and says how long it took (rl.bench's ``compile_s``). To keep that short the
functions take one signature each (the motion's kind is a number of the parameter vector, never a literal)
and copy arrays by explicit loops (numba's generic slice assignment alone compiles for seconds).

Layout. A track is rows of D numbers: IDEAL one arc (q0, v0, a) per slot (D = 6), RUCKIG the reference's
positions at the setpoint instants and the slot's end (D = 2, S + 1 rows a slot). ``store[l, k, :length[w]]``
is UAV k's track at back-off level l from world w's last prediction: its slot (``slot_rows`` rows), the UAV at
rest where the slot ends (one row), then one block (``block_rows`` rows) per predicted stop slot, a UAV no
longer predicted standing where it is. Rows past ``length[w]`` are stale: the reference pads a track by
repeating its last row, which changes no least distance. A state is a row (pos, vel, acc) of 6 numbers.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
from numpy.typing import NDArray

# What a UAV's motion is: the paper's kinematics (arcs) or the RUCKIG reference (points).
KIND_IDEAL = 0
KIND_REFERENCE = 1

# Where each number sits in the guard's parameter vector (``parameter_vector``).
C_SLOT = 0  # delta (s)
C_SLOT_CUBED = 1  # delta ** 3 as Python computes it (the reference's cubic test)
C_V_MAX = 2
C_A_MAX = 3
C_J_MAX = 4
C_REGION = 5
C_FENCE = 6  # 1.0: the fence acts (FenceMode.REGION), 0.0: it does not
C_THRESHOLD = 7  # d_min + margin
C_REST_V = 8  # REST_REL_TOL * v_max
C_REST_A = 9  # REST_REL_TOL * a_max
C_FENCE_BRAKE = 10  # the fence's a_brake = brake_accel_frac * a_max
C_FENCE_MARGIN = 11
C_KIND = 12  # KIND_IDEAL or KIND_REFERENCE
C_SLOT_ROWS = 13  # rows of a track's slot: IDEAL 1, RUCKIG S + 1
C_BLOCK_ROWS = 14  # rows of a predicted stop slot: the same
C_COUNT = 15

# What deconflict_ideal reports.
OK = 0
NEED_ROWS = 1  # the store has too few rows for the prediction: grow it and call again
STILL_MOVING = 2  # info[0]: how many motions had not come to rest within max_slots predicted slots
BEYOND_BOUND = 3  # info: travel, bound, v (2), a (2) of the stop that travelled beyond its bound
NO_BACKOFF = 4  # a pair fell short and no back-off raised a level

# settle_step's answers.
SETTLED = 0
PREDICT = 1  # predict the worlds flagged in `batch` (their UAVs in low pairs are now levelled)
RAISED = 2


def parameter_vector(
    kind: int,
    slot_rows: int,
    slot_s: float,
    speed_max_mps: float,
    accel_max_mps2: float,
    jerk_max_mps3: float,
    region_m: float,
    fence_on: bool,
    threshold_m: float,
    rest_rel_tol: float,
    fence_brake_accel_frac: float,
    fence_margin_m: float,
) -> NDArray[np.float64]:
    """The kernels' parameters, each computed as the reference computes it."""
    cfg = np.zeros(C_COUNT)
    cfg[C_SLOT], cfg[C_SLOT_CUBED] = slot_s, slot_s**3
    cfg[C_V_MAX], cfg[C_A_MAX], cfg[C_J_MAX], cfg[C_REGION] = speed_max_mps, accel_max_mps2, jerk_max_mps3, region_m
    cfg[C_FENCE] = 1.0 if fence_on else 0.0
    cfg[C_THRESHOLD] = threshold_m
    cfg[C_REST_V], cfg[C_REST_A] = rest_rel_tol * speed_max_mps, rest_rel_tol * accel_max_mps2
    cfg[C_FENCE_BRAKE], cfg[C_FENCE_MARGIN] = fence_brake_accel_frac * accel_max_mps2, fence_margin_m
    cfg[C_KIND] = kind
    cfg[C_SLOT_ROWS] = cfg[C_BLOCK_ROWS] = slot_rows
    return cfg


#: The functions only this module's compiled code calls: no Python wrapper to compile (seconds in all).
_inner = numba.njit(cache=True, nogil=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)


# ---------------------------------------------------------------------------------------------------
# Scalars, as numpy computes them
# ---------------------------------------------------------------------------------------------------


@_inner
def _mx(a: float, b: float) -> float:
    """np.maximum's choice (b where equal, so np.maximum(-0.0, 0.0) is 0.0)."""
    return a if a > b else b


@_inner
def _mn(a: float, b: float) -> float:
    """np.minimum's choice."""
    return a if a < b else b


@_inner
def _hyp(x: float, y: float) -> float:
    """separation._norm and np.linalg.norm of a 2-vector: sqrt(x^2 + y^2), no rescaling."""
    return math.sqrt(x * x + y * y)


@_inner
def _ideal(cfg: NDArray) -> bool:
    return cfg[C_KIND] == KIND_IDEAL


@_inner
def _braking(vx: float, vy: float, cfg: NDArray) -> tuple[float, float]:
    """separation.braking_command of one UAV."""
    a_max = cfg[C_A_MAX]
    cx, cy = -vx / cfg[C_SLOT], -vy / cfg[C_SLOT]
    norm = _hyp(cx, cy)
    if norm > a_max:
        scale = a_max / _mx(norm, 1e-300)
        return cx * scale, cy * scale
    return cx, cy


@_inner
def _backed_off(ax: float, ay: float, bx: float, by: float, level: int, steps: int) -> tuple[float, float]:
    """separation.backed_off of one command a at level l, b its braking command."""
    if level <= 0:
        return ax, ay
    keep = 1.0 - float(level) / float(steps)
    return bx + keep * (ax - bx), by + keep * (ay - by)


@_inner
def _at_rest(state: NDArray, cfg: NDArray) -> bool:
    """separation.at_rest of one state."""
    return _hyp(state[2], state[3]) <= cfg[C_REST_V] and _hyp(state[4], state[5]) <= cfg[C_REST_A]


@_inner
def _bound(state: NDArray, cfg: NDArray) -> float:
    """tail_travel_bound_m of one state: IdealMotion's or ReferenceMotion's."""
    d, a_max, vx, vy = cfg[C_SLOT], cfg[C_A_MAX], state[2], state[3]
    if _ideal(cfg):
        u = _hyp(vx, vy)
        return u * d + u * u / (2.0 * a_max)
    j_max, ax, ay = cfg[C_J_MAX], state[4], state[5]
    a_norm = _hyp(ax, ay)
    sx = vx + ax * a_norm / (2.0 * j_max)
    sy = vy + ay * a_norm / (2.0 * j_max)
    w = _mx(_hyp(vx, vy), _hyp(sx, sy))
    swing = (a_norm + a_max) / j_max
    return w * swing + w * w / a_max + w * d


@_inner
def _ideal_slot(state: NDArray, cx: float, cy: float, cfg: NDArray, arc: NDArray, end: NDArray) -> None:
    """IdealMotion.first_slot of one UAV from state (6,) under the command: its arc into arc (6,), the state
    it ends in into end (6,) (the paper's acceleration is the slot's command: none after it)."""
    d, v_max, region = cfg[C_SLOT], cfg[C_V_MAX], cfg[C_REGION]
    qx, qy, vx, vy = state[0], state[1], state[2], state[3]
    q1x = qx + vx * d + 0.5 * cx * d * d
    q1y = qy + vy * d + 0.5 * cy * d * d
    v1x, v1y = vx + cx * d, vy + cy * d
    speed = _hyp(v1x, v1y)
    if speed > v_max:
        scale = v_max / _mx(speed, 1e-300)
        v1x, v1y = v1x * scale, v1y * scale
    if cfg[C_FENCE] != 0.0:  # fence.fence_ideal: stop the outward velocity at a wall touched, and clip
        if (q1x <= 0.0 and v1x < 0.0) or (q1x >= region and v1x > 0.0):
            v1x = 0.0
        if (q1y <= 0.0 and v1y < 0.0) or (q1y >= region and v1y > 0.0):
            v1y = 0.0
        q1x, q1y = _mn(_mx(q1x, 0.0), region), _mn(_mx(q1y, 0.0), region)
    arc[0], arc[1], arc[2], arc[3] = qx, qy, vx, vy
    arc[4] = 2.0 * (q1x - qx - vx * d) / (d * d)
    arc[5] = 2.0 * (q1y - qy - vy * d) / (d * d)
    end[0], end[1], end[2], end[3], end[4], end[5] = q1x, q1y, v1x, v1y, 0.0, 0.0


@numba.njit(cache=True, nogil=True)
def fence_commands(
    pos: NDArray[np.float64], vel: NDArray[np.float64], acc: NDArray[np.float64], cmd: NDArray[np.float64],
    cfg: NDArray[np.float64], out: NDArray[np.float64],
) -> None:  # fmt: skip
    """uavflight.guidance.fence.fence_command's command, bit for bit: rows (m, 2) -> out (m, 2)."""
    for k in range(pos.shape[0]):
        _fence_one(pos[k, 0], pos[k, 1], vel[k, 0], vel[k, 1], acc[k, 0], acc[k, 1], cmd[k, 0], cmd[k, 1], cfg, out[k])


@_inner
def _fence_axis(p: float, v: float, a: float, c: float, cfg: NDArray) -> float:
    """fence_command's fenced target velocity along one axis."""
    j_max, a_brake, margin = cfg[C_J_MAX], cfg[C_FENCE_BRAKE], cfg[C_FENCE_MARGIN]
    target = v + c * cfg[C_SLOT]
    up_t = _mx(a, 0.0) / j_max
    down_t = _mx(-a, 0.0) / j_max
    carry_up = _mx(v, 0.0) * up_t + 0.5 * _mx(a, 0.0) * up_t * up_t
    carry_down = _mx(-v, 0.0) * down_t + 0.5 * _mx(-a, 0.0) * down_t * down_t
    room_high = _mx(cfg[C_REGION] - margin - p - carry_up, 0.0)
    room_low = _mx(p - margin - carry_down, 0.0)
    allowed_high = math.sqrt(2.0 * a_brake * room_high)
    allowed_low = -math.sqrt(2.0 * a_brake * room_low)
    return _mn(_mx(target, allowed_low), allowed_high)


@_inner
def _fence_one(
    px: float, py: float, vx: float, vy: float, ax: float, ay: float, cx: float, cy: float, cfg: NDArray, out: NDArray
) -> None:
    """fence_command of one UAV into out (2,)."""
    d = cfg[C_SLOT]
    tx, ty = _fence_axis(px, vx, ax, cx, cfg), _fence_axis(py, vy, ay, cy, cfg)
    if tx != vx + cx * d or ty != vy + cy * d:
        ox, oy = (tx - vx) / d, (ty - vy) / d
        scale = _mn(1.0, cfg[C_A_MAX] / _mx(_hyp(ox, oy), 1e-300))
        out[0], out[1] = ox * scale, oy * scale
    else:
        out[0], out[1] = cx, cy


# ---------------------------------------------------------------------------------------------------
# Least distances
# ---------------------------------------------------------------------------------------------------


@_inner
def _cubic(a3: float, a2: float, a1: float, a0: float, t: float) -> float:
    return ((a3 * t + a2) * t + a1) * t + a0


@_inner
def _root_between(a3: float, a2: float, a1: float, a0: float, lo: float, hi: float, g_lo: float) -> float:
    """The root of the cubic in (lo, hi), where it changes sign once (g_lo its value at lo): Newton steps,
    bisection where a step would leave the bracket, to the last bit."""
    x = 0.5 * (lo + hi)
    for _ in range(200):
        g = _cubic(a3, a2, a1, a0, x)
        if g == 0.0:
            return x
        if (g < 0.0) == (g_lo < 0.0):
            lo, g_lo = x, g
        else:
            hi = x
        slope = (3.0 * a3 * x + 2.0 * a2) * x + a1
        step = x - g / slope if slope != 0.0 else lo
        if not lo < step < hi:
            step = 0.5 * (lo + hi)
        if step == x or not lo < step < hi:
            return x
        x = step
    return x


@_inner
def _arc_point_sq(r0x: float, r0y: float, wx: float, wy: float, cx: float, cy: float, t: float) -> float:
    px = r0x + wx * t + 0.5 * cx * (t * t)
    py = r0y + wy * t + 0.5 * cy * (t * t)
    return px * px + py * py


@_inner
def _cubic_min_sq(
    a3: float, a2: float, a1: float, a0: float, r0x: float, r0y: float, wx: float, wy: float, cx: float, cy: float,
    d: float, best: float,
) -> float:  # fmt: skip
    """best lowered to the squared distance at every real root in (0, d) of the cubic a3 t^3 + ... + a0 (a3 > 0),
    the arc's critical points: the cubic's own critical points cut [0, d] into pieces where it is monotone,
    so each root is bracketed alone."""
    s1, s2 = d, d  # the cubic's critical points in (0, d), ascending; d where there is none
    qa, qb = 3.0 * a3, 2.0 * a2
    disc = qb * qb - 4.0 * qa * a1
    if disc > 0.0:
        q = -0.5 * (qb + math.copysign(math.sqrt(disc), qb))
        r1 = q / qa
        r2 = a1 / q if q != 0.0 else r1
        lo_r, hi_r = _mn(r1, r2), _mx(r1, r2)
        if 0.0 < lo_r < d:
            s1 = lo_r
            if lo_r < hi_r < d:
                s2 = hi_r
        elif 0.0 < hi_r < d:
            s1 = hi_r
    lo, g_lo = 0.0, a0
    for piece in range(3):
        hi = s1 if piece == 0 else (s2 if piece == 1 else d)
        if not hi > lo:
            continue
        g_hi = _cubic(a3, a2, a1, a0, hi)
        if piece > 0 and g_lo == 0.0:
            best = _mn(best, _arc_point_sq(r0x, r0y, wx, wy, cx, cy, lo))
        elif g_lo != 0.0 and g_hi != 0.0 and (g_lo < 0.0) != (g_hi < 0.0):
            root = _root_between(a3, a2, a1, a0, lo, hi, g_lo)
            best = _mn(best, _arc_point_sq(r0x, r0y, wx, wy, cx, cy, root))
        lo, g_lo = hi, g_hi
    return best


@_inner
def _quadratic_min_sq(
    q2: float, q1: float, q0: float, r0x: float, r0y: float, wx: float, wy: float, cx: float, cy: float, d: float,
    best: float,
) -> float:  # fmt: skip
    """best lowered at the roots of the reference's quadratic (or linear) equation, solved as it solves it."""
    if abs(q2) * d * d > 1e-12 * (abs(q1) * d + abs(q0)):
        disc = q1 * q1 - 4.0 * q2 * q0
        if disc >= 0.0:
            sq = math.sqrt(disc)
            for t in ((-q1 + sq) / (2.0 * q2), (-q1 - sq) / (2.0 * q2)):
                if math.isfinite(t):
                    best = _mn(best, _arc_point_sq(r0x, r0y, wx, wy, cx, cy, _mn(_mx(t, 0.0), d)))
    elif q1 != 0.0:
        t = -q0 / q1
        if math.isfinite(t):
            best = _mn(best, _arc_point_sq(r0x, r0y, wx, wy, cx, cy, _mn(_mx(t, 0.0), d)))
    return best


@_inner
def _arc_min(r0x: float, r0y: float, wx: float, wy: float, cx: float, cy: float, cfg: NDArray) -> float:
    """separation.arc_min_distance_m of one arc, floor_m the threshold: exact below it, a lower bound >= it
    where the arc cannot come within it."""
    d = cfg[C_SLOT]
    lower = _hyp(r0x, r0y) - _hyp(wx, wy) * d - 0.5 * _hyp(cx, cy) * d * d
    if not lower < cfg[C_THRESHOLD]:
        return lower
    a0 = r0x * wx + r0y * wy
    a1 = (wx * wx + wy * wy) + (r0x * cx + r0y * cy)
    a2 = 1.5 * (wx * cx + wy * cy)
    a3 = 0.5 * (cx * cx + cy * cy)
    scale = abs(a0) + abs(a1) * d + abs(a2) * d * d + a3 * cfg[C_SLOT_CUBED]
    best = _mn(_arc_point_sq(r0x, r0y, wx, wy, cx, cy, 0.0), _arc_point_sq(r0x, r0y, wx, wy, cx, cy, d))
    if a3 * cfg[C_SLOT_CUBED] > 1e-12 * scale:
        return math.sqrt(_cubic_min_sq(a3, a2, a1, a0, r0x, r0y, wx, wy, cx, cy, d, best))
    return math.sqrt(_quadratic_min_sq(a2, a1, a0, r0x, r0y, wx, wy, cx, cy, d, best))


@_inner
def _track_min(a: NDArray, b: NDArray, length: int, cfg: NDArray) -> float:
    """MotionModel.pair_min_distance_m of two tracks (rows, D) over their first `length` rows, floor_m the
    threshold (IDEAL: arc by arc; RUCKIG: point by point)."""
    best = math.inf
    ideal = _ideal(cfg)
    for t in range(length):
        dx, dy = a[t, 0] - b[t, 0], a[t, 1] - b[t, 1]
        if ideal:
            value = _arc_min(dx, dy, a[t, 2] - b[t, 2], a[t, 3] - b[t, 3], a[t, 4] - b[t, 4], a[t, 5] - b[t, 5], cfg)
        else:
            value = _hyp(dx, dy)
        best = _mn(value, best)
    return best


@numba.njit(cache=True, nogil=True)
def arc_min_distances(arcs: NDArray[np.float64], cfg: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """out (m,): the least distance of the arcs (m, 6) r0 + w t + c t^2 / 2 as (r0, w, c), floor the threshold
    (for the tests, against separation.arc_min_distance_m)."""
    for k in range(arcs.shape[0]):
        out[k] = _arc_min(arcs[k, 0], arcs[k, 1], arcs[k, 2], arcs[k, 3], arcs[k, 4], arcs[k, 5], cfg)


# ---------------------------------------------------------------------------------------------------
# A slot: the close worlds, the settling of the levels, the commands to fly
# ---------------------------------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def close_worlds(store: NDArray, end: NDArray, num_uavs: int, cfg: NDArray, close: NDArray) -> bool:
    """_Deconfliction.solve's test, per world: close[w] where a pair's slot (store[0, k, :slot rows]) comes
    under the threshold, or its end positions are within it and both stops' bounds (end (n, 6) the states
    the slot ends in). Whether any world is close."""
    threshold, m, slot_rows = cfg[C_THRESHOLD], num_uavs, int(cfg[C_SLOT_ROWS])
    n = end.shape[0]
    bound = np.empty(n)
    for k in range(n):
        bound[k] = _bound(end[k], cfg)
    found = False
    for w in range(n // m):
        close[w] = False
        for i in range(w * m, (w + 1) * m):
            for j in range(i + 1, (w + 1) * m):
                gap = _hyp(end[i, 0] - end[j, 0], end[i, 1] - end[j, 1]) - bound[i] - bound[j]
                if gap < threshold or _track_min(store[0, i], store[0, j], slot_rows, cfg) < threshold:
                    close[w] = found = True
                    break
            if close[w]:
                break
    return found


@numba.njit(cache=True, nogil=True)
def braking_commands(vel: NDArray, cfg: NDArray, out: NDArray) -> None:
    """separation.braking_command: vel (n, 2) -> out (n, 2)."""
    for k in range(vel.shape[0]):
        out[k, 0], out[k, 1] = _braking(vel[k, 0], vel[k, 1], cfg)


@numba.njit(cache=True, nogil=True)
def apply_levels(commands: NDArray, brake: NDArray, level: NDArray, steps: int, out: NDArray, changed: NDArray) -> None:
    """The commands to fly (separation.backed_off at the levels) and which of them changed."""
    for k in range(commands.shape[0]):
        out[k, 0], out[k, 1] = _backed_off(commands[k, 0], commands[k, 1], brake[k, 0], brake[k, 1], level[k], steps)
        changed[k] = out[k, 0] != commands[k, 0] or out[k, 1] != commands[k, 1]


@_inner
def _choose(
    store: NDArray, la: int, i: int, lb: int, j: int, required: float, length: int, steps: int, cfg: NDArray
) -> tuple[int, int]:
    """_Deconfliction._raise_levels for one pair: of the level pairs at or above (la, lb) that pass (or both
    brake), the least total back-off, the larger distance among equals, the first in grid order of those."""
    best_cost, best_dist, ga_best, gb_best = -1, -math.inf, steps, steps
    for ga in range(la, steps + 1):
        for gb in range(lb, steps + 1):
            dist = _track_min(store[ga, i], store[gb, j], length, cfg)
            if not (dist >= required or (ga == steps and gb == steps)):
                continue
            cost = (ga - la) + (gb - lb)
            if best_cost < 0 or cost < best_cost or (cost == best_cost and dist > best_dist):
                best_cost, best_dist, ga_best, gb_best = cost, dist, ga, gb
    return ga_best, gb_best


@numba.njit(cache=True, nogil=True)
def settle_step(
    store: NDArray, length: NDArray, level: NDArray, levelled: NDArray, judged: NDArray, num_uavs: int,
    steps: int, cfg: NDArray, batch: NDArray,
) -> int:  # fmt: skip
    """One turn of _Deconfliction._settle over every pair of the judged worlds: SETTLED (return), PREDICT
    (the UAVs of the low pairs are levelled now; predict the worlds flagged in batch), RAISED (levels rose)
    or NO_BACKOFF (a pair fell short and no level rose: a bug)."""
    m, threshold = num_uavs, cfg[C_THRESHOLD]
    pairs = m * (m - 1) // 2
    worlds = judged.size
    value = np.empty(worlds * pairs)
    low = np.zeros(worlds * pairs, dtype=np.bool_)
    any_low, unlevelled = False, False
    for w in range(worlds):
        if not judged[w]:
            continue
        p = w * pairs
        for i in range(w * m, (w + 1) * m):
            for j in range(i + 1, (w + 1) * m):
                value[p] = _track_min(store[level[i], i], store[level[j], j], length[w], cfg)
                if value[p] < threshold:
                    low[p] = any_low = True
                    unlevelled = unlevelled or not (levelled[i] and levelled[j])
                p += 1
    if not any_low:
        return SETTLED
    if unlevelled:
        for w in range(worlds):
            batch[w] = False
            if not judged[w]:
                continue
            p = w * pairs
            for i in range(w * m, (w + 1) * m):
                for j in range(i + 1, (w + 1) * m):
                    if low[p]:
                        levelled[i] = levelled[j] = batch[w] = True
                    p += 1
        return PREDICT
    before = level.copy()
    short = False
    for w in range(worlds):
        if not judged[w]:
            continue
        p = w * pairs
        for i in range(w * m, (w + 1) * m):
            for j in range(i + 1, (w + 1) * m):
                if low[p]:
                    required = _mn(threshold, _track_min(store[steps, i], store[steps, j], length[w], cfg))
                    if value[p] < required:
                        short = True
                        ga, gb = _choose(store, before[i], i, before[j], j, required, length[w], steps, cfg)
                        level[i], level[j] = max(level[i], ga), max(level[j], gb)
                p += 1
    if not short:
        return SETTLED
    for k in range(level.size):
        if level[k] != before[k]:
            return RAISED
    return NO_BACKOFF


# ---------------------------------------------------------------------------------------------------
# A prediction: a batch of worlds, their UAVs at their levels, each braking after its slot
# ---------------------------------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def batch_size(batch: NDArray, levelled: NDArray, num_uavs: int, steps: int) -> int:
    """How many motions _Deconfliction._predict predicts for the batch worlds."""
    total = 0
    for w in range(batch.size):
        if batch[w]:
            total += num_uavs
            for k in range(w * num_uavs, (w + 1) * num_uavs):
                if levelled[k]:
                    total += steps
    return total


@numba.njit(cache=True, nogil=True)
def batch_entries(
    batch: NDArray, levelled: NDArray, num_uavs: int, steps: int, entry: NDArray, state: NDArray, commands: NDArray,
    brake: NDArray, cfg: NDArray, todo: NDArray, cmd: NDArray,
) -> int:  # fmt: skip
    """The motions _Deconfliction._predict predicts, world by world: every UAV of a batch world at level 0,
    its levelled UAVs at every level 1..L, into entry (E, 4): row, level, and the entries [first, last) of
    its world. Those above level 0 need their slot flown: their UAVs' states (state (n, 6)) into todo and
    their backed-off commands (fenced for the planner in RUCKIG mode) into cmd, in entry order; how many."""
    m, e, count = num_uavs, 0, 0
    for w in range(batch.size):
        if not batch[w]:
            continue
        start = e
        for k in range(w * m, (w + 1) * m):
            entry[e, 0], entry[e, 1] = k, 0
            e += 1
        for level in range(1, steps + 1):
            for k in range(w * m, (w + 1) * m):
                if not levelled[k]:
                    continue
                entry[e, 0], entry[e, 1] = k, level
                e += 1
                for c in range(6):
                    todo[count, c] = state[k, c]
                cx, cy = _backed_off(commands[k, 0], commands[k, 1], brake[k, 0], brake[k, 1], level, steps)
                _command_for(state[k], cx, cy, cfg, cmd[count])
                count += 1
        for f in range(start, e):
            entry[f, 2], entry[f, 3] = start, e
    return count


@_inner
def _command_for(state: NDArray, cx: float, cy: float, cfg: NDArray, out: NDArray) -> None:
    """The command as the motion flies it: RUCKIG through the fence (ReferenceMotion.first_slot), IDEAL as is."""
    if not _ideal(cfg) and cfg[C_FENCE] != 0.0:
        _fence_one(state[0], state[1], state[2], state[3], state[4], state[5], cx, cy, cfg, out)
    else:
        out[0], out[1] = cx, cy


@_inner
def _copy_rows(source: NDArray, out: NDArray) -> None:
    """out[:] = source[:len(out)] for rows (rows, D), by loops."""
    for r in range(out.shape[0]):
        for c in range(out.shape[1]):
            out[r, c] = source[r, c]


@_inner
def _rest_rows(out: NDArray, px: float, py: float) -> None:
    """rest_track's rows (rows, D): a UAV standing at (px, py)."""
    for r in range(out.shape[0]):
        out[r, 0], out[r, 1] = px, py
        for c in range(2, out.shape[1]):
            out[r, c] = 0.0


@numba.njit(cache=True, nogil=True)
def stops_begin(
    store: NDArray, entry: NDArray, slot: NDArray, end: NDArray, slot_more: NDArray, end_more: NDArray, cfg: NDArray,
    state: NDArray, initial: NDArray, bound0: NDArray, radius: NDArray, moving: NDArray, todo: NDArray, cmd: NDArray,
) -> int:  # fmt: skip
    """predict_stops' start for the E entries: each track's slot rows (level 0: slot (n, rows, D) and end
    (n, 6) of the commands; above: slot_more, end_more in entry order), then the UAV at rest where the slot
    ends; the states (state, and a copy in initial, (E, 6)), bounds, discs and which move. Then the first
    pruning: the braking motions to plan gathered into todo (K, 6) and cmd (K, 2); how many."""
    more, slot_rows = 0, int(cfg[C_SLOT_ROWS])
    for e in range(entry.shape[0]):
        k, level = entry[e, 0], entry[e, 1]
        out = store[level, k, 0:slot_rows]
        if level == 0:
            _copy_rows(slot[k], out)
            for c in range(6):
                state[e, c] = end[k, c]
        else:
            _copy_rows(slot_more[more], out)
            for c in range(6):
                state[e, c] = end_more[more, c]
            more += 1
        for c in range(6):
            initial[e, c] = state[e, c]
        _rest_rows(store[level, k, slot_rows : slot_rows + 1], state[e, 0], state[e, 1])
        rest = _at_rest(state[e], cfg)
        bound0[e] = _bound(state[e], cfg)
        radius[e] = 0.0 if rest else bound0[e]
        moving[e] = not rest
    return _prune_and_gather(entry, state, radius, moving, cfg, todo, cmd)


@_inner
def _prune_and_gather(
    entry: NDArray, state: NDArray, radius: NDArray, moving: NDArray, cfg: NDArray, todo: NDArray, cmd: NDArray
) -> int:
    """predict_stops' pruning (a motion goes on only while its disc is within the threshold of the disc of
    another UAV's motion of its world), then the motions left, in entry order, with their braking commands
    (fenced in RUCKIG mode) gathered for planning; how many."""
    threshold = cfg[C_THRESHOLD]
    count = 0
    for e in range(entry.shape[0]):
        if not moving[e]:
            continue
        near = False
        for f in range(entry[e, 2], entry[e, 3]):
            if entry[f, 0] != entry[e, 0]:
                gap = _hyp(state[e, 0] - state[f, 0], state[e, 1] - state[f, 1]) - radius[e] - radius[f]
                if gap < threshold:
                    near = True
                    break
        moving[e] = near
        if not near:
            continue
        for c in range(6):
            todo[count, c] = state[e, c]
        cx, cy = _braking(state[e, 2], state[e, 3], cfg)
        _command_for(state[e], cx, cy, cfg, cmd[count])
        count += 1
    return count


@numba.njit(cache=True, nogil=True)
def stops_step(
    store: NDArray, entry: NDArray, state: NDArray, radius: NDArray, moving: NDArray, tracks: NDArray,
    ends: NDArray, offset: int, cfg: NDArray, todo: NDArray, cmd: NDArray, counts: NDArray,
) -> None:  # fmt: skip
    """One predicted slot of predict_stops: the planned motions (the moving entries in entry order: tracks
    (K, block rows, D), ends (K, 6)) and every other entry standing still written as the block at row
    offset; the states, rests, discs updated; then the pruning and gathering for the next slot. counts (2,):
    how many motions were moving after the update, and how many are gathered for the next slot."""
    planned, block_rows = 0, int(cfg[C_BLOCK_ROWS])
    for e in range(entry.shape[0]):
        k, level = entry[e, 0], entry[e, 1]
        out = store[level, k, offset : offset + block_rows]
        if not moving[e]:
            _rest_rows(out, state[e, 0], state[e, 1])
            continue
        _copy_rows(tracks[planned], out)
        for c in range(6):
            state[e, c] = ends[planned, c]
        planned += 1
        rested = _at_rest(state[e], cfg)
        moving[e] = not rested
        radius[e] = 0.0 if rested else _bound(state[e], cfg)
    left = 0
    for e in range(entry.shape[0]):
        if moving[e]:
            left += 1
    counts[0] = left
    counts[1] = _prune_and_gather(entry, state, radius, moving, cfg, todo, cmd)


@numba.njit(cache=True, nogil=True)
def stops_end(
    store: NDArray, entry: NDArray, initial: NDArray, bound0: NDArray, rows: int, cfg: NDArray, travel: NDArray
) -> int:
    """predict_stops' check that no stop travels beyond its bound, over its rows [slot rows, rows): the entry
    that does, first in the reference's order (level, then UAV), or -1; its travel in travel[0]."""
    worst, slot_rows = -1, int(cfg[C_SLOT_ROWS])
    for e in range(entry.shape[0]):
        k, level = entry[e, 0], entry[e, 1]
        far = 0.0
        for r in range(slot_rows, rows):
            far = _mx(far, _hyp(store[level, k, r, 0] - initial[e, 0], store[level, k, r, 1] - initial[e, 1]))
        if not far > bound0[e] * (1.0 + 1e-9) + 1e-9:
            continue
        if worst >= 0 and (level > entry[worst, 1] or (level == entry[worst, 1] and k > entry[worst, 0])):
            continue
        worst, travel[0] = e, far
    return worst


# ---------------------------------------------------------------------------------------------------
# IDEAL: the whole slot in one call
# ---------------------------------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def deconflict_ideal(
    start: NDArray, commands: NDArray, num_uavs: int, steps: int, max_slots: int, cfg: NDArray, store: NDArray,
    length: NDArray, out: NDArray, changed: NDArray, info: NDArray,
) -> int:  # fmt: skip
    """SeparationGuard.deconflict with IdealMotion from the states start (n, 6): the commands to fly into
    out (n, 2) and which changed; OK, or what went wrong (NEED_ROWS: call again with a store of more rows;
    the errors with info)."""
    n, m = start.shape[0], num_uavs
    if store.shape[2] < 2:
        return NEED_ROWS
    end = np.empty((n, 6))
    for k in range(n):
        _ideal_slot(start[k], commands[k, 0], commands[k, 1], cfg, store[0, k, 0], end[k])
    close = np.empty(n // m, dtype=np.bool_)
    level = np.zeros(n, dtype=np.int64)
    brake = np.empty((n, 2))
    braking_commands(start[:, 2:4], cfg, brake)
    if close_worlds(store, end, m, cfg, close):
        slot = np.empty((n, 1, 6))
        for k in range(n):
            for c in range(6):
                slot[k, 0, c] = store[0, k, 0, c]
        levelled = np.zeros(n, dtype=np.bool_)
        code = _predict_ideal(close, levelled, start, commands, brake, slot, end, m, steps, max_slots, cfg, store,
                              length, info)  # fmt: skip
        batch = np.empty(n // m, dtype=np.bool_)
        while code == OK:
            turn = settle_step(store, length, level, levelled, close, m, steps, cfg, batch)
            if turn == SETTLED:
                break
            if turn == NO_BACKOFF:
                code = NO_BACKOFF
            elif turn == PREDICT:
                code = _predict_ideal(batch, levelled, start, commands, brake, slot, end, m, steps, max_slots, cfg,
                                      store, length, info)  # fmt: skip
        if code != OK:
            return code
    apply_levels(commands, brake, level, steps, out, changed)
    return OK


@_inner
def _predict_ideal(
    batch: NDArray, levelled: NDArray, start: NDArray, commands: NDArray, brake: NDArray, slot: NDArray,
    end: NDArray, num_uavs: int, steps: int, max_slots: int, cfg: NDArray, store: NDArray, length: NDArray,
    info: NDArray,
) -> int:  # fmt: skip
    """_Deconfliction._predict of the batch worlds with IdealMotion, into the store."""
    size = batch_size(batch, levelled, num_uavs, steps)
    entry = np.empty((size, 4), dtype=np.int64)
    todo, cmd = np.empty((size, 6)), np.empty((size, 2))
    more = batch_entries(batch, levelled, num_uavs, steps, entry, start, commands, brake, cfg, todo, cmd)
    slot_more, end_more = np.empty((more, 1, 6)), np.empty((more, 6))
    for k in range(more):
        _ideal_slot(todo[k], cmd[k, 0], cmd[k, 1], cfg, slot_more[k, 0], end_more[k])
    state, initial = np.empty((size, 6)), np.empty((size, 6))
    bound0, radius, moving = np.empty(size), np.empty(size), np.empty(size, dtype=np.bool_)
    count = stops_begin(store, entry, slot, end, slot_more, end_more, cfg, state, initial, bound0, radius, moving,
                        todo, cmd)  # fmt: skip
    tracks, ends, counts = np.empty((size, 1, 6)), np.empty((size, 6)), np.zeros(2, dtype=np.int64)
    slots = 0
    while count > 0:
        if store.shape[2] < 3 + slots:
            return NEED_ROWS
        for k in range(count):
            _ideal_slot(todo[k], cmd[k, 0], cmd[k, 1], cfg, tracks[k, 0], ends[k])
        stops_step(store, entry, state, radius, moving, tracks, ends, 2 + slots, cfg, todo, cmd, counts)
        count = counts[1]
        slots += 1
        if slots == max_slots:
            info[0] = counts[0]
            return STILL_MOVING
    rows = 2 + slots
    for w in range(batch.size):
        if batch[w]:
            length[w] = rows
    worst = stops_end(store, entry, initial, bound0, rows, cfg, info)
    if worst >= 0:
        info[1] = bound0[worst]
        for c in range(4):
            info[2 + c] = initial[worst, 2 + c]
        return BEYOND_BOUND
    return OK


def warm_up_reference() -> float:
    """Compile (or load from numba's cache) what the RUCKIG guard calls (the planner's kernels too, which its
    predictions plan with), on a throw-away slot that makes it act; the seconds it took."""
    return _warm_up(ideal=False)


def warm_up() -> float:
    """Compile (or load from numba's cache) every function here, on throw-away slots of both flight modes
    that make the guard act; the seconds it took."""
    return _warm_up(ideal=True)


def _warm_up(*, ideal: bool) -> float:
    from uavflight.guidance.fence import FenceParams
    from uavflight.guidance.limits import KinematicLimits
    from uavflight.guidance.separation import IdealMotion, ReferenceMotion, SeparationGuard, SeparationParams

    start = time.perf_counter()
    limits = KinematicLimits()
    pos = np.array([[400.0, 500.0], [520.0, 500.0]])
    vel = np.array([[10.0, 0.0], [-10.0, 0.0]])
    acc = np.zeros((2, 2))
    commands = np.array([[5.0, 0.0], [-5.0, 0.0]])
    motions = [IdealMotion(limits, 1.0, FenceParams())] if ideal else []
    for motion in [*motions, ReferenceMotion(limits, 1.0, 10.0, FenceParams())]:
        guard = SeparationGuard(1, 2, SeparationParams(), limits, 1.0, motion)
        guard.deconflict(pos, vel, acc, commands)
    if ideal:
        arc_min_distances(np.ones((1, 6)), guard.kernel_parameters, np.empty(1))
    return time.perf_counter() - start
