"""Acceleration commands -> jerk-limited ruckig references that stay inside the norm limits.

Each slot every UAV gets an acceleration command a_cmd (MEC frame x/y). From the current REFERENCE state
(p, v, a) -- the previous slot's reference at its end, so slots join without a jump in acceleration --
ruckig's velocity interface plans to v_goal = v + a_cmd * slot_s (speed clipped to v_max).

Norms from per-axis limits. ruckig limits each axis; the reference must keep ||a|| <= a_max and
||j|| <= j_max as 2-D norms. Each plan runs in its own rotated "box frame" with per-axis limits
A = a_max (cos b, sin b) and J = j_max (cos b, sin b), so ||a|| <= ||A|| = a_max and ||j|| <= ||J|| = j_max
for any profile ruckig returns. The box frame is placed so that
  * the initial acceleration a0 lies inside the box (ruckig never needs its brake pre-profile, which
    would run outside the box), and
  * the velocity change dv = v_target - v points at a corner of the box whenever possible, so the full
    a_max is available along dv, and from a0 = 0 both axes run proportional profiles (J and A scale
    alike): a straight line in velocity space at full norm jerk and acceleration.
With u = dv/|dv| and a0 = r (cos g, sin g) in (u, u-perp), reflected into g in [0, pi/2], a box with a
corner along u holds a0 exactly when b lies in [g/2, b_max], tan b_max = (a_max - r cos g) / (r sin g)
(at b = g/2, a0 sits on the mirror corner). The planner takes b = min(pi/4, b_max). Only when a0 is
within a hair of a_max and of dv's direction (b_max < _BETA_MIN_RAD) would that box be needle-thin; then
the box is turned to put a0 on a corner (u is then less than 2 _BETA_MIN_RAD off the corner). Jerk
limits in proportion to the acceleration limits give each axis the same problem at any scale, so a thin
box gives no long or ill-conditioned profiles.

Speed. ruckig's velocity interface ignores max_velocity, and jerk-limited plans overshoot. The planner
computes the peak speed of each whole plan (to its end, not only the slot): per constant-jerk piece
||v||^2 is a quartic whose critical points are the roots of a cubic. A plan is accepted when its peak
speed is within v_max and its state at the slot's end lies in the admissible set below.

Admissible set. From (v, a), ramping the acceleration to zero along -a at j_max ends at the stopping
velocity v_s = v + a ||a|| / (2 j_max) and moves v along the straight segment [v, v_s]. The planner uses
  ADMISSIBLE = { ||a|| <= a_max, ||v|| <= v_max, ||v_s|| <= v_max }   (relative slack ADMISSIBLE_REL_TOL).
It holds every state with zero acceleration and ||v|| <= v_max and no state at v_max with outward
acceleration. From an admissible state the plan to v_target = v_s is exactly that ramp (a0 and dv are
parallel, so both box axes ramp down together): its speed stays on [v, v_s], within v_max, and every
state along it has the same v_s, so it ends the slot admissible. When the plan to v_goal fails the
checks, the target is shrunk to v_s + s (v_goal - v_s) with the largest s on a grid over [0, 1) that
passes; s = 0 is that ramp, so a plan always exists and the chain cannot get stuck. ADMISSIBLE is
smaller than the set of states that can be held under v_max at all (a UAV at v_max can circle with
perpendicular acceleration; ADMISSIBLE refuses that state, and the planner slows slightly to turn).

Evaluation. Each plan's profiles (trajectory.profiles[0][dof]: a brake pre-profile of 2 phases, then 7
constant-jerk phases, then constant acceleration, as ruckig's at_time composes them) are read once and
evaluated over all UAVs at once. ruckig plans up to _RUCKIG_BATCH_UAVS UAVs in one calculation, their axes
as the degrees of freedom of one Ruckig, each axis on its own: the profiles are those of one calculation per
UAV, with a third of the Python calls. The array work around it (box frames, profiles, their evaluation,
the admissible set and the speed check) runs compiled (``profile_kernel``); this module's numpy functions
are its reference.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np
import ruckig
from numpy.typing import ArrayLike, NDArray

from uavflight.guidance import profile_kernel
from uavflight.guidance.limits import KinematicLimits

#: Relative slack on v_max for the admissible set and for accepting a plan. ruckig and the frame rotation
#: round at ~1e-15; staying a thousand times below the validator's default slack (1e-9) means rounding
#: carried from slot to slot cannot show up as a violation.
ADMISSIBLE_REL_TOL = 1e-12

#: Relative slack on a command's norm above a_max (a policy's a_max times a unit vector rounds above it).
COMMAND_REL_TOL = 1e-9

#: How far (relative to slot_s) SlotReference.sample accepts times outside [0, slot_s]: callers compute
#: slot-relative times as differences of absolute ones, which round by ~1e-16 relative.
SAMPLE_TIME_REL_TOL = 1e-9

# Smallest half-angle of the acceleration box (rad): below it the box is turned to put a0 on a corner.
# At 1e-3 rad dv is less than 2e-3 rad off the corner, which costs under 1e-6 of a_max along dv.
_BETA_MIN_RAD = 1e-3

# The shrink tries s = k / _SHRINK_STEPS, k = 0 .. _SHRINK_STEPS - 1, all in one batch (one batch of
# ruckig calls costs far less than the numpy work of a second round), and keeps the largest that passes:
# within 1/16 (6 %) of the commanded velocity change.
_SHRINK_STEPS = 16

# UAVs planned by one ruckig calculation: their axes as the degrees of freedom of one Ruckig, each axis
# time-optimal on its own (Synchronization.No), so every axis gets the profile it gets alone, bit for bit
# (tests/test_planner_batch.py). Per UAV that is 5 Python calls instead of 15 (the inputs, the calculation
# and the profile list are shared; each axis's phase lengths and jerks are read one call each). Measured per
# UAV (calculation alone, in C++): 0.6 us alone, 0.37 us in 20, 0.42 us in 100, 4.6 us in 400 (ruckig's
# synchronisation step grows with the square of the axes), hence batches of at most this many.
_RUCKIG_BATCH_UAVS = 32

# The s = 0 plan (the acceleration ramp) is within v_max by construction; a computed peak beyond this
# relative slack is a bug, not rounding, and raises.
_FALLBACK_REL_TOL = 1e-9

# Pieces per axis: 2 brake phases, 7 profile phases, the constant-acceleration tail.
_PIECES = 10
# Numbers read per axis from a ruckig Profile (see _profile_row).
_ROW = 18

_RESULT_OK = (ruckig.Result.Working, ruckig.Result.Finished)

# The cube roots of unity as _cubic_roots computes them, as (3, 2) x, y for the compiled speed check.
_UNITY = np.exp(2j * np.pi * np.arange(3) / 3)
_UNITY_XY = np.stack((_UNITY.real, _UNITY.imag), axis=-1)


# ---------------------------------------------------------------------------------------------------
# Piecewise-constant-jerk profiles, evaluated with numpy
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class JerkProfiles:
    """Piecewise-constant-jerk profiles of n plans with D axes, K = _PIECES pieces per axis.

    coef: (n, D, K, 5), per piece [start time (s), position (m), velocity (m/s), acceleration (m/s^2)
    at its start, jerk in it (m/s^3)]. Starts are non-decreasing along K and the first is 0. The last
    piece runs on forever at constant acceleration, as ruckig's at_time continues a finished plan. A time
    falls in the last piece whose start is <= it; zero-length pieces carry the state of their start.
    """

    coef: NDArray[np.float64]

    @classmethod
    def from_rows(cls, rows: NDArray, pos0: NDArray, vel0: NDArray, acc0: NDArray) -> JerkProfiles:
        """rows: (n, D, _ROW) as _profile_row writes them; pos0, vel0, acc0: (n, D) the plans' start.

        The states at the piece starts are integrated here as ruckig integrates them (its
        Profile::integrate per phase, in order), which saves reading three lists per axis from ruckig.
        """
        n, d, _ = rows.shape
        length, jerk = rows[..., :9], rows[..., 9:]
        coef = np.empty((n, d, _PIECES, 5))
        coef[..., 0, 0] = 0.0
        np.cumsum(length, axis=-1, out=coef[..., 1:, 0])
        coef[..., :9, 4] = jerk
        coef[..., 9, 4] = 0.0
        dj = length * jerk
        step = np.empty((n, d, _PIECES))
        step[..., 0], step[..., 1:] = acc0, dj
        np.cumsum(step, axis=-1, out=coef[..., 3])
        a_k = coef[..., :9, 3]
        step[..., 0], step[..., 1:] = vel0, length * (a_k + dj / 2)
        np.cumsum(step, axis=-1, out=coef[..., 2])
        step[..., 0], step[..., 1:] = pos0, length * (coef[..., :9, 2] + length * (a_k / 2 + dj / 6))
        np.cumsum(step, axis=-1, out=coef[..., 1])
        return cls(coef)

    @classmethod
    def from_trajectories(cls, trajectories: Sequence[ruckig.Trajectory]) -> JerkProfiles:
        """Read the single-section profiles of ruckig trajectories (all with the same number of DoFs)."""
        rows, starts = [], []
        for traj in trajectories:
            profiles = traj.profiles[0]
            rows.append([_profile_row(p) for p in profiles])
            first = [p.brake if p.brake.duration > 0.0 else p for p in profiles]
            starts.append([[f.p[0], f.v[0], f.a[0]] for f in first])
        s = np.asarray(starts, dtype=np.float64)
        return cls.from_rows(np.asarray(rows, dtype=np.float64), s[..., 0], s[..., 1], s[..., 2])

    @property
    def start_s(self) -> NDArray[np.float64]:
        """(n, D, K) piece start times."""
        return self.coef[..., 0]

    @property
    def duration_s(self) -> NDArray[np.float64]:
        """(n,) time at which the last axis enters its constant-acceleration tail."""
        return self.coef[:, :, -1, 0].max(axis=1)

    def take(self, rows: NDArray) -> JerkProfiles:
        """The profiles at rows (indices or a mask over n)."""
        return JerkProfiles(self.coef[rows])

    def state(self, times_s: ArrayLike) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """(pos, vel, acc, jerk) at times_s: (T,) shared or (n, T) per plan, all >= 0. Each (n, T, D).

        jerk is that of the piece that runs on from each time.
        """
        return tuple(self._state(times_s))  # type: ignore[return-value]

    def at(self, times_s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """(pos, vel, acc) at times_s: (T,) or (n, T), all >= 0; each (n, T, D)."""
        pos, vel, acc, _ = self._state(times_s)
        return pos, vel, acc

    def _state(self, times_s: ArrayLike) -> NDArray[np.float64]:
        """(4, n, T, D): pos, vel, acc, jerk at times_s (T,) or (n, T)."""
        t = np.asarray(times_s, dtype=np.float64)
        t = t[None, None, :] if t.ndim == 1 else t[:, None, :]  # (n or 1, 1, T)
        later = self.coef[:, :, None, 1:, 0] <= t[..., None]
        return self._evaluate(later.view(np.uint8).sum(axis=-1, dtype=np.intp), t)

    def _evaluate(self, piece: NDArray, t: NDArray) -> NDArray[np.float64]:
        """(4, n, T, D): pos, vel, acc, jerk in piece (n, D, T) at times t (broadcast to (n, D, T))."""
        n, d, k, _ = self.coef.shape
        flat = (np.arange(n * d).reshape(n, d, 1) * k + piece).ravel()
        c = self.coef.reshape(-1, 5)[flat].reshape(*piece.shape, 5)
        tau = t - c[..., 0]
        out = np.empty((4, *piece.shape))
        p0, v0, a0, j = c[..., 1], c[..., 2], c[..., 3], c[..., 4]
        # ruckig's Profile::integrate, term for term, so that the numbers agree with at_time.
        out[0] = p0 + tau * (v0 + tau * (a0 / 2 + tau * j / 6))
        out[1] = v0 + tau * (a0 + tau * j / 2)
        out[2] = a0 + tau * j
        out[3] = j
        return out.transpose(0, 1, 3, 2)

    def peak_speed_mps(self) -> NDArray[np.float64]:
        """(n,) the largest ||v|| over each whole plan, [0, duration] (the constant tail is not counted)."""
        b, vel, acc, jerk = self._cut()
        v, a, j, h = vel[:, :-1], acc[:, :-1], jerk[:, :-1], np.diff(b, axis=1)
        n, p = h.shape
        exact = _piece_peak_speed_sq(
            v.reshape(n * p, -1), a.reshape(n * p, -1), j.reshape(n * p, -1), h.ravel()
        )
        return np.sqrt(np.maximum(exact.reshape(n, p).max(axis=1), (vel[:, -1] ** 2).sum(axis=-1)))

    def speed_within(self, limit_mps: float) -> NDArray[np.bool_]:
        """(n,) whether ||v|| <= limit_mps over each whole plan, [0, duration]: exact, and cheap where clear.

        First a box bound per plan: each axis's largest |v| over the plan (at piece boundaries and where
        its acceleration crosses zero), squares summed. Plans it does not clear are cut at the pieces of
        both axes; on each cut piece v(t) = V + A t + J t^2/2 is a quadratic Bezier curve, inside the
        convex hull of its control points, and the norm is convex, so the largest control-point norm
        bounds it, while its ends and midpoint are points of it. Only plans that neither clears nor
        condemns get the critical points of ||v||^2 on the undecided pieces: the real roots of
        (V + A t + J t^2/2) . (A + J t) = 0.
        """
        limit_sq = limit_mps * limit_mps
        ok = (_axis_speed_bound(self.coef) ** 2).sum(axis=-1) <= limit_sq
        unclear = np.flatnonzero(~ok)
        if not unclear.size:
            return ok
        b, vel, acc, jerk = self.take(unclear)._cut()
        v, a, j, h = vel[:, :-1], acc[:, :-1], jerk[:, :-1], np.diff(b, axis=1)[..., None]
        mid = v + (h / 2) * (a + (h / 4) * j)  # the curve at half the piece
        ctrl = v + (h / 2) * a  # the middle control point
        seen = np.maximum((vel**2).sum(axis=-1).max(axis=1), (mid**2).sum(axis=-1).max(axis=1))
        undecided = ((ctrl**2).sum(axis=-1) > limit_sq) & (seen <= limit_sq)[:, None]
        if undecided.any():
            rows, cols = np.nonzero(undecided)
            exact = _piece_peak_speed_sq(v[rows, cols], a[rows, cols], j[rows, cols], h[rows, cols, 0])
            np.maximum.at(seen, rows, exact)
        ok[unclear] = seen <= limit_sq
        return ok

    def _cut(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """All breakpoints of all axes, sorted, (n, P), and vel, acc, jerk there, each (n, P, D); the jerk
        is that of the piece up to the next breakpoint."""
        n, d, k, _ = self.coef.shape
        starts = self.coef[..., 0].reshape(n, d * k)
        order = np.argsort(starts, axis=1, kind="stable")
        b = np.take_along_axis(starts, order, axis=1)
        # Piece of axis i in force at each breakpoint: how many of its starts came before, less one. In
        # a tie only the last breakpoint of the tie opens a piece of positive length, and it counts all.
        mine = (order // k)[:, None, :] == np.arange(d)[None, :, None]  # (n, D, P)
        piece = np.maximum(np.cumsum(mine, axis=-1) - 1, 0)
        _, vel, acc, jerk = self._evaluate(piece, b[:, None, :])
        return b, vel, acc, jerk


def _profile_row(profile: ruckig.Profile) -> list[float]:
    """One axis of a ruckig Profile as _ROW numbers: the 9 piece lengths (brake t (2), t (7)), then their
    jerks (brake j (2), j (7)). Without a brake pre-profile (the planner never needs one) its numbers
    are zeros, unread; the profile then starts at 0, as ruckig's brake.duration + t_sum does."""
    brake = profile.brake
    if brake.duration > 0.0:
        return [*brake.t, *profile.t, *brake.j, *profile.j]
    return [0.0, 0.0, *profile.t, 0.0, 0.0, *profile.j]


_SOLVERS = threading.local()


def _batch_solver(num_uavs: int) -> tuple[ruckig.Ruckig, ruckig.InputParameter, ruckig.Trajectory]:
    """A Ruckig with its input and trajectory for the 2 num_uavs axes of num_uavs plans: the velocity
    interface, each axis on its own (Synchronization.No: time synchronisation fails on near-identical axes,
    durations 1 ulp apart, "error in step 2"; proportional axes, as from rest or in the acceleration ramp,
    end together anyway), from the box frame's origin to zero acceleration. Made once per size and thread,
    and reused (ruckig's objects must not be shared between threads)."""
    cache = getattr(_SOLVERS, "by_size", None)
    if cache is None:
        cache = _SOLVERS.by_size = {}
    solver = cache.get(num_uavs)
    if solver is None:
        dofs = 2 * num_uavs
        otg, inp, traj = ruckig.Ruckig(dofs), ruckig.InputParameter(dofs), ruckig.Trajectory(dofs)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.synchronization = ruckig.Synchronization.No
        inp.current_position = [0.0] * dofs
        inp.target_acceleration = [0.0] * dofs
        solver = cache[num_uavs] = (otg, inp, traj)
    return solver


def _turning_time(acc: NDArray, jerk: NDArray, length: NDArray) -> NDArray:
    """Time into a constant-jerk piece at which acc + jerk t = 0 where that is inside (0, length), else 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        turn = -acc / jerk
    return np.where((jerk != 0.0) & (turn > 0.0) & (turn < length), turn, 0.0)


def _axis_speed_bound(coef: NDArray) -> NDArray:
    """(n, D) each axis's largest |v| over the whole plan (to the start of its constant tail)."""
    start, vel, acc, jerk = coef[..., 0], coef[..., 2], coef[..., 3], coef[..., 4]
    v, a, j = vel[..., :-1], acc[..., :-1], jerk[..., :-1]
    turn = _turning_time(a, j, np.diff(start, axis=-1))
    extreme = np.abs(v + turn * (a + turn * j / 2))
    return np.maximum(extreme.max(axis=-1), np.abs(vel).max(axis=-1))


def _piece_peak_speed_sq(v: NDArray, a: NDArray, j: NDArray, h: NDArray) -> NDArray:
    """Max of ||v + a t + j t^2/2||^2 over t in [0, h]; v, a, j: (m, D), h: (m,). Returns (m,)."""
    c3 = 0.5 * np.sum(j * j, axis=-1)
    c2 = 1.5 * np.sum(a * j, axis=-1)
    c1 = np.sum(a * a, axis=-1) + np.sum(v * j, axis=-1)
    c0 = np.sum(v * a, axis=-1)
    cand = np.zeros((v.shape[0], 3))
    cubic = c3 > 0.0
    if cubic.any():
        cand[cubic] = _cubic_roots(c3[cubic], c2[cubic], c1[cubic], c0[cubic]).real
    linear = ~cubic & (c1 > 0.0)  # no jerk, so c2 = 0 too
    cand[linear, 0] = -c0[linear] / c1[linear]
    # Real parts of complex roots and clipped roots are points of the interval too: harmless extras.
    t = np.concatenate((np.zeros((v.shape[0], 1)), np.clip(cand, 0.0, h[:, None]), h[:, None]), axis=1)
    t = t[..., None]
    vel = v[:, None, :] + t * (a[:, None, :] + t * j[:, None, :] / 2)
    return np.sum(vel**2, axis=-1).max(axis=1)


def _cubic_roots(c3: NDArray, c2: NDArray, c1: NDArray, c0: NDArray) -> NDArray[np.complex128]:
    """All three roots of c3 x^3 + c2 x^2 + c1 x + c0 (c3 > 0), Cardano's formula, vectorised. (m, 3)."""
    b, c, d = c2 / c3, c1 / c3, c0 / c3
    p = c - b * b / 3
    q = 2 * b**3 / 27 - b * c / 3 + d
    root = np.sqrt((q / 2) ** 2 + (p / 3) ** 3 + 0j)
    w_plus, w_minus = -q / 2 + root, -q / 2 - root
    w = np.where(np.abs(w_plus) >= np.abs(w_minus), w_plus, w_minus)  # the larger: no cancellation
    cube = w ** (1.0 / 3.0)
    turns = cube[:, None] * np.exp(2j * np.pi * np.arange(3) / 3)[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        y = np.where(cube[:, None] == 0, 0.0, turns - p[:, None] / (3 * turns))
    return y - b[:, None] / 3


# ---------------------------------------------------------------------------------------------------
# The admissible set
# ---------------------------------------------------------------------------------------------------


def stopping_velocity_mps(vel_xy_mps: ArrayLike, accel_xy_mps2: ArrayLike, jerk_max_mps3: float) -> NDArray:
    """Velocity at which a jerk-j_max ramp of the acceleration to zero ends: v + a ||a|| / (2 j_max).

    vel_xy_mps, accel_xy_mps2: (..., 2). Returns (..., 2).
    """
    v = np.asarray(vel_xy_mps, dtype=np.float64)
    a = np.asarray(accel_xy_mps2, dtype=np.float64)
    return v + a * np.linalg.norm(a, axis=-1, keepdims=True) / (2.0 * jerk_max_mps3)


def admissible_mask(
    vel_xy_mps: ArrayLike,
    accel_xy_mps2: ArrayLike,
    limits: KinematicLimits,
    rel_tol: float = ADMISSIBLE_REL_TOL,
) -> NDArray[np.bool_]:
    """(...,) whether each state (v, a) lies in the admissible set (see the module docstring).

    vel_xy_mps, accel_xy_mps2: (..., 2).
    """
    v = np.asarray(vel_xy_mps, dtype=np.float64)
    a = np.asarray(accel_xy_mps2, dtype=np.float64)
    v_lim = limits.speed_max_mps * (1.0 + rel_tol)
    return (
        (np.linalg.norm(a, axis=-1) <= limits.accel_max_mps2 * (1.0 + rel_tol))
        & (np.linalg.norm(v, axis=-1) <= v_lim)
        & (np.linalg.norm(stopping_velocity_mps(v, a, limits.jerk_max_mps3), axis=-1) <= v_lim)
    )


# ---------------------------------------------------------------------------------------------------
# The box frame (2-D vectors as complex numbers x + iy: a rotation is a product)
# ---------------------------------------------------------------------------------------------------


def _as_complex(xy: NDArray) -> NDArray[np.complex128]:
    """(..., 2) float -> (...,) complex, without a copy where xy is contiguous."""
    return np.ascontiguousarray(xy, dtype=np.float64).view(np.complex128)[..., 0]


def _as_xy(z: NDArray) -> NDArray[np.float64]:
    """(...,) complex -> (..., 2) float, without a copy where z is contiguous."""
    return np.ascontiguousarray(z)[..., None].view(np.float64)


def _box_frames(
    vel: NDArray, accel0: NDArray, target: NDArray, limits: KinematicLimits
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Per plan a box frame, the plan's input in it, and per-axis limits with ||A|| = a_max (or ||a0||,
    should rounding put a0 past a_max), ||J|| = j_max and |a0_i| <= A_i.

    vel, accel0, target: (m, 2) MEC frame. Returns (turn, box, accel_max, jerk_max): turn (m,) unit
    complex, box = mec * conj(turn); box (m, 3, 2) vel, accel0, target in the box frame; accel_max,
    jerk_max (m, 2).
    """
    a_max = limits.accel_max_mps2
    za, zdv = _as_complex(accel0), _as_complex(target - vel)
    r, dv_norm = np.abs(za), np.abs(zdv)
    # Any frame is correct; the direction only shapes the path. Without a velocity change the plan is
    # about a0 alone (take its direction); with neither, any frame does. The thresholds keep 1/|u| finite.
    has_dv = dv_norm > 1e-12 * limits.speed_max_mps
    has_a = r > 1e-12 * a_max
    u = np.where(has_dv, zdv, np.where(has_a, za, 1.0))
    u = u / np.abs(u)
    q = za * np.conj(u)  # a0 in (u, u-perp)
    x, y = np.abs(q.real), np.abs(q.imag)
    # a0 and -a0, and a0 mirrored in u, fit the same symmetric box: turn the box toward a0's side.
    side = np.where(q.real * q.imag >= 0.0, 1.0, -1.0)
    # a0 may sit a rounding error past a_max; the box grows with it rather than leave a0 outside.
    a_box = np.maximum(a_max, r)
    beta_max = np.where(y > 0.0, np.arctan2(a_box - x, y), 0.5 * np.pi)
    corner_on_dv = beta_max >= _BETA_MIN_RAD
    beta = np.where(corner_on_dv, np.minimum(0.25 * np.pi, beta_max), _BETA_MIN_RAD)
    alpha = np.where(corner_on_dv, beta, np.arctan2(y, x) - _BETA_MIN_RAD)
    turn = u * np.exp(1j * side * alpha)
    shape = np.stack((np.cos(beta), np.sin(beta)), axis=-1)
    box = _as_xy(_as_complex(np.stack((vel, accel0, target), axis=1)) * np.conj(turn)[:, None])
    # Containment holds analytically; the max absorbs rounding, on the very numbers ruckig gets, so
    # ruckig never adds its brake pre-profile (it brakes only for |a0_i| > A_i).
    accel_max = np.maximum(a_box[:, None] * shape, np.abs(box[:, 1]))
    return turn, box, accel_max, limits.jerk_max_mps3 * shape


def _unturn(turn: NDArray, box_xy: NDArray) -> NDArray:
    """Box-frame vectors (m, 3, T, 2) -> MEC frame (3, m, T, 2), for turn (m,)."""
    return _as_xy(_as_complex(box_xy) * turn[:, None, None]).transpose(1, 0, 2, 3)


# ---------------------------------------------------------------------------------------------------
# The slot reference
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SlotReference:
    """One slot's reference for N UAVs, in the MEC frame (x east, y north).

    times_s: (S,) setpoint times from the slot's start, 0, 1/rate, ..., (S-1)/rate.
    pos_xy_m, vel_xy_mps, accel_xy_mps2: (N, S, 2) the reference at those times.
    end_*: (N, 2) the reference at slot_s (the next slot starts from it).
    target_vel_xy_mps: (N, 2) the velocity each plan heads for (after any v_max shrink).
    shrink_scale: (N,) s of the target v_s + s (v_goal - v_s); 1 where the command was planned as given.
    """

    slot_s: float
    times_s: NDArray[np.float64]
    pos_xy_m: NDArray[np.float64]
    vel_xy_mps: NDArray[np.float64]
    accel_xy_mps2: NDArray[np.float64]
    end_pos_xy_m: NDArray[np.float64]
    end_vel_xy_mps: NDArray[np.float64]
    end_accel_xy_mps2: NDArray[np.float64]
    target_vel_xy_mps: NDArray[np.float64]
    shrink_scale: NDArray[np.float64]
    _origin_xy_m: NDArray[np.float64] = field(repr=False)
    _turn: NDArray[np.complex128] = field(repr=False)
    _profiles: JerkProfiles = field(repr=False)

    @classmethod
    def concatenate(cls, parts: Sequence[SlotReference]) -> SlotReference:
        """Several groups' references of the same slot as one, their UAV rows in the order given."""
        if not parts:
            raise ValueError("concatenate needs at least one SlotReference")
        first = parts[0]
        for other in parts[1:]:
            if other.slot_s != first.slot_s or not np.array_equal(other.times_s, first.times_s):
                raise ValueError("concatenate: the references are of different slots or setpoint rates")
        rows = {
            f.name: np.concatenate([getattr(p, f.name) for p in parts])
            for f in fields(cls)
            if f.name not in ("slot_s", "times_s", "_profiles")
        }
        profiles = JerkProfiles(np.concatenate([p._profiles.coef for p in parts]))
        return cls(slot_s=first.slot_s, times_s=first.times_s, _profiles=profiles, **rows)

    def sample(self, times_s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """The exact reference at times_s (T,) from the slot's start, in [0, slot_s].

        Times a rounding error outside (SAMPLE_TIME_REL_TOL * slot_s) are evaluated on the end pieces'
        polynomials, as they are. Returns (pos_xy_m, vel_xy_mps, accel_xy_mps2), each (N, T, 2).
        """
        t = np.asarray(times_s, dtype=np.float64)
        if t.ndim != 1:
            raise ValueError(f"times_s must be 1-D, got shape {t.shape}")
        if not np.all(np.isfinite(t)):
            raise ValueError("times_s holds NaN or infinite values")
        tol = SAMPLE_TIME_REL_TOL * self.slot_s
        if t.size and (t.min() < -tol or t.max() > self.slot_s + tol):
            raise ValueError(f"times_s must lie in [0, slot_s={self.slot_s}], got [{t.min()}, {t.max()}]")
        coef = np.ascontiguousarray(self._profiles.coef)
        states = np.empty((3, coef.shape[0], t.size, coef.shape[1]))
        profile_kernel.evaluate(coef, np.ascontiguousarray(t), states)  # JerkProfiles.at, bit for bit
        pos, vel, acc = _unturn(self._turn, states.transpose(1, 0, 2, 3))
        return self._origin_xy_m[:, None, :] + pos, vel, acc


# ---------------------------------------------------------------------------------------------------
# The planner
# ---------------------------------------------------------------------------------------------------


@dataclass
class _Plans:
    """Plans of m UAVs: turn (m,) box frame, target (m, 2) MEC, profiles (box frame, from the origin),
    and the box-frame state at the setpoint times and slot_s: pos, vel, acc (m, S+1, 2)."""

    turn: NDArray[np.complex128]
    target: NDArray[np.float64]
    profiles: JerkProfiles
    pos: NDArray[np.float64]
    vel: NDArray[np.float64]
    acc: NDArray[np.float64]

    def take(self, rows: NDArray) -> _Plans:
        p = self.profiles.take(rows)
        return _Plans(self.turn[rows], self.target[rows], p, self.pos[rows], self.vel[rows], self.acc[rows])

    def put(self, rows: NDArray, other: _Plans) -> None:
        """Overwrite the plans at rows with other's."""
        for name in ("turn", "target", "pos", "vel", "acc"):
            getattr(self, name)[rows] = getattr(other, name)
        self.profiles.coef[rows] = other.profiles.coef


class JerkLimitedPlanner:
    """Per slot and UAV: acceleration command -> ruckig jerk-limited reference within v_max, a_max, j_max
    (2-D norms). See the module docstring for the construction and the admissible set.

    num_uavs: N, all UAVs of all worlds flattened. slot_s * setpoint_rate_hz must be a whole number.
    """

    #: The array work (box frames, profiles, their evaluation and checks) compiled (profile_kernel), or as
    #: this module's numpy functions, the reference the tests hold it to.
    _compiled = True

    def __init__(
        self, num_uavs: int, limits: KinematicLimits, slot_s: float = 1.0, setpoint_rate_hz: float = 10.0
    ) -> None:
        if isinstance(num_uavs, bool) or not isinstance(num_uavs, int | np.integer) or num_uavs < 1:
            raise ValueError(f"num_uavs = {num_uavs!r}: must be an integer >= 1")
        if not isinstance(limits, KinematicLimits):
            raise ValueError(f"limits = {limits!r}: must be a KinematicLimits")
        for name, value in (("slot_s", slot_s), ("setpoint_rate_hz", setpoint_rate_hz)):
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if not number or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} = {value!r}: must be a finite number > 0")
        per_slot = slot_s * setpoint_rate_hz
        count = round(per_slot)
        if count < 1 or abs(per_slot - count) > 1e-9 * per_slot:
            raise ValueError(
                f"slot_s * setpoint_rate_hz = {slot_s} * {setpoint_rate_hz} = {per_slot}: "
                "must be a whole number (>= 1) of setpoints per slot"
            )
        self.num_uavs = int(num_uavs)
        self.limits = limits
        self.slot_s = float(slot_s)
        self.setpoint_rate_hz = float(setpoint_rate_hz)
        self.setpoints_per_slot = int(count)
        self._times_s = np.arange(count) / self.setpoint_rate_hz
        self._eval_times_s = np.append(self._times_s, self.slot_s)
        self._speed_lim_mps = limits.speed_max_mps * (1.0 + ADMISSIBLE_REL_TOL)
        # Plans are calculated in batches (_solve); one UAV at a time only to name a UAV whose plan fails.
        # The ruckig objects are reused (new ones per plan cost twice the calculation).
        self._otg, self._input, self._trajectory = _batch_solver(1)
        self._pos: NDArray | None = None
        self._vel: NDArray | None = None
        self._acc: NDArray | None = None

    # --- state -------------------------------------------------------------------------------------

    def reset(
        self,
        pos_xy_m: ArrayLike,
        vel_xy_mps: ArrayLike | None = None,
        accel_xy_mps2: ArrayLike | None = None,
    ) -> None:
        """Set the reference state: pos_xy_m (N, 2); vel_xy_mps, accel_xy_mps2 (N, 2) or None for zero.

        Refuses a state outside the admissible set with a ValueError naming the UAV.
        """
        pos = self._checked_xy("pos_xy_m", pos_xy_m)
        vel = np.zeros_like(pos) if vel_xy_mps is None else self._checked_xy("vel_xy_mps", vel_xy_mps)
        acc = (
            np.zeros_like(pos) if accel_xy_mps2 is None else self._checked_xy("accel_xy_mps2", accel_xy_mps2)
        )
        ok = self._admissible(vel, acc)
        if not ok.all():
            m = int(np.flatnonzero(~ok)[0])
            lim = self.limits
            v_s = stopping_velocity_mps(vel[m], acc[m], lim.jerk_max_mps3)
            raise ValueError(
                f"UAV {m}: state outside the admissible set {{||a|| <= a_max, ||v|| <= v_max, "
                f"||v + a||a||/(2 j_max)|| <= v_max}}: v = {vel[m].tolist()} m/s "
                f"(||v|| = {np.linalg.norm(vel[m]):.9g}), a = {acc[m].tolist()} m/s^2 "
                f"(||a|| = {np.linalg.norm(acc[m]):.9g}), stopping speed {np.linalg.norm(v_s):.9g} m/s; "
                f"v_max = {lim.speed_max_mps}, a_max = {lim.accel_max_mps2}, j_max = {lim.jerk_max_mps3}"
            )
        self._pos, self._vel, self._acc = pos, vel, acc

    @property
    def state(self) -> tuple[NDArray, NDArray, NDArray]:
        """Copies of the reference state now: (pos_xy_m, vel_xy_mps, accel_xy_mps2), each (N, 2)."""
        pos, vel, acc = self._require_reset()
        return pos.copy(), vel.copy(), acc.copy()

    def _checked_xy(self, name: str, value: ArrayLike) -> NDArray:
        arr = np.array(value, dtype=np.float64)
        if arr.shape != (self.num_uavs, 2):
            raise ValueError(f"{name} must have shape ({self.num_uavs}, 2), got {arr.shape}")
        bad = ~np.isfinite(arr).all(axis=1)
        if bad.any():
            m = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{name}: UAV {m} has a NaN or infinite value {arr[m].tolist()}")
        return arr

    def _require_reset(self) -> tuple[NDArray, NDArray, NDArray]:
        if self._pos is None or self._vel is None or self._acc is None:
            raise RuntimeError("JerkLimitedPlanner: call reset() before using the reference state")
        return self._pos, self._vel, self._acc

    # --- planning ----------------------------------------------------------------------------------

    def plan_slot(self, accel_cmd_xy_mps2: ArrayLike) -> SlotReference:
        """Plan one slot from the reference state; accel_cmd_xy_mps2: (N, 2), ||a_cmd|| <= a_max.

        Advances the reference state to the plan's state at slot_s.
        """
        pos, vel, acc = self._require_reset()
        cmd = self._checked_xy("accel_cmd_xy_mps2", accel_cmd_xy_mps2)
        norm = np.linalg.norm(cmd, axis=1)
        over = norm > self.limits.accel_max_mps2 * (1.0 + COMMAND_REL_TOL)
        if over.any():
            m = int(np.flatnonzero(over)[0])
            raise ValueError(
                f"accel_cmd_xy_mps2: UAV {m} commands {cmd[m].tolist()} m/s^2, norm {norm[m]:.9g} "
                f"> a_max = {self.limits.accel_max_mps2}"
            )
        plans, scale, p, v, a = self._planned(pos, vel, acc, cmd)
        self._pos, self._vel, self._acc = p[:, -1].copy(), v[:, -1].copy(), a[:, -1].copy()
        return SlotReference(
            slot_s=self.slot_s,
            times_s=self._times_s.copy(),
            pos_xy_m=p[:, :-1],
            vel_xy_mps=v[:, :-1],
            accel_xy_mps2=a[:, :-1],
            end_pos_xy_m=self._pos.copy(),
            end_vel_xy_mps=self._vel.copy(),
            end_accel_xy_mps2=self._acc.copy(),
            target_vel_xy_mps=plans.target,
            shrink_scale=scale,
            _origin_xy_m=pos,
            _turn=plans.turn,
            _profiles=plans.profiles,
        )

    def plan_states(
        self, pos_xy_m: NDArray, vel_xy_mps: NDArray, accel_xy_mps2: NDArray, accel_cmd_xy_mps2: NDArray
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """One slot planned from each of m given states under its command, each (m, 2): the reference at the
        setpoint instants and at slot_s (m, S+1, 2), and its velocity and acceleration at slot_s (m, 2) each.

        What reset(pos, vel, acc) then plan_slot(cmd) compute, number for number, for any m, and the errors they
        raise for values they refuse; without their copies and without a SlotReference: for a caller that plans
        many small batches (the separation guard's predictions). The planner's state is left at the states given,
        as reset leaves it.
        """
        ok = self._admissible(vel_xy_mps, accel_xy_mps2)
        within = np.linalg.norm(accel_cmd_xy_mps2, axis=1) <= self.limits.accel_max_mps2 * (1.0 + COMMAND_REL_TOL)
        if not (ok.all() and within.all() and np.isfinite(pos_xy_m).all()):
            # reset's and plan_slot's own checks say what is wrong.
            checked = JerkLimitedPlanner(len(pos_xy_m), self.limits, self.slot_s, self.setpoint_rate_hz)
            checked.reset(pos_xy_m, vel_xy_mps, accel_xy_mps2)
            checked.plan_slot(accel_cmd_xy_mps2)
        self._pos, self._vel, self._acc = pos_xy_m, vel_xy_mps, accel_xy_mps2
        _, _, p, v, a = self._planned(pos_xy_m, vel_xy_mps, accel_xy_mps2, accel_cmd_xy_mps2)
        return p, v[:, -1], a[:, -1]

    def _planned(
        self, pos: NDArray, vel: NDArray, acc: NDArray, cmd: NDArray
    ) -> tuple[_Plans, NDArray, NDArray, NDArray, NDArray]:
        """plan_slot's planning of m UAVs from (pos, vel, acc) under cmd, each (m, 2): the plans, their shrink
        scales (m,) and the reference at the setpoint instants and slot_s (pos, vel, acc, each (m, S+1, 2))."""
        m = len(vel)
        if self._compiled:
            plans, ok = self._plan_commands(vel, acc, cmd)
            goal = plans.target
        else:
            v_max = self.limits.speed_max_mps
            goal = vel + cmd * self.slot_s
            speed = np.linalg.norm(goal, axis=1)
            goal *= np.where(speed > v_max, v_max / np.where(speed > 0.0, speed, 1.0), 1.0)[:, None]
            plans = self._plan(np.arange(m), vel, acc, goal)
            ok = self._acceptable(plans)
        scale = np.ones(m)
        failed = np.flatnonzero(~ok)
        if failed.size:
            scale[failed] = self._shrink(plans, failed, vel[failed], acc[failed], goal[failed])

        p, v, a = _unturn(plans.turn, np.stack((plans.pos, plans.vel, plans.acc), axis=1))
        return plans, scale, p + pos[:, None, :], v, a

    def _shrink(self, plans: _Plans, rows: NDArray, vel: NDArray, acc: NDArray, goal: NDArray) -> NDArray:
        """Plan the UAVs at rows to v_s + s (goal - v_s) with the largest s on the grid k / _SHRINK_STEPS
        that passes, and write their plans; returns s (m,). s = 0 is the ramp to the stopping velocity,
        within v_max by construction. Every grid point is tried, so the checks need not be monotone in s.
        """
        m, c = rows.size, _SHRINK_STEPS
        anchor = stopping_velocity_mps(vel, acc, self.limits.jerk_max_mps3)
        grid = np.arange(c) / c
        each = np.repeat(np.arange(m), c)
        targets = anchor[each] + np.tile(grid, m)[:, None] * (goal - anchor)[each]
        trial = self._plan(rows[each], vel[each], acc[each], targets)
        ok = self._acceptable(trial).reshape(m, c)
        best = np.where(ok.any(axis=1), c - 1 - np.argmax(ok[:, ::-1], axis=1), 0)
        ramp = np.flatnonzero(best == 0)
        if ramp.size:
            # The ramp passes unless rounding at the rim of the admissible set says otherwise; anything
            # beyond that rounding would be a bug in the construction.
            peak = trial.profiles.take(ramp * c).peak_speed_mps()
            if np.any(peak > self.limits.speed_max_mps * (1.0 + _FALLBACK_REL_TOL)):
                uav = int(rows[ramp[np.argmax(peak)]])
                raise RuntimeError(f"UAV {uav}: the acceleration ramp peaks at {peak.max():.12g} m/s > v_max")
        plans.put(rows, trial.take(np.arange(m) * c + best))
        return grid[best]

    def _admissible(self, vel: NDArray, acc: NDArray) -> NDArray[np.bool_]:
        """(m,) admissible_mask of the states (v, a), (m, 2) each."""
        if not self._compiled:
            return admissible_mask(vel, acc, self.limits)
        lim = self.limits
        ok = np.empty(len(vel), dtype=np.bool_)
        profile_kernel.admissible(
            np.ascontiguousarray(vel, dtype=np.float64),
            np.ascontiguousarray(acc, dtype=np.float64),
            lim.accel_max_mps2 * (1.0 + ADMISSIBLE_REL_TOL),
            lim.speed_max_mps * (1.0 + ADMISSIBLE_REL_TOL),
            lim.jerk_max_mps3,
            ok,
        )
        return ok

    def _acceptable(self, plans: _Plans) -> NDArray[np.bool_]:
        """(m,) the state at slot_s admissible and the whole plan within v_max (norms: any frame does)."""
        ok = self._admissible(plans.vel[:, -1], plans.acc[:, -1])
        if not self._compiled:
            rows = np.flatnonzero(ok)
            if rows.size:
                ok[rows] = plans.profiles.take(rows).speed_within(self._speed_lim_mps)
            return ok
        rows = np.flatnonzero(ok)
        if rows.size:
            within = np.empty(rows.size, dtype=np.bool_)
            limit_sq = self._speed_lim_mps * self._speed_lim_mps
            profile_kernel.speed_within(plans.profiles.coef[rows], limit_sq, _UNITY_XY, within)
            ok[rows] = within
        return ok

    def _plan(self, rows: NDArray, vel: NDArray, acc: NDArray, target: NDArray) -> _Plans:
        """ruckig plans for the UAVs at rows (global indices, for messages); vel, acc, target: (m, 2) MEC.

        Also evaluates each plan at the setpoint times and slot_s.
        """
        m, lim = len(rows), self.limits
        if self._compiled:
            vel, acc, target = (np.ascontiguousarray(x, dtype=np.float64) for x in (vel, acc, target))
            turn_xy, box = np.empty((m, 2)), np.empty((m, 3, 2))
            a_lim, j_lim = np.empty((m, 2)), np.empty((m, 2))
            profile_kernel.box_frames(
                vel, acc, target, lim.accel_max_mps2, lim.speed_max_mps, lim.jerk_max_mps3, _BETA_MIN_RAD,
                turn_xy, box, a_lim, j_lim,
            )  # fmt: skip
            turn = _as_complex(turn_xy)
        else:
            turn, box, a_lim, j_lim = _box_frames(vel, acc, target, lim)
        out = np.empty((m, 2, _ROW))
        for lo in range(0, m, _RUCKIG_BATCH_UAVS):
            part = slice(lo, lo + _RUCKIG_BATCH_UAVS)
            out[part] = self._solve(rows[part], box[part], a_lim[part], j_lim[part], vel[part], acc[part], target[part])
        if not self._compiled:
            profiles = JerkProfiles.from_rows(out, np.zeros_like(box[:, 0]), box[:, 0], box[:, 1])
            pos, v, a = profiles.at(self._eval_times_s)
            return _Plans(turn, target.copy(), profiles, pos, v, a)
        coef = np.empty((m, 2, _PIECES, 5))
        start_vel, start_acc = np.ascontiguousarray(box[:, 0]), np.ascontiguousarray(box[:, 1])
        profile_kernel.from_rows(out, np.zeros((m, 2)), start_vel, start_acc, coef)
        states = np.empty((3, m, self._eval_times_s.size, 2))
        profile_kernel.evaluate(coef, self._eval_times_s, states)
        return _Plans(turn, target.copy(), JerkProfiles(coef), states[0], states[1], states[2])

    def _plan_commands(self, vel: NDArray, acc: NDArray, cmd: NDArray) -> tuple[_Plans, NDArray[np.bool_]]:
        """Compiled: the plans of m UAVs under their commands (m, 2) and whether each is acceptable, as the
        goal, _plan and _acceptable compute them, the array work in two kernel calls around ruckig's."""
        m, lim = len(vel), self.limits
        vel, acc, cmd = (np.ascontiguousarray(x, dtype=np.float64) for x in (vel, acc, cmd))
        goal, turn_xy, a_lim, j_lim = np.empty((m, 2)), np.empty((m, 2)), np.empty((m, 2)), np.empty((m, 2))
        box = np.empty((m, 3, 2))
        profile_kernel.plan_inputs(
            vel, acc, cmd, self.slot_s, lim.accel_max_mps2, lim.speed_max_mps, lim.jerk_max_mps3, _BETA_MIN_RAD,
            goal, turn_xy, box, a_lim, j_lim,
        )  # fmt: skip
        rows = np.arange(m)
        out = np.empty((m, 2, _ROW))
        for lo in range(0, m, _RUCKIG_BATCH_UAVS):
            part = slice(lo, lo + _RUCKIG_BATCH_UAVS)
            out[part] = self._solve(rows[part], box[part], a_lim[part], j_lim[part], vel[part], acc[part], goal[part])
        coef = np.empty((m, 2, _PIECES, 5))
        states = np.empty((3, m, self._eval_times_s.size, 2))
        ok = np.empty(m, dtype=np.bool_)
        profile_kernel.plan_outputs(
            out, box, self._eval_times_s, lim.accel_max_mps2 * (1.0 + ADMISSIBLE_REL_TOL),
            lim.speed_max_mps * (1.0 + ADMISSIBLE_REL_TOL), lim.jerk_max_mps3,
            self._speed_lim_mps * self._speed_lim_mps, _UNITY_XY, coef, states, ok,
        )  # fmt: skip
        # goal is the plans' own target: the shrink overwrites the rows it replans, after reading them.
        return _Plans(_as_complex(turn_xy), goal, JerkProfiles(coef), states[0], states[1], states[2]), ok

    def _solve(
        self, rows: NDArray, box: NDArray, a_lim: NDArray, j_lim: NDArray, vel: NDArray, acc: NDArray, target: NDArray
    ) -> NDArray:
        """(k, 2, _ROW) profile rows (_profile_row) of k <= _RUCKIG_BATCH_UAVS plans, by one ruckig calculation
        (_batch_solver); box (k, 3, 2), a_lim, j_lim (k, 2): the box-frame inputs; the rest as _plan's."""
        k = len(rows)
        otg, inp, traj = _batch_solver(k)
        inp.current_velocity = box[:, 0].ravel().tolist()
        inp.current_acceleration = box[:, 1].ravel().tolist()
        inp.target_velocity = box[:, 2].ravel().tolist()
        inp.max_acceleration = a_lim.ravel().tolist()
        inp.max_jerk = j_lim.ravel().tolist()
        try:
            result = otg.calculate(inp, traj)
        except ruckig.RuckigError:
            result = None
        if result not in _RESULT_OK:
            # One UAV's axes fail the whole calculation: plan them one by one, which names the UAV.
            return self._solve_each(rows, box, a_lim, j_lim, vel, acc, target)
        axes = traj.profiles[0]
        out = np.zeros((2 * k, _ROW))
        out[:, 2:9] = [axis.t for axis in axes]
        out[:, 11:18] = [axis.j for axis in axes]
        # A brake pre-profile (never needed here: a0 lies inside the box) would make an axis last longer than
        # its phases; such an axis is read whole.
        braked = np.flatnonzero(np.asarray(traj.independent_min_durations) != out[:, 2:9].sum(axis=1))
        for d in braked:
            out[d] = _profile_row(axes[d])
        return out.reshape(k, 2, _ROW)

    def _solve_each(
        self, rows: NDArray, box: NDArray, a_lim: NDArray, j_lim: NDArray, vel: NDArray, acc: NDArray, target: NDArray
    ) -> NDArray:
        """What _solve returns, one ruckig calculation per UAV; a failure raises, naming the UAV."""
        inputs = box.tolist()
        a_lim_in, j_lim_in = a_lim.tolist(), j_lim.tolist()
        inp, otg, traj = self._input, self._otg, self._trajectory
        out = []
        for i in range(len(rows)):
            inp.current_velocity, inp.current_acceleration, inp.target_velocity = inputs[i]
            inp.max_acceleration = a_lim_in[i]
            inp.max_jerk = j_lim_in[i]
            try:
                result = otg.calculate(inp, traj)
            except ruckig.RuckigError as exc:
                raise RuntimeError(self._failure(int(rows[i]), vel[i], acc[i], target[i], str(exc))) from exc
            if result not in _RESULT_OK:
                raise RuntimeError(self._failure(int(rows[i]), vel[i], acc[i], target[i], str(result)))
            first, second = traj.profiles[0]
            out.append((_profile_row(first), _profile_row(second)))
        return np.array(out, dtype=np.float64)

    def _failure(self, uav: int, vel: NDArray, acc: NDArray, target: NDArray, why: str) -> str:
        inp = self._input
        pos = self._pos[uav].tolist() if self._pos is not None else None
        return (
            f"ruckig failed for UAV {uav} ({why}): current p = {pos} m, v = {vel.tolist()} m/s, "
            f"a = {acc.tolist()} m/s^2, target v = {target.tolist()} m/s (MEC frame); box-frame input "
            f"v = {list(inp.current_velocity)}, a = {list(inp.current_acceleration)}, "
            f"target v = {list(inp.target_velocity)}, max_acceleration = {list(inp.max_acceleration)}, "
            f"max_jerk = {list(inp.max_jerk)}; limits {self.limits}"
        )
