"""The separation guard: the ground deconflicts the UAVs' acceleration commands so that no pair comes under d_min.

The paper penalises a pair closer than d_min (P_c, eq. 41) but nothing stops it; a mission exported from a
policy that bunches then fails the validator. The guard is the separation counterpart of the geofence
(``uavflight.guidance.fence``): each slot, before the commands reach the backend, it predicts what they do
and backs off those that would bring a pair too close. What the agent commanded is kept for the reward: the
fleet reports where the commands as given would have taken the UAVs (``SlotFlight.unguarded_xy_m``), which
is what the collision penalty scores, and every changed command is counted (``SlotFlight.deconflicted``).

The rule. A UAV cannot stop at once (RUCKIG: a jerk-limited reference needs time and distance to brake
with a_max and j_max), so a pair is judged over the slot *and* the stop after it. The braking command is
``braking_command``: a = -v / delta, its norm capped at a_max (the command whose target velocity is zero,
or as near as a_max allows). For a pair of commands the guard predicts both UAVs' motion over the slot
under them and then under the braking command, slot after slot, until both are at rest, with the geofence
acting as it will, and takes the least distance over all of it: the pair's *value*. A pair's *braking
value* is the value of braking both from now. The commands are accepted when every pair's value is at least

    required = min(d_min + margin, the pair's braking value now).

Where a pair falls short, its two commands are backed off towards braking, c = b + (1 - l / L) (a - b), a the
command, b the braking command, l = 0 .. L (``SeparationParams.backoff_steps``), taking for each short pair
the least total back-off that passes (the faster-closing UAV alone, when that suffices); since that can make
another pair fall short, it repeats until every pair passes. Levels only rise, and a pair both of whose UAVs
brake has its braking value by definition, so the loop ends with every pair passing. Pairs that pass keep
their commands untouched.

Why that is a guarantee. Call a state safe when every pair's braking value is >= d_min. The start is safe
(the UAVs start at rest at least d_min apart, docs/model.md decision 9). From a safe state the accepted
commands keep every pair >= required >= d_min over the slot, and braking after the slot is the same
prediction continued, so the slot ends in a state whose braking values are >= required >= d_min: safe
again. "Feasible" (what a test may draw) is exactly a safe state. The prediction is the backend's own:

* IDEAL (the paper's kinematics, ``IdealMotion``): exact. Every slot end q[n] and every slot's arc
  q + v t + a t^2 / 2 (the arc through the fenced end point where the fence clips, as
  ``missions.ideal_stream`` draws it) keeps every pair >= d_min, to floating-point rounding, whatever the
  policy; the least distance on an arc is found in closed form (``arc_min_distance_m``).
* RUCKIG (``ReferenceMotion``): the prediction runs the geofence and the jerk-limited planner exactly as
  the flight chain runs them, from the reference state the chain plans from (the ground's own plan: no
  GNSS noise in it, unlike the filter's estimate, and what the vehicles track), so the *reference* keeps
  every pair >= d_min + margin (or its braking value, if smaller) at every setpoint instant and slot end,
  and within 0.06 m of that between setpoints (a distance whose second derivative is below
  (2 v_max)^2 / d_min + 2 a_max = 42 m/s^2, sampled every 0.1 s). The flown positions differ from the
  reference by the tracking error (0.56 m at most measured per UAV, docs/performance.md) and the
  validator's fixes by their GNSS noise; the margin covers both (``SeparationParams.margin_m``). Measured
  over six 200-slot episodes of 5 UAVs (a random policy and one that sends every UAV at a_max towards the
  middle of the region, seeds 0-2; tests/test_separation.py flies them): the reference never closer than
  70.00 m, the flown positions (every 10 ms) than 69.76 m (tracking error at most 0.53 m), the fixes
  missions.validate reads than 60.0 m.

Pruning. Predicting a stop takes up to 8 planned slots, so a pair is predicted past the slot only where it
could matter: each UAV's travel while braking to rest from the state the slot ends in is bounded
(``tail_travel_bound_m``), and a pair whose slot keeps it >= d_min + margin and whose end positions are
farther apart than that plus both bounds passes without it; a world with no other pair is done after its
slot. In the other worlds each stop is predicted only as long as it could matter (``predict_stops``: until
its position, widened by what is left of its bound, is farther than d_min + margin from every other UAV's),
which leaves every distance under d_min + margin exact. In IDEAL mode the bound is proven
(``IdealMotion.tail_travel_bound_m``); in RUCKIG mode it is measured (``ReferenceMotion``), so the RUCKIG
guarantee holds as far as that bound does, and every stop the guard predicts is checked against it: one that
travels farther raises.

Not covered: a pair that starts closer than d_min + margin is held at no less than its braking value (it
may part, not close), so in RUCKIG mode its tracking error and fix noise are not covered by the margin.

Two implementations take the same decisions (``SeparationParams.kernel``): this module's array code
(``_Deconfliction``, ``predict_stops``), the reference, and by default the same algorithm with its bookkeeping
compiled (``uavflight.guidance.separation_kernel``): an IDEAL slot in one call, a RUCKIG slot as one call per
predicted slot around ``JerkLimitedPlanner.plan_states``. tests/test_separation_kernel.py holds them together.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from uavflight.checks import require_enum, require_int_at_least, require_nonnegative
from uavflight.guidance import separation_kernel
from uavflight.guidance.fence import FenceMode, FenceParams, fence_command, fence_ideal
from uavflight.guidance.limits import KinematicLimits
from uavflight.guidance.planner import JerkLimitedPlanner, stopping_velocity_mps


class SeparationMode(Enum):
    """PAIRS deconflicts every pair of UAVs of a world; NONE flies the commands as given."""

    PAIRS = "pairs"
    NONE = "none"


class SeparationKernel(Enum):
    """Who computes the guard: the same decisions either way, at different speeds."""

    NUMBA = "numba"  # uavflight.guidance.separation_kernel: the bookkeeping compiled, the IDEAL slot in one call
    NUMPY = "numpy"  # this module's array code (_Deconfliction, predict_stops): the reference implementation


@dataclass(frozen=True)
class SeparationParams:
    mode: SeparationMode = SeparationMode.PAIRS
    # Distance kept beyond d_min. RUCKIG: the flown positions stray from the reference by the tracking error
    # (0.56 m at most per UAV, docs/performance.md) and the validator reads GNSS fixes (sigma 2.1 m per
    # axis, so the difference of two fixes along the line between them has sigma 2.97 m): 20 m less twice
    # the tracking error is 6.3 sigma, under 1e-9 per fix instant, so even a policy holding every pair at
    # the margin for a whole episode (10 pairs x 800 fix instants) fails the check with a chance under 1e-5
    # (measured: the fixes never under 60 m, the module docstring). IDEAL needs none, and keeps it too.
    margin_m: float = 20.0
    # Back-off levels between the command and braking: with 4 the guard keeps three quarters, half or a
    # quarter of what was commanded where that is enough; every level is predicted in the same batch.
    backoff_steps: int = 4
    # The compiled guard takes the reference's decisions (tests/test_separation_kernel.py: the same commands
    # over whole episodes of both flight modes); the numpy one stays for that test and rl.bench's before-and-after.
    kernel: SeparationKernel = SeparationKernel.NUMBA

    def __post_init__(self) -> None:
        require_enum(self, "mode", SeparationMode)
        require_enum(self, "kernel", SeparationKernel)
        require_nonnegative(self, ("margin_m",))
        require_int_at_least(self, "backoff_steps", 1)


#: Speed and acceleration below which a predicted UAV counts as at rest (relative to v_max and a_max):
#: from there on it moves by less than 1e-8 m over any episode.
REST_REL_TOL = 1e-11

#: The most slots a prediction may take to bring a UAV to rest. Braking from any admissible reference state
#: takes at most 7 slots at the default limits (measured over 4,000 random states); reaching this bound
#: means the guarantee cannot be given, which raises.
MAX_PREDICTED_SLOTS = 64

#: (pos, vel, accel), each (r, 2): the state a UAV's motion is predicted from.
State = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


def _norm(xy: NDArray) -> NDArray[np.float64]:
    return np.sqrt(xy[..., 0] ** 2 + xy[..., 1] ** 2)


def braking_command(vel_xy_mps: NDArray, accel_max_mps2: float, slot_s: float) -> NDArray[np.float64]:
    """The command that heads for rest, (N, 2): -v / delta with its norm capped at a_max."""
    v = np.asarray(vel_xy_mps, dtype=np.float64)
    cmd = -v / slot_s
    norm = np.sqrt(cmd[..., 0] ** 2 + cmd[..., 1] ** 2)[..., None]
    return np.where(norm > accel_max_mps2, cmd * (accel_max_mps2 / np.maximum(norm, 1e-300)), cmd)


def backed_off(commands: NDArray, brake: NDArray, level: NDArray, steps: int) -> NDArray[np.float64]:
    """b + (1 - l / L) (a - b) per row: the command a at level 0, the braking command b at level L; (N, 2).

    A convex combination of two vectors of norm <= a_max, so within a_max too."""
    keep = 1.0 - np.asarray(level, dtype=np.float64)[..., None] / steps
    return np.where(np.asarray(level)[..., None] > 0, brake + keep * (commands - brake), commands)


def arc_min_distance_m(
    r0: NDArray, w: NDArray, c: NDArray, slot_s: float, floor_m: float = np.inf
) -> NDArray[np.float64]:
    """min over t in [0, slot_s] of ||r0 + w t + c t^2 / 2||, elementwise over (..., 2) inputs.

    The squared distance is a quartic in t; its critical points are the real roots of the cubic
    (r0 + w t + c t^2 / 2) . (w + c t) = 0, found as eigenvalues of its companion matrix (or from the
    quadratic or linear equation where the cubic term vanishes), and compared with the ends. An arc that
    cannot come within floor_m (||r0|| - ||w|| delta - ||c|| delta^2 / 2 >= floor_m) gets that lower bound
    instead, which is >= floor_m as the minimum is.
    """
    r0, w, c = (np.asarray(x, dtype=np.float64) for x in (r0, w, c))
    shape = np.broadcast_shapes(r0.shape, w.shape, c.shape)[:-1]
    r0, w, c = (np.broadcast_to(x, (*shape, 2)).reshape(-1, 2) for x in (r0, w, c))
    lower = _norm(r0) - _norm(w) * slot_s - 0.5 * _norm(c) * slot_s * slot_s
    near = np.flatnonzero(lower < floor_m)
    out = lower.copy()
    if near.size:
        out[near] = _arc_min_exact(r0[near], w[near], c[near], slot_s)
    return out.reshape(shape)


def _arc_min_exact(r0: NDArray, w: NDArray, c: NDArray, slot_s: float) -> NDArray[np.float64]:
    """arc_min_distance_m for rows (n, 2), exactly."""
    a0 = np.einsum("ij,ij->i", r0, w)
    a1 = np.einsum("ij,ij->i", w, w) + np.einsum("ij,ij->i", r0, c)
    a2 = 1.5 * np.einsum("ij,ij->i", w, c)
    a3 = 0.5 * np.einsum("ij,ij->i", c, c)
    d = slot_s
    scale = np.abs(a0) + np.abs(a1) * d + np.abs(a2) * d * d + a3 * d**3
    cubic = a3 * d**3 > 1e-12 * scale
    roots = np.full((r0.shape[0], 3), np.nan)
    rows = np.flatnonzero(cubic)
    if rows.size:
        companion = np.zeros((rows.size, 3, 3))
        companion[:, 1, 0] = companion[:, 2, 1] = 1.0
        companion[:, 0, 0] = -a2[rows] / a3[rows]
        companion[:, 0, 1] = -a1[rows] / a3[rows]
        companion[:, 0, 2] = -a0[rows] / a3[rows]
        eig = np.linalg.eigvals(companion)
        real = np.abs(eig.imag) <= 1e-9 * (1.0 + np.abs(eig.real))
        roots[rows] = np.where(real, eig.real, np.nan)
    rows = np.flatnonzero(~cubic)
    if rows.size:
        q2, q1, q0 = a2[rows], a1[rows], a0[rows]
        quad = np.abs(q2) * d * d > 1e-12 * (np.abs(q1) * d + np.abs(q0))
        disc = q1 * q1 - 4.0 * q2 * q0
        # np.where evaluates both branches: a near-zero q2 where quad is False may overflow, and is not taken.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            sq = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
            roots[rows, 0] = np.where(quad, (-q1 + sq) / (2.0 * q2), np.where(q1 != 0.0, -q0 / q1, np.nan))
            roots[rows, 1] = np.where(quad, (-q1 - sq) / (2.0 * q2), np.nan)
    t = np.concatenate((np.zeros((r0.shape[0], 1)), np.full((r0.shape[0], 1), d), roots), axis=1)
    t = np.clip(np.where(np.isfinite(t), t, 0.0), 0.0, d)  # a clipped or absent root is one more end point
    pos = r0[:, None, :] + w[:, None, :] * t[..., None] + 0.5 * c[:, None, :] * (t * t)[..., None]
    return np.sqrt(np.min(pos[..., 0] ** 2 + pos[..., 1] ** 2, axis=1))


class MotionModel(Protocol):
    """How the UAVs move under commands, as the guard predicts it (one row per UAV).

    A track is (r, T, D): what a UAV does over consecutive slots; two tracks of the same length are compared
    by pair_min_distance_m. ``rest_track`` is a UAV standing still, which pads a track that has ended.
    """

    slot_s: float
    limits: KinematicLimits

    def first_slot(self, state: State, commands: NDArray) -> tuple[NDArray[np.float64], State]:
        """One slot flown from the state under the commands: its track (r, T1, D), and the state at its end."""
        ...

    def rest_track(self, pos_xy_m: NDArray, length: int) -> NDArray[np.float64]:
        """(r, length, D): UAVs standing still at pos_xy_m (r, 2)."""
        ...

    def tail_travel_bound_m(self, state: State) -> NDArray[np.float64]:
        """(r,) an upper bound on how far each UAV travels while braking from the state to rest."""
        ...

    def pair_min_distance_m(self, a: NDArray, b: NDArray, floor_m: float = np.inf) -> NDArray[np.float64]:
        """(P,): least distance between two tracks (P, T, D) of the same length; exact where below floor_m,
        at or above floor_m where the least distance is."""
        ...


def at_rest(state: State, limits: KinematicLimits) -> NDArray[np.bool_]:
    """(r,) whether each UAV's speed and acceleration are below REST_REL_TOL of v_max and a_max."""
    return (_norm(state[1]) <= REST_REL_TOL * limits.speed_max_mps) & (
        _norm(state[2]) <= REST_REL_TOL * limits.accel_max_mps2
    )


class IdealMotion:
    """The paper's kinematics with the geofence (``uavflight.fleet.ideal``), predicted exactly.

    A track holds one row (q0, v0, a) (D = 6) per slot, the slot's arc q0 + v0 t + a t^2 / 2, a recovered
    from the fenced end point as missions.ideal_stream does (the command itself where the fence does not
    clip). The state's acceleration is not used (the paper's acceleration is the slot's command).
    """

    def __init__(self, limits: KinematicLimits, slot_s: float, fence: FenceParams) -> None:
        self.limits, self.slot_s, self.fence = limits, slot_s, fence

    def first_slot(self, state: State, commands: NDArray) -> tuple[NDArray[np.float64], State]:
        d, lim = self.slot_s, self.limits
        q, v, a = state[0], state[1], np.asarray(commands, dtype=np.float64)
        q1 = q + v * d + 0.5 * a * d * d
        v1 = v + a * d
        speed = _norm(v1)[:, None]
        v1 = np.where(speed > lim.speed_max_mps, v1 * (lim.speed_max_mps / np.maximum(speed, 1e-300)), v1)
        if self.fence.mode is FenceMode.REGION:
            q1, v1, _ = fence_ideal(q1, v1, lim.region_size_m)
        arc = np.concatenate((q, v, 2.0 * (q1 - q - v * d) / (d * d)), axis=1)
        return arc[:, None, :], (q1, v1, np.zeros_like(v1))

    def rest_track(self, pos_xy_m: NDArray, length: int) -> NDArray[np.float64]:
        row = np.concatenate((pos_xy_m, np.zeros((pos_xy_m.shape[0], 4))), axis=1)
        return np.repeat(row[:, None, :], length, axis=1)

    def tail_travel_bound_m(self, state: State) -> NDArray[np.float64]:
        """u delta + u^2 / (2 a_max), u the speed: braking takes u down by a_max delta a slot, the slot from
        speed u_k covers at most u_k delta, and the fence's projection into the region (convex, holding the
        start) only shortens a step. Proven, and checked on every stop the guard predicts."""
        u = _norm(state[1])
        return u * self.slot_s + u * u / (2.0 * self.limits.accel_max_mps2)

    def pair_min_distance_m(self, a: NDArray, b: NDArray, floor_m: float = np.inf) -> NDArray[np.float64]:
        diff = a - b
        return arc_min_distance_m(diff[..., 0:2], diff[..., 2:4], diff[..., 4:6], self.slot_s, floor_m).min(axis=1)


class ReferenceMotion:
    """The RUCKIG reference: the geofence and the jerk-limited planner run as ``uavflight.fleet.chain`` runs
    them, from the reference state (pos, vel, accel) the chain plans from.

    A track is the reference's positions (D = 2) at the slots' setpoint instants and ends (a slot's end and
    the next slot's start are the same point, held twice).
    """

    def __init__(self, limits: KinematicLimits, slot_s: float, setpoint_rate_hz: float, fence: FenceParams) -> None:
        self.limits, self.slot_s, self.setpoint_rate_hz, self.fence = limits, slot_s, setpoint_rate_hz, fence
        # One planner per batch size, reset for each prediction: making one costs as much as planning a slot.
        self._planners: dict[int, JerkLimitedPlanner] = {}

    def first_slot(self, state: State, commands: NDArray) -> tuple[NDArray[np.float64], State]:
        lim, d = self.limits, self.slot_s
        rows = state[0].shape[0]
        planner = self._planners.get(rows)
        if planner is None:
            planner = self._planners[rows] = JerkLimitedPlanner(rows, lim, d, self.setpoint_rate_hz)
        planner.reset(*state)
        cmd = np.asarray(commands, dtype=np.float64)
        if self.fence.mode is FenceMode.REGION:
            cmd, _ = fence_command(*state, cmd, d, lim.region_size_m, lim.accel_max_mps2, lim.jerk_max_mps3, self.fence)
        ref = planner.plan_slot(cmd)
        points = np.concatenate((ref.pos_xy_m, ref.end_pos_xy_m[:, None, :]), axis=1)
        return points, (ref.end_pos_xy_m, ref.end_vel_xy_mps, ref.end_accel_xy_mps2)

    def rest_track(self, pos_xy_m: NDArray, length: int) -> NDArray[np.float64]:
        return np.repeat(pos_xy_m[:, None, :], length, axis=1)

    def tail_travel_bound_m(self, state: State) -> NDArray[np.float64]:
        """w (|a| + a_max) / j_max + w^2 / a_max + w delta, w the larger of the speed and the stopping speed
        (v + a |a| / (2 j_max)): the time to turn the acceleration round at j_max at up to w, then braking at
        a_max / 2 (the braking command's target runs a_max delta ahead of the reference, which therefore does
        not hold a_max), and one slot of lag. Measured, not proven: over random admissible states at the
        default limits and at others (v_max 10 to 30 m/s, a_max 2 to 8 m/s^2, j_max 2 to 20 m/s^3, slots of
        0.5 to 2 s) no stop travels more than 0.7 of it (tests/test_separation.py), and every stop the guard
        predicts is checked against it."""
        lim = self.limits
        vel, acc = state[1], state[2]
        w = np.maximum(_norm(vel), _norm(stopping_velocity_mps(vel, acc, lim.jerk_max_mps3)))
        swing = (_norm(acc) + lim.accel_max_mps2) / lim.jerk_max_mps3
        return w * swing + w * w / lim.accel_max_mps2 + w * self.slot_s

    def pair_min_distance_m(self, a: NDArray, b: NDArray, floor_m: float = np.inf) -> NDArray[np.float64]:
        return _norm(a - b).min(axis=1)


def _padded(tracks: NDArray, length: int) -> NDArray:
    """tracks (..., T, D) made `length` long by repeating the last entry (the UAV at rest)."""
    extra = length - tracks.shape[-2]
    if extra <= 0:
        return tracks
    return np.concatenate((tracks, np.repeat(tracks[..., -1:, :], extra, axis=-2)), axis=-2)


def _other_uavs(world: NDArray, uav: NDArray) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Every ordered pair (e, f) of entries of the same world and different UAVs, as two index arrays; built
    world by world, so its size is the sum of the squares of the worlds' entry counts, not the square of all."""
    order = np.argsort(world, kind="stable")
    _, start, count = np.unique(world[order], return_index=True, return_counts=True)
    each = np.repeat(count, count)  # per entry (in order), its world's entry count
    first = np.repeat(order, each)
    base = np.repeat(np.repeat(start, count), each)
    offset = np.arange(first.size) - np.repeat(np.cumsum(each) - each, each)
    second = order[base + offset]
    keep = uav[first] != uav[second]
    return first[keep], second[keep]


def predict_stops(
    motion: MotionModel, state: State, world: NDArray, uav: NDArray, threshold_m: float
) -> NDArray[np.float64]:
    """The tracks (E, T, D) of E UAV motions braking from their states until at rest, world[e] and uav[e]
    naming each one's world and UAV (one UAV may have several, e.g. its back-off levels).

    A motion stops being predicted (it is padded with a UAV standing where it is) once nothing it could
    still do can matter: every braking motion lies within a disc, its position with the bound on what is
    left of its stop (``tail_travel_bound_m``; radius 0 at rest, and the disc it had when it stopped being
    predicted), and a motion whose disc is more than threshold_m from the disc of every other UAV's motion
    of its world keeps more than threshold_m from them whatever it does next, and so does the UAV standing
    where it is. Distances under threshold_m come out exact; those at or above it come out at or above it.
    Raises where a stop travels beyond its bound or does not come to rest within MAX_PREDICTED_SLOTS.
    """
    lim = motion.limits
    p, v, a = (x.copy() for x in state)
    start = p.copy()
    bound0 = motion.tail_travel_bound_m(state)
    centre, radius = p.copy(), np.where(at_rest(state, lim), 0.0, bound0)
    first, second = _other_uavs(world, uav)
    moving = ~at_rest(state, lim)
    blocks = [motion.rest_track(p, 1)]
    for _ in range(MAX_PREDICTED_SLOTS):
        gap = _norm(centre[first] - centre[second]) - radius[first] - radius[second]
        moving &= np.bincount(first[gap < threshold_m], minlength=moving.size) > 0
        idx = np.flatnonzero(moving)
        if idx.size == 0:
            break
        sub = (p[idx], v[idx], a[idx])
        track, end = motion.first_slot(sub, braking_command(sub[1], lim.accel_max_mps2, motion.slot_s))
        block = motion.rest_track(p, track.shape[1])
        block[idx] = track
        blocks.append(block)
        p[idx], v[idx], a[idx] = end
        rested = at_rest(end, lim)
        moving[idx[rested]] = False
        centre[idx] = end[0]
        radius[idx] = np.where(rested, 0.0, motion.tail_travel_bound_m(end))
    else:
        raise _still_moving(int(moving.sum()))
    tracks = np.concatenate(blocks, axis=1)
    travel = _norm(tracks[..., :2] - start[:, None, :]).max(axis=1)
    over = np.flatnonzero(travel > bound0 * (1.0 + 1e-9) + 1e-9)
    if over.size:
        k = int(over[0])
        raise _beyond_bound(float(travel[k]), float(bound0[k]), state[1][k].tolist(), state[2][k].tolist())
    return tracks


def _still_moving(count: int) -> RuntimeError:
    return RuntimeError(
        f"separation guard: {count} UAV(s) still moving after braking for {MAX_PREDICTED_SLOTS} "
        "predicted slots; the separation cannot be guaranteed (a bug: braking stops any admissible state "
        "within a few slots)"
    )


def _beyond_bound(travel_m: float, bound_m: float, vel: list[float], accel: list[float]) -> RuntimeError:
    return RuntimeError(
        f"separation guard: a predicted stop travels {travel_m:.6g} m, beyond its bound {bound_m:.6g} m, "
        f"from v = {vel} m/s, a = {accel} m/s^2; the pairs judged by that bound are not guaranteed (a bug in the "
        "bound)"
    )


def _no_backoff() -> RuntimeError:
    return RuntimeError("separation guard: no back-off passes a pair that falls short (a bug)")


class SeparationGuard:
    """The guard of the module docstring for B worlds of M UAVs (rows world-major); pairs are within a world."""

    def __init__(
        self,
        num_worlds: int,
        num_uavs: int,
        params: SeparationParams,
        limits: KinematicLimits,
        slot_s: float,
        motion: MotionModel,
    ) -> None:
        self.params, self.limits, self.slot_s, self.motion = params, limits, slot_s, motion
        self.num_worlds, self.num_uavs = num_worlds, num_uavs
        first, second = np.triu_indices(num_uavs, k=1)
        base = (np.arange(num_worlds) * num_uavs)[:, None]
        self._i = (base + first).ravel()
        self._j = (base + second).ravel()
        # The compiled guard knows the fleet's two motions; any other MotionModel runs the reference.
        self._compiled: _CompiledIdeal | _CompiledReference | None = None
        if params.kernel is SeparationKernel.NUMBA and self.active:
            if type(motion) is IdealMotion:
                self._compiled = _CompiledIdeal(self)
            elif type(motion) is ReferenceMotion:
                self._compiled = _CompiledReference(self, motion)

    @property
    def kernel_parameters(self) -> NDArray[np.float64]:
        """separation_kernel's parameter vector for this guard (its motion an IdealMotion or ReferenceMotion)."""
        lim, fence = self.limits, self.motion.fence  # type: ignore[attr-defined]
        k, motion = separation_kernel, self.motion
        # A slot's rows: one arc; or the reference at the setpoint instants and the slot's end (JerkLimitedPlanner's).
        ideal = type(motion) is IdealMotion
        rows = 1 if ideal else round(self.slot_s * motion.setpoint_rate_hz) + 1  # type: ignore[attr-defined]
        return k.parameter_vector(
            k.KIND_IDEAL if ideal else k.KIND_REFERENCE, rows, self.slot_s, lim.speed_max_mps, lim.accel_max_mps2,
            lim.jerk_max_mps3, lim.region_size_m,
            fence.mode is FenceMode.REGION, self.threshold_m, REST_REL_TOL, fence.brake_accel_frac, fence.margin_m,
        )  # fmt: skip

    @property
    def active(self) -> bool:
        """Whether the guard can change anything: on, with pairs, and a separation to keep."""
        return self.params.mode is SeparationMode.PAIRS and self._i.size > 0 and self.limits.separation_min_m > 0

    @property
    def threshold_m(self) -> float:
        """d_min + margin."""
        return self.limits.separation_min_m + self.params.margin_m

    def deconflict(
        self, pos_xy_m: NDArray, vel_xy_mps: NDArray, accel_xy_mps2: NDArray, commands: NDArray
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """The commands to fly (n, 2) and which of them were changed (n,), from the state the commands act
        on (IDEAL: the UAVs' own; RUCKIG: the reference state) and the commanded accelerations (n, 2)."""
        commands = np.asarray(commands, dtype=np.float64)
        n = commands.shape[0]
        if not self.active:
            return commands, np.zeros(n, dtype=bool)
        state = tuple(np.asarray(x, dtype=np.float64) for x in (pos_xy_m, vel_xy_mps, accel_xy_mps2))
        if self._compiled is not None:
            return self._compiled.solve(state, commands)
        return _Deconfliction(self, state, commands).solve()


class _Deconfliction:
    """One slot's deconfliction (SeparationGuard.deconflict).

    Tracks are predicted world by world, in batches that hold every motion a batch's motions will be
    compared with (predict_stops drops a motion once it is far from all of them): first every UAV of a world
    with a close pair at its command (level 0), then, where a pair falls under the threshold, those UAVs at
    every back-off level with the world's other UAVs at level 0 again.
    """

    def __init__(self, guard: SeparationGuard, state: State, commands: NDArray) -> None:
        self.guard, self.motion, self.state, self.commands = guard, guard.motion, state, commands
        self.steps = guard.params.backoff_steps
        n = commands.shape[0]
        self.brake = braking_command(state[1], guard.limits.accel_max_mps2, guard.slot_s)
        self.level = np.zeros(n, dtype=np.intp)
        self.levelled = np.zeros(n, dtype=bool)  # predicted at every level, not only at its command
        self.slot, self.end = self.motion.first_slot(state, commands)
        self.store = np.zeros((self.steps + 1, n, *self.slot.shape[1:]))  # store[l, k]: UAV k's track at level l

    def solve(self) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        g, motion, m = self.guard, self.motion, self.guard.num_uavs
        i, j, threshold = g._i, g._j, g.threshold_m
        # A pair passes as commanded, without predicting its stops, where its slot keeps it at the threshold
        # and its end positions are farther apart than that plus both stops' bounds.
        bound = motion.tail_travel_bound_m(self.end)
        gap = _norm(self.end[0][i] - self.end[0][j]) - bound[i] - bound[j]
        close = (motion.pair_min_distance_m(self.slot[i], self.slot[j], threshold) < threshold) | (gap < threshold)
        if close.any():
            worlds = np.unique(i[close] // m)
            self._predict(worlds)
            self._settle(np.flatnonzero(np.isin(i // m, worlds)), threshold)
        applied = backed_off(self.commands, self.brake, self.level, self.steps)
        return applied, np.any(applied != self.commands, axis=1)

    def _predict(self, worlds: NDArray) -> None:
        """The worlds' tracks, in one batch: levelled UAVs at every level, the others at level 0."""
        steps, m = self.steps, self.guard.num_uavs
        rows = (worlds[:, None] * m + np.arange(m)).ravel()
        up = rows[self.levelled[rows]]
        levels = np.repeat(np.arange(1, steps + 1), up.size)
        each = np.tile(up, steps)
        slot, end = self.slot[rows], tuple(x[rows] for x in self.end)
        if each.size:
            more, more_end = self.motion.first_slot(
                tuple(x[each] for x in self.state), backed_off(self.commands[each], self.brake[each], levels, steps)
            )
            slot = np.concatenate((slot, more))
            end = tuple(np.concatenate((x, y)) for x, y in zip(end, more_end, strict=True))
        entries = np.concatenate((rows, each))
        stops = predict_stops(self.motion, end, entries // m, entries, self.guard.threshold_m)
        tracks = np.concatenate((slot, stops), axis=1)
        length = max(self.store.shape[2], tracks.shape[1])
        self.store = _padded(self.store, length)
        self.store[np.concatenate((np.zeros(rows.size, dtype=np.intp), levels)), entries] = _padded(tracks, length)

    def _settle(self, judged: NDArray, threshold: float) -> None:
        """Raise the levels until every judged pair passes (the module docstring's loop)."""
        motion, steps, m = self.motion, self.steps, self.guard.num_uavs
        i, j = self.guard._i[judged], self.guard._j[judged]
        while True:
            store = self.store
            value = motion.pair_min_distance_m(store[self.level[i], i], store[self.level[j], j], threshold)
            low = np.flatnonzero(value < threshold)
            if low.size == 0:
                return
            rows = np.union1d(i[low], j[low])
            if not self.levelled[rows].all():
                # Those pairs' UAVs at every level: their worlds again, in one batch.
                self.levelled[rows] = True
                self._predict(np.unique(rows // m))
                continue
            braking_value = motion.pair_min_distance_m(store[steps, i[low]], store[steps, j[low]], threshold)
            required = np.minimum(threshold, braking_value)
            short = value[low] < required
            if not short.any():
                return
            before = self.level.copy()
            self._raise_levels(i[low[short]], j[low[short]], required[short])
            if np.array_equal(before, self.level):  # a short pair always has a back-off that passes
                raise _no_backoff()

    def _raise_levels(self, i: NDArray, j: NDArray, required: NDArray) -> None:
        """Raise the levels of the pairs (i, j) that fall short: for each, of every combination of levels at
        or above its present ones, the least total back-off that passes, the larger distance among equals
        (both braking always passes)."""
        steps, store = self.steps, self.store
        la, lb = self.level[i][:, None], self.level[j][:, None]
        grid = np.arange(steps + 1)
        ga = np.broadcast_to(np.repeat(grid, steps + 1), (i.size, (steps + 1) ** 2))
        gb = np.broadcast_to(np.tile(grid, steps + 1), ga.shape)
        ii, jj = np.broadcast_to(i[:, None], ga.shape), np.broadcast_to(j[:, None], ga.shape)
        one = store.shape[2:]
        threshold = self.guard.threshold_m
        dist = self.motion.pair_min_distance_m(
            store[ga, ii].reshape(-1, *one), store[gb, jj].reshape(-1, *one), threshold
        )
        dist = dist.reshape(ga.shape)
        both_brake = (ga == steps) & (gb == steps)
        passes = (ga >= la) & (gb >= lb) & ((dist >= required[:, None]) | both_brake)
        cost = np.where(passes, (ga - la) + (gb - lb), np.iinfo(np.intp).max)
        best = cost == cost.min(axis=1, keepdims=True)
        choice = np.argmax(np.where(best, dist, -np.inf), axis=1)
        rows = np.arange(i.size)
        np.maximum.at(self.level, i, ga[rows, choice])
        np.maximum.at(self.level, j, gb[rows, choice])


# --- the compiled guard (SeparationKernel.NUMBA): the reference's algorithm, its bookkeeping in separation_kernel ---

#: Stop slots a track has room for at first; the store grows when a prediction takes more (braking takes at
#: most 7 at the default limits, MAX_PREDICTED_SLOTS at most).
_FIRST_STOP_SLOTS = 8


class _CompiledIdeal:
    """SeparationGuard.deconflict with IdealMotion: the whole slot in one call (separation_kernel.deconflict_ideal)."""

    def __init__(self, guard: SeparationGuard) -> None:
        self.guard, self.cfg = guard, guard.kernel_parameters
        n, steps = guard.num_worlds * guard.num_uavs, guard.params.backoff_steps
        self.store = np.empty((steps + 1, n, 2 + _FIRST_STOP_SLOTS, 6))
        self.length = np.zeros(guard.num_worlds, dtype=np.int64)
        self.info = np.zeros(6)

    def solve(self, state: State, commands: NDArray) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        k, g = separation_kernel, self.guard
        commands = np.ascontiguousarray(commands)
        n = commands.shape[0]
        start = np.zeros((n, 6))  # the paper's acceleration is the slot's command: none in the state
        start[:, 0:2], start[:, 2:4] = state[0], state[1]
        applied, changed = np.empty((n, 2)), np.empty(n, dtype=np.bool_)
        while True:
            code = k.deconflict_ideal(
                start, commands, g.num_uavs, g.params.backoff_steps, MAX_PREDICTED_SLOTS, self.cfg, self.store,
                self.length, applied, changed, self.info,
            )  # fmt: skip
            if code != k.NEED_ROWS:
                break
            shape = self.store.shape
            self.store = np.empty((*shape[:2], 2 + 2 * (shape[2] - 2), shape[3]))
        _raise_for(code, self.info)
        return applied, changed


class _CompiledReference:
    """SeparationGuard.deconflict with ReferenceMotion: the reference's predictions, each predicted slot of
    a batch planned by one JerkLimitedPlanner.plan_states call (the numbers and errors of ReferenceMotion's
    planner reset and plan_slot, without their copies) and handed to one separation_kernel call that writes
    the tracks, prunes and gathers the next slot's fenced braking commands."""

    def __init__(self, guard: SeparationGuard, motion: ReferenceMotion) -> None:
        self.guard, self.motion, self.cfg = guard, motion, guard.kernel_parameters
        self.planner = JerkLimitedPlanner(1, motion.limits, motion.slot_s, motion.setpoint_rate_hz)
        self.block = self.planner.setpoints_per_slot + 1  # a slot's points: the setpoint instants and its end
        n, steps = guard.num_worlds * guard.num_uavs, guard.params.backoff_steps
        self.store = np.empty((steps + 1, n, self._rows(_FIRST_STOP_SLOTS), 2))
        self.length = np.zeros(guard.num_worlds, dtype=np.int64)

    def _rows(self, stop_slots: int) -> int:
        return self.block + 1 + stop_slots * self.block

    def solve(self, state: State, commands: NDArray) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        k, g = separation_kernel, self.guard
        pos, vel, acc = (np.ascontiguousarray(x) for x in state)
        commands = np.ascontiguousarray(commands)
        n, steps = commands.shape[0], g.params.backoff_steps
        fenced = commands
        if self.motion.fence.mode is FenceMode.REGION:
            fenced = np.empty((n, 2))
            k.fence_commands(pos, vel, acc, commands, self.cfg, fenced)
        start = np.concatenate((pos, vel, acc), axis=1)
        slot, end = self._plan(start, fenced)
        self.store[0, :, : self.block] = slot
        close = np.empty(g.num_worlds, dtype=np.bool_)
        if not k.close_worlds(self.store, end, g.num_uavs, self.cfg, close):
            return commands, np.zeros(n, dtype=np.bool_)
        brake = np.empty((n, 2))
        k.braking_commands(start[:, 2:4], self.cfg, brake)
        level, levelled = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.bool_)
        self._predict(close, levelled, start, commands, brake, slot, end)
        batch = np.empty(g.num_worlds, dtype=np.bool_)
        while True:
            turn = k.settle_step(self.store, self.length, level, levelled, close, g.num_uavs, steps, self.cfg, batch)
            if turn == k.SETTLED:
                break
            if turn == k.NO_BACKOFF:
                raise _no_backoff()
            if turn == k.PREDICT:
                self._predict(batch, levelled, start, commands, brake, slot, end)
        applied, changed = np.empty((n, 2)), np.empty(n, dtype=np.bool_)
        k.apply_levels(commands, brake, level, steps, applied, changed)
        return applied, changed

    def _predict(
        self, batch: NDArray, levelled: NDArray, start: NDArray, commands: NDArray, brake: NDArray, slot: NDArray,
        end: NDArray,
    ) -> None:  # fmt: skip
        """_Deconfliction._predict of the batch worlds: their tracks into the store, their lengths set."""
        k, g, block = separation_kernel, self.guard, self.block
        steps = g.params.backoff_steps
        size = k.batch_size(batch, levelled, g.num_uavs, steps)
        entry = np.empty((size, 4), dtype=np.int64)
        todo, cmd = np.empty((size, 6)), np.empty((size, 2))
        more = k.batch_entries(batch, levelled, g.num_uavs, steps, entry, start, commands, brake, self.cfg, todo, cmd)
        slot_more, end_more = np.empty((0, block, 2)), np.empty((0, 6))
        if more:
            slot_more, end_more = self._plan(todo[:more], cmd[:more])
        state, initial = np.empty((size, 6)), np.empty((size, 6))
        bound0, radius, moving = np.empty(size), np.empty(size), np.empty(size, dtype=np.bool_)
        count = k.stops_begin(
            self.store, entry, slot, end, slot_more, end_more, self.cfg, state, initial, bound0, radius, moving, todo,
            cmd,
        )  # fmt: skip
        counts = np.zeros(2, dtype=np.int64)
        slots = 0
        while count:
            if self._rows(slots + 1) > self.store.shape[2]:
                grown = np.empty((*self.store.shape[:2], self._rows(2 * slots), 2))
                grown[:, :, : self.store.shape[2]] = self.store
                self.store = grown
            points, ends = self._plan(todo[:count], cmd[:count])
            k.stops_step(
                self.store, entry, state, radius, moving, points, ends, self._rows(slots), self.cfg, todo, cmd, counts
            )  # fmt: skip
            count = int(counts[1])
            slots += 1
            if slots == MAX_PREDICTED_SLOTS:
                raise _still_moving(int(counts[0]))
        rows = self._rows(slots)
        self.length[batch] = rows
        travel = np.zeros(1)
        worst = k.stops_end(self.store, entry, initial, bound0, rows, self.cfg, travel)
        if worst >= 0:
            state0 = initial[worst]
            raise _beyond_bound(float(travel[0]), float(bound0[worst]), state0[2:4].tolist(), state0[4:6].tolist())

    def _plan(self, todo: NDArray, cmd: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One slot planned from the states todo (K, 6) under the commands (K, 2): its points (K, S+1, 2) and the
        states it ends in (K, 6)."""
        points, end_vel, end_acc = self.planner.plan_states(todo[:, 0:2], todo[:, 2:4], todo[:, 4:6], cmd)
        return points, np.concatenate((points[:, -1], end_vel, end_acc), axis=1)


def _raise_for(code: int, info: NDArray) -> None:
    """The reference's error for a separation_kernel code other than OK."""
    k = separation_kernel
    if code == k.STILL_MOVING:
        raise _still_moving(int(info[0]))
    if code == k.BEYOND_BOUND:
        raise _beyond_bound(float(info[0]), float(info[1]), info[2:4].tolist(), info[4:6].tolist())
    if code == k.NO_BACKOFF:
        raise _no_backoff()
    if code != k.OK:
        raise RuntimeError(f"separation guard: the compiled guard answered {code} (a bug)")
