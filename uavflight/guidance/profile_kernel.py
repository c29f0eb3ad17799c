"""The planner's array work compiled: box frames, profiles from ruckig's phases, their evaluation, the checks.

``JerkLimitedPlanner`` (planner.py) calls these instead of the numpy functions of planner.py, which stay the
reference (tests/test_planner_kernel.py holds the two together). Each is the numpy function's arithmetic
written out per plan, axis and piece, in the same order:

* ``from_rows`` and ``evaluate`` are planner.JerkProfiles.from_rows and its evaluation at shared times, the
  same operations on the same numbers: their results are the numpy ones bit for bit;
* ``box_frames`` is planner._box_frames. numpy multiplies complex numbers with fused multiply-adds and takes
  their absolute values its own way, so the frames, and the profiles ruckig plans in them, may differ from
  the numpy ones in the last bit;
* ``admissible`` and ``speed_within`` are planner.admissible_mask and JerkProfiles.speed_within. Both decide
  (a plan accepted, a shrink chosen), so a last-bit difference could only change a decision for a plan
  whose speed lies within rounding of v_max (1e-15 relative, far inside the 1e-12 slack the planner
  allows); the tests find none in thousands of random plans;
* ``plan_inputs`` and ``plan_outputs`` are the planner's goal with ``box_frames``, and ``from_rows``,
  ``evaluate`` and the two checks, one call each around ruckig's (JerkLimitedPlanner._plan_commands): the
  functions above on the same numbers, so their results are those of the separate calls bit for bit.

Why: a slot's planning is a hundred small numpy operations per call whatever the number of UAVs (0.6 ms
alone), and the separation guard plans every slot several times. Compiled once per machine and cached
(``cache=True``, as uavflight.vehicle.kernel); ``warm_up`` compiles everything.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
from numpy.typing import NDArray

#: Pieces per axis: 2 brake phases, 7 profile phases, the constant-acceleration tail (planner._PIECES).
PIECES = 10


@numba.njit(cache=True, nogil=True)
def _norm(x: float, y: float) -> float:
    return math.sqrt(x * x + y * y)


@numba.njit(cache=True, nogil=True)
def box_frames(
    vel: NDArray[np.float64],
    acc0: NDArray[np.float64],
    target: NDArray[np.float64],
    a_max: float,
    v_max: float,
    j_max: float,
    beta_min: float,
    turn: NDArray[np.float64],
    box: NDArray[np.float64],
    a_lim: NDArray[np.float64],
    j_lim: NDArray[np.float64],
) -> None:
    """planner._box_frames for m plans: vel, acc0, target (m, 2) MEC -> turn (m, 2) (the unit complex
    number as x, y), box (m, 3, 2) vel, acc0, target in the box frame, a_lim, j_lim (m, 2)."""
    for i in range(vel.shape[0]):
        ax, ay = acc0[i, 0], acc0[i, 1]
        dx, dy = target[i, 0] - vel[i, 0], target[i, 1] - vel[i, 1]
        r, dv_norm = _norm(ax, ay), _norm(dx, dy)
        # Any frame is correct; the direction only shapes the path (planner._box_frames).
        if dv_norm > 1e-12 * v_max:
            ux, uy = dx, dy
        elif r > 1e-12 * a_max:
            ux, uy = ax, ay
        else:
            ux, uy = 1.0, 0.0
        scale = 1.0 / _norm(ux, uy)
        ux, uy = ux * scale, uy * scale
        qx, qy = ax * ux + ay * uy, ay * ux - ax * uy  # a0 * conj(u): a0 in (u, u-perp)
        x, y = abs(qx), abs(qy)
        side = 1.0 if qx * qy >= 0.0 else -1.0
        a_box = max(a_max, r)
        beta_max = math.atan2(a_box - x, y) if y > 0.0 else 0.5 * math.pi
        if beta_max >= beta_min:
            beta = min(0.25 * math.pi, beta_max)
            alpha = beta
        else:
            beta = beta_min
            alpha = math.atan2(y, x) - beta_min
        angle = side * alpha
        cx, cy = math.cos(angle), math.sin(angle)
        tx, ty = ux * cx - uy * cy, ux * cy + uy * cx  # u * exp(i side alpha)
        turn[i, 0], turn[i, 1] = tx, ty
        for k in range(3):
            if k == 0:
                px, py = vel[i, 0], vel[i, 1]
            elif k == 1:
                px, py = ax, ay
            else:
                px, py = target[i, 0], target[i, 1]
            box[i, k, 0] = px * tx + py * ty  # * conj(turn)
            box[i, k, 1] = py * tx - px * ty
        shape_x, shape_y = math.cos(beta), math.sin(beta)
        # Containment holds analytically; the max absorbs rounding (planner._box_frames).
        a_lim[i, 0] = max(a_box * shape_x, abs(box[i, 1, 0]))
        a_lim[i, 1] = max(a_box * shape_y, abs(box[i, 1, 1]))
        j_lim[i, 0] = j_max * shape_x
        j_lim[i, 1] = j_max * shape_y


@numba.njit(cache=True, nogil=True)
def from_rows(
    rows: NDArray[np.float64],
    pos0: NDArray[np.float64],
    vel0: NDArray[np.float64],
    acc0: NDArray[np.float64],
    coef: NDArray[np.float64],
) -> None:
    """planner.JerkProfiles.from_rows: rows (n, D, 18) lengths and jerks, pos0, vel0, acc0 (n, D) ->
    coef (n, D, PIECES, 5) [start, position, velocity, acceleration, jerk] per piece, integrated in order."""
    n, d = rows.shape[0], rows.shape[1]
    for i in range(n):
        for a in range(d):
            start, p, v, acc = 0.0, pos0[i, a], vel0[i, a], acc0[i, a]
            for k in range(PIECES):
                coef[i, a, k, 0] = start
                coef[i, a, k, 1] = p
                coef[i, a, k, 2] = v
                coef[i, a, k, 3] = acc
                if k == PIECES - 1:
                    coef[i, a, k, 4] = 0.0
                    break
                length, jerk = rows[i, a, k], rows[i, a, 9 + k]
                coef[i, a, k, 4] = jerk
                dj = length * jerk
                # The cumulative sums of JerkProfiles.from_rows, term for term.
                p = p + length * (v + length * (acc / 2 + dj / 6))
                v = v + length * (acc + dj / 2)
                acc = acc + dj
                start = start + length


@numba.njit(cache=True, nogil=True)
def evaluate(coef: NDArray[np.float64], times: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """out (3, n, T, D): position, velocity, acceleration at times (T,) >= 0 (JerkProfiles.at): in the
    last piece whose start is <= t, by ruckig's Profile::integrate."""
    n, d, pieces = coef.shape[0], coef.shape[1], coef.shape[2]
    for i in range(n):
        for a in range(d):
            for m in range(times.size):
                t = times[m]
                k = 0
                for later in range(1, pieces):
                    if coef[i, a, later, 0] <= t:
                        k += 1
                tau = t - coef[i, a, k, 0]
                p0, v0, a0, j = coef[i, a, k, 1], coef[i, a, k, 2], coef[i, a, k, 3], coef[i, a, k, 4]
                out[0, i, m, a] = p0 + tau * (v0 + tau * (a0 / 2 + tau * j / 6))
                out[1, i, m, a] = v0 + tau * (a0 + tau * j / 2)
                out[2, i, m, a] = a0 + tau * j


@numba.njit(cache=True, nogil=True)
def admissible(
    vel: NDArray[np.float64], acc: NDArray[np.float64], a_lim: float, v_lim: float, j_max: float, out: NDArray
) -> None:
    """planner.admissible_mask with its limits already widened by the slack: out (m,) bool."""
    for i in range(vel.shape[0]):
        vx, vy, ax, ay = vel[i, 0], vel[i, 1], acc[i, 0], acc[i, 1]
        a_norm = _norm(ax, ay)
        sx = vx + ax * a_norm / (2.0 * j_max)
        sy = vy + ay * a_norm / (2.0 * j_max)
        out[i] = a_norm <= a_lim and _norm(vx, vy) <= v_lim and _norm(sx, sy) <= v_lim


@numba.njit(cache=True, nogil=True)
def _axis_speed_bound(coef: NDArray[np.float64], i: int, a: int) -> float:
    """planner._axis_speed_bound of plan i's axis a."""
    pieces = coef.shape[2]
    bound = 0.0
    for k in range(pieces):
        bound = max(bound, abs(coef[i, a, k, 2]))
    for k in range(pieces - 1):
        v, acc, j = coef[i, a, k, 2], coef[i, a, k, 3], coef[i, a, k, 4]
        length = coef[i, a, k + 1, 0] - coef[i, a, k, 0]
        turn = 0.0
        if j != 0.0:
            t = -acc / j
            if 0.0 < t < length:
                turn = t
        bound = max(bound, abs(v + turn * (acc + turn * j / 2)))
    return bound


@numba.njit(cache=True, nogil=True)
def _cdiv(ar: float, ai: float, br: float, bi: float) -> tuple[float, float]:
    """(ar + i ai) / (br + i bi) as numpy divides complex numbers (Smith's method, times the reciprocal)."""
    if abs(br) >= abs(bi):
        rat = bi / br
        scl = 1.0 / (br + bi * rat)
        return (ar + ai * rat) * scl, (ai - ar * rat) * scl
    rat = br / bi
    scl = 1.0 / (bi + br * rat)
    return (ar * rat + ai) * scl, (ai * rat - ar) * scl


@numba.njit(cache=True, nogil=True)
def _cubic_real_parts(c3: float, c2: float, c1: float, c0: float, unity: NDArray, out: NDArray) -> None:
    """out (3,): the real parts of the roots of c3 x^3 + c2 x^2 + c1 x + c0 (c3 > 0), planner._cubic_roots;
    unity (3, 2): the cube roots of unity as that function computes them."""
    b, c, d = c2 / c3, c1 / c3, c0 / c3
    p = c - b * b / 3
    q = 2 * math.pow(b, 3.0) / 27 - b * c / 3 + d
    disc = (q / 2) * (q / 2) + math.pow(p / 3, 3.0)
    root_r, root_i = (math.sqrt(disc), 0.0) if disc >= 0.0 else (0.0, math.sqrt(-disc))
    # -q/2 + root as numpy adds a real to a complex number: its imaginary part 0 + root_i, 0 - root_i.
    plus_r, plus_i = -q / 2 + root_r, 0.0 + root_i
    minus_r, minus_i = -q / 2 - root_r, 0.0 - root_i
    if math.hypot(plus_r, plus_i) >= math.hypot(minus_r, minus_i):
        w_r, w_i = plus_r, plus_i
    else:
        w_r, w_i = minus_r, minus_i
    # w ** (1/3) as numpy takes it (the C library's cpow): exp((1/3) log(w)); 0 for w = 0.
    modulus = math.hypot(w_r, w_i)
    if modulus == 0.0:
        for k in range(3):
            out[k] = 0.0 - b / 3
        return
    third = 1.0 / 3.0
    log_r, log_i = third * math.log(modulus), third * math.atan2(w_i, w_r)
    grow = math.exp(log_r)
    cube_r, cube_i = grow * math.cos(log_i), grow * math.sin(log_i)
    for k in range(3):
        t_r = cube_r * unity[k, 0] - cube_i * unity[k, 1]
        t_i = cube_r * unity[k, 1] + cube_i * unity[k, 0]
        f_r, _ = _cdiv(p, 0.0, 3 * t_r, 3 * t_i)
        out[k] = (t_r - f_r) - b / 3


@numba.njit(cache=True, nogil=True)
def _piece_peak_speed_sq(
    v0: float, v1: float, a0: float, a1: float, j0: float, j1: float, h: float, unity: NDArray, cand: NDArray
) -> float:
    """planner._piece_peak_speed_sq of one piece: max of ||v + a t + j t^2/2||^2 over t in [0, h]."""
    c3 = 0.5 * (j0 * j0 + j1 * j1)
    c2 = 1.5 * (a0 * j0 + a1 * j1)
    c1 = (a0 * a0 + a1 * a1) + (v0 * j0 + v1 * j1)
    c0 = v0 * a0 + v1 * a1
    cand[0], cand[1], cand[2] = 0.0, 0.0, 0.0
    if c3 > 0.0:
        _cubic_real_parts(c3, c2, c1, c0, unity, cand)
    elif c1 > 0.0:
        cand[0] = -c0 / c1
    best = 0.0
    for k in range(5):
        if k == 0:
            t = 0.0
        elif k == 4:
            t = h
        else:
            t = min(max(cand[k - 1], 0.0), h)
        x = v0 + t * (a0 + t * j0 / 2)
        y = v1 + t * (a1 + t * j1 / 2)
        best = max(best, x * x + y * y)
    return best


@numba.njit(cache=True, nogil=True)
def speed_within(coef: NDArray[np.float64], limit_sq: float, unity: NDArray[np.float64], out: NDArray) -> None:
    """planner.JerkProfiles.speed_within for 2-axis plans: out (n,) whether ||v||^2 <= limit_sq over each
    whole plan. unity (3, 2): the cube roots of unity (planner._cubic_roots)."""
    n, pieces = coef.shape[0], coef.shape[2]
    cuts = 2 * pieces
    b = np.empty(cuts)
    owner = np.empty(cuts, dtype=np.int64)
    vel = np.empty((cuts, 2))
    acc = np.empty((cuts, 2))
    jerk = np.empty((cuts, 2))
    cand = np.empty(3)
    for i in range(n):
        b0, b1 = _axis_speed_bound(coef, i, 0), _axis_speed_bound(coef, i, 1)
        if b0 * b0 + b1 * b1 <= limit_sq:
            out[i] = True
            continue
        # The breakpoints of both axes, sorted stably (axis 0's before axis 1's at a tie), as _cut does.
        for a in range(2):
            for k in range(pieces):
                b[a * pieces + k] = coef[i, a, k, 0]
                owner[a * pieces + k] = a
        for m in range(1, cuts):
            key, who = b[m], owner[m]
            s = m - 1
            while s >= 0 and b[s] > key:
                b[s + 1], owner[s + 1] = b[s], owner[s]
                s -= 1
            b[s + 1], owner[s + 1] = key, who
        # Each axis's piece in force at each breakpoint: how many of its starts came up to it, less one.
        count0 = count1 = 0
        for m in range(cuts):
            if owner[m] == 0:
                count0 += 1
            else:
                count1 += 1
            for a, count in ((0, count0), (1, count1)):
                k = max(count - 1, 0)
                tau = b[m] - coef[i, a, k, 0]
                v0, a0, j = coef[i, a, k, 2], coef[i, a, k, 3], coef[i, a, k, 4]
                vel[m, a] = v0 + tau * (a0 + tau * j / 2)
                acc[m, a] = a0 + tau * j
                jerk[m, a] = j
        seen = 0.0
        for m in range(cuts):
            seen = max(seen, vel[m, 0] * vel[m, 0] + vel[m, 1] * vel[m, 1])
        for m in range(cuts - 1):
            h = b[m + 1] - b[m]
            mid0 = vel[m, 0] + (h / 2) * (acc[m, 0] + (h / 4) * jerk[m, 0])
            mid1 = vel[m, 1] + (h / 2) * (acc[m, 1] + (h / 4) * jerk[m, 1])
            seen = max(seen, mid0 * mid0 + mid1 * mid1)
        if seen <= limit_sq:
            for m in range(cuts - 1):
                h = b[m + 1] - b[m]
                ctrl0 = vel[m, 0] + (h / 2) * acc[m, 0]
                ctrl1 = vel[m, 1] + (h / 2) * acc[m, 1]
                if ctrl0 * ctrl0 + ctrl1 * ctrl1 > limit_sq:
                    exact = _piece_peak_speed_sq(
                        vel[m, 0], vel[m, 1], acc[m, 0], acc[m, 1], jerk[m, 0], jerk[m, 1], h, unity, cand
                    )
                    seen = max(seen, exact)
        out[i] = seen <= limit_sq


@numba.njit(cache=True, nogil=True)
def plan_inputs(
    vel: NDArray[np.float64], acc0: NDArray[np.float64], cmd: NDArray[np.float64], slot_s: float, a_max: float,
    v_max: float, j_max: float, beta_min: float, goal: NDArray[np.float64], turn: NDArray[np.float64],
    box: NDArray[np.float64], a_lim: NDArray[np.float64], j_lim: NDArray[np.float64],
) -> None:  # fmt: skip
    """JerkLimitedPlanner's goal, v + a_cmd slot_s with its speed clipped to v_max (as numpy computes it: the
    norm without rescaling, a factor of 1 where not clipped), into goal (m, 2), and box_frames of it."""
    for i in range(vel.shape[0]):
        gx, gy = vel[i, 0] + cmd[i, 0] * slot_s, vel[i, 1] + cmd[i, 1] * slot_s
        speed = _norm(gx, gy)
        factor = v_max / (speed if speed > 0.0 else 1.0) if speed > v_max else 1.0
        goal[i, 0], goal[i, 1] = gx * factor, gy * factor
    box_frames(vel, acc0, goal, a_max, v_max, j_max, beta_min, turn, box, a_lim, j_lim)


@numba.njit(cache=True, nogil=True)
def plan_outputs(
    rows: NDArray[np.float64], box: NDArray[np.float64], times: NDArray[np.float64], a_lim: float, v_lim: float,
    j_max: float, limit_sq: float, unity: NDArray[np.float64], coef: NDArray[np.float64],
    states: NDArray[np.float64], ok: NDArray,
) -> None:  # fmt: skip
    """from_rows (from the box frame's origin), evaluate at times (the setpoint instants and slot_s, last) and
    JerkLimitedPlanner._acceptable in one call: coef, states (3, m, T, D) and ok (m,) as those write them."""
    # Contiguous copies by loops: the kernels called keep the one signature the planner calls them with, and
    # numba's generic slice assignment (seconds to compile) is not needed.
    m, last = rows.shape[0], times.size - 1
    start_vel, start_acc, end_vel, end_acc = np.empty((m, 2)), np.empty((m, 2)), np.empty((m, 2)), np.empty((m, 2))
    for i in range(m):
        for a in range(2):
            start_vel[i, a], start_acc[i, a] = box[i, 0, a], box[i, 1, a]
    from_rows(rows, np.zeros((m, 2)), start_vel, start_acc, coef)
    evaluate(coef, times, states)
    for i in range(m):
        for a in range(2):
            end_vel[i, a], end_acc[i, a] = states[1, i, last, a], states[2, i, last, a]
    admissible(end_vel, end_acc, a_lim, v_lim, j_max, ok)
    count = 0
    for i in range(m):
        if ok[i]:
            count += 1
    if count == 0:
        return
    chosen = np.empty((count, coef.shape[1], coef.shape[2], coef.shape[3]))
    k = 0
    for i in range(m):
        if not ok[i]:
            continue
        for a in range(coef.shape[1]):
            for p in range(coef.shape[2]):
                for c in range(coef.shape[3]):
                    chosen[k, a, p, c] = coef[i, a, p, c]
        k += 1
    within = np.empty(count, dtype=np.bool_)
    speed_within(chosen, limit_sq, unity, within)
    k = 0
    for i in range(m):
        if ok[i]:
            ok[i] = within[k]
            k += 1


def warm_up() -> float:
    """Compile (or load from numba's cache) every function here, on a throw-away plan; the seconds it took."""
    from uavflight.guidance.limits import KinematicLimits
    from uavflight.guidance.planner import JerkLimitedPlanner

    start = time.perf_counter()
    planner = JerkLimitedPlanner(2, KinematicLimits())
    planner.reset(np.array([[100.0, 100.0], [500.0, 500.0]]))
    for _ in range(6):  # to v_max and past it: the shrink's checks too
        planner.plan_slot(np.array([[5.0, 0.0], [0.0, -5.0]]))
    planner.plan_slot(np.array([[-5.0, 0.0], [3.0, 4.0]]))
    return time.perf_counter() - start
