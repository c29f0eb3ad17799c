"""The jerk-limited reference planner (uavflight.guidance.planner): norm limits, v_max, slot joins, ruckig."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import ruckig
from hypothesis import given
from hypothesis import strategies as st

from uavflight.guidance import planner as planner_module
from uavflight.guidance.limits import REFERENCE_CHECKS, KinematicLimits, Quantity, validate_trajectory
from uavflight.guidance.planner import (
    ADMISSIBLE_REL_TOL,
    JerkLimitedPlanner,
    JerkProfiles,
    SlotReference,
    _box_frames,
    _cubic_roots,
    admissible_mask,
    stopping_velocity_mps,
)

LIMITS = KinematicLimits()  # v_max 20 m/s, a_max 5 m/s^2, j_max 5 m/s^3
EPS = np.finfo(np.float64).eps


def fly(planner: JerkLimitedPlanner, commands: np.ndarray) -> list[SlotReference]:
    """Plan one slot per commands[k] (N, 2)."""
    return [planner.plan_slot(cmd) for cmd in commands]


def dense(refs: list[SlotReference], rate_hz: float) -> tuple[np.ndarray, ...]:
    """The reference of consecutive slots at rate_hz, joined: t (T,), pos, vel, acc (T, N, 2)."""
    slot_s = refs[0].slot_s
    per_slot = round(slot_s * rate_hz)
    local = np.arange(per_slot) / rate_hz
    times, pos, vel, acc = [], [], [], []
    for k, ref in enumerate(refs):
        last = k == len(refs) - 1
        t = np.append(local, slot_s) if last else local
        p, v, a = ref.sample(t)
        times.append(k * slot_s + t)
        pos.append(p)
        vel.append(v)
        acc.append(a)
    return (np.concatenate(times), *(np.concatenate(x, axis=1).transpose(1, 0, 2) for x in (pos, vel, acc)))


def unit(angle_rad: float) -> np.ndarray:
    return np.array([math.cos(angle_rad), math.sin(angle_rad)])


# --- numpy evaluation of ruckig profiles ----------------------------------------------------------


def random_ruckig_problems(rng: np.random.Generator, count: int, dofs: int) -> list[ruckig.Trajectory]:
    """Velocity-interface problems of all kinds: initial accelerations inside and outside the limits
    (ruckig's brake pre-profile), time- and not synchronised, targets near and far."""
    otg = ruckig.Ruckig(dofs)
    out = []
    for k in range(count):
        inp = ruckig.InputParameter(dofs)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.synchronization = ruckig.Synchronization.Time if k % 2 else ruckig.Synchronization.No
        a_lim = rng.uniform(0.5, 8.0, dofs)
        inp.max_acceleration = a_lim.tolist()
        inp.max_jerk = rng.uniform(0.5, 20.0, dofs).tolist()
        inp.current_position = rng.uniform(-50.0, 50.0, dofs).tolist()
        inp.current_velocity = rng.uniform(-20.0, 20.0, dofs).tolist()
        outside = 1.6 if k % 3 == 0 else 0.95  # every third starts beyond its acceleration limit
        inp.current_acceleration = (a_lim * rng.uniform(-outside, outside, dofs)).tolist()
        inp.target_velocity = rng.uniform(-20.0, 20.0, dofs).tolist()
        traj = ruckig.Trajectory(dofs)
        assert otg.calculate(inp, traj) in (ruckig.Result.Working, ruckig.Result.Finished)
        out.append(traj)
    return out


@pytest.mark.parametrize("dofs", [1, 2, 3])
def test_numpy_profiles_equal_ruckig_at_time(dofs: int) -> None:
    rng = np.random.default_rng(dofs)
    trajectories = random_ruckig_problems(rng, 24, dofs)
    assert any(p.brake.duration > 0 for traj in trajectories for p in traj.profiles[0])
    profiles = JerkProfiles.from_trajectories(trajectories)
    horizon = max(traj.duration for traj in trajectories) * 1.2
    times = np.concatenate((np.linspace(0.0, horizon, 301), [0.0]))
    pos, vel, acc = profiles.at(times)
    expected = np.array([[traj.at_time(float(t)) for t in times] for traj in trajectories])  # (n, T, 3, D)
    np.testing.assert_allclose(pos, expected[:, :, 0], rtol=1e-11, atol=1e-9)
    np.testing.assert_allclose(vel, expected[:, :, 1], rtol=1e-11, atol=1e-10)
    np.testing.assert_allclose(acc, expected[:, :, 2], rtol=1e-11, atol=1e-10)


def test_integrated_piece_states_equal_ruckigs_own_boundary_values() -> None:
    trajectories = random_ruckig_problems(np.random.default_rng(7), 30, 2)
    profiles = JerkProfiles.from_trajectories(trajectories)
    for n, traj in enumerate(trajectories):
        for d, prof in enumerate(traj.profiles[0]):
            coef = profiles.coef[n, d]
            np.testing.assert_allclose(coef[2:, 1], prof.p, rtol=1e-12, atol=1e-10)  # phases 0..6, tail
            np.testing.assert_allclose(coef[2:, 2], prof.v, rtol=1e-12, atol=1e-11)
            np.testing.assert_allclose(coef[2:, 3], prof.a, rtol=1e-12, atol=1e-11)
            np.testing.assert_allclose(coef[2:9, 4], prof.j, rtol=0, atol=0)


def test_cubic_roots_equal_numpys_companion_matrix_roots() -> None:
    rng = np.random.default_rng(3)
    coeffs = rng.normal(size=(200, 4)) * rng.choice([1e-3, 1.0, 1e3], size=(200, 4))
    coeffs[:, 0] = np.abs(coeffs[:, 0]) + 1e-3
    coeffs[:5] = [
        [1.0, -3.0, 3.0, -1.0],
        [1.0, 0.0, 0.0, 0.0],
        [2.0, -4.0, 2.0, 0.0],
        [1, 0, -1, 0],
        [1, 1, 1, 1],
    ]
    ours = _cubic_roots(*coeffs.T)
    for row, roots in zip(coeffs, ours, strict=True):
        expected = np.roots(row)
        # Match each expected root to the nearest of ours; a triple root is only ~eps^(1/3) accurate.
        scale = 1.0 + np.abs(expected).max()
        for r in expected:
            assert np.min(np.abs(roots - r)) <= 1e-4 * scale


def test_peak_speed_is_the_maximum_over_the_whole_plan() -> None:
    trajectories = random_ruckig_problems(np.random.default_rng(11), 40, 2)
    profiles = JerkProfiles.from_trajectories(trajectories)
    peak = profiles.peak_speed_mps()
    for n, traj in enumerate(trajectories):
        times = np.linspace(0.0, traj.duration, 20001)
        _, vel, _ = profiles.take([n]).at(times)
        brute = np.linalg.norm(vel[0], axis=-1).max()
        # The sampled maximum is a lower bound and misses at most |a| * dt / 2 between samples.
        dt = times[1] - times[0]
        a_bound = np.abs(profiles.coef[n, :, :, 3]).max() * math.sqrt(2.0)
        assert brute <= peak[n] * (1 + 1e-12)
        assert peak[n] <= brute + a_bound * dt / 2 + 1e-12
    # The fast decision agrees with the exact peak on either side of it.
    assert np.all(profiles.speed_within(float(peak.max()) * (1 + 1e-9)))
    for n in range(len(trajectories)):
        single = profiles.take([n])
        assert single.speed_within(peak[n] * (1 + 1e-9))[0]
        assert not single.speed_within(peak[n] * (1 - 1e-6))[0]


# --- the box frame --------------------------------------------------------------------------------


@given(
    a_frac=st.floats(0.0, 1.0),
    a_angle=st.floats(0.0, 2 * math.pi),
    dv_norm=st.sampled_from([0.0, 1e-14, 0.3, 5.0, 40.0]),
    dv_angle=st.floats(0.0, 2 * math.pi),
    near=st.sampled_from([0.0, 1e-9, 1e-5, 1e-3]),
)
def test_box_frame_holds_a0_and_its_limits_are_inside_the_norms(
    a_frac: float, a_angle: float, dv_norm: float, dv_angle: float, near: float
) -> None:
    limits = KinematicLimits(accel_max_mps2=4.0, jerk_max_mps3=7.0)
    vel = np.array([3.0, -2.0])
    dv = dv_norm * unit(dv_angle)
    # Any a0 in the disc, and a0 within a hair of dv's direction at full a_max, where the box gets thin.
    for acc in (4.0 * a_frac * unit(a_angle), 4.0 * unit(dv_angle + near)):
        turn, box, a_lim, j_lim = _box_frames(vel[None], acc[None], (vel + dv)[None], limits)
        assert abs(abs(turn[0]) - 1.0) < 1e-15
        np.testing.assert_allclose(
            np.linalg.norm(box[0], axis=-1), np.linalg.norm([vel, acc, vel + dv], axis=-1)
        )
        assert np.all(np.abs(box[0, 1]) <= a_lim[0])  # a0 inside the box, exactly as ruckig gets it
        assert np.linalg.norm(a_lim[0]) <= max(4.0, np.linalg.norm(acc)) * (1 + 4 * EPS)
        assert np.linalg.norm(j_lim[0]) <= 7.0 * (1 + 4 * EPS)
        assert a_lim.min() >= 4.0 * math.sin(1e-3) * (1 - 1e-12)  # never a needle-thin box
        if np.linalg.norm(acc) == 0.0 and dv_norm > 1.0:
            # From rest, dv points at the box's corner: the full a_max is available along it.
            dv_box = box[0, 2] - box[0, 0]
            np.testing.assert_allclose(np.abs(dv_box) / dv_norm, a_lim[0] / 4.0, atol=1e-12)


# --- the admissible set ---------------------------------------------------------------------------


def test_stopping_velocity_by_hand() -> None:
    # v + a |a| / (2 j): a = (3, 4), |a| = 5, j = 5 -> v + (1.5, 2.0)
    np.testing.assert_allclose(stopping_velocity_mps([1.0, -1.0], [3.0, 4.0], 5.0), [2.5, 1.0])


def test_admissible_set_by_hand() -> None:
    vel = np.array([[20.0, 0.0], [20.0, 0.0], [17.5, 0.0], [17.5, 0.0], [0.0, 0.0], [10.0, 0.0]])
    acc = np.array([[0.0, 0.0], [0.1, 0.0], [5.0, 0.0], [5.001, 0.0], [-5.0, 0.0], [0.0, 3.0]])
    # at v_max, still; at v_max, outward; stops exactly at v_max (17.5 + 25/10 = 20); |a| > a_max;
    # braking from rest is fine; perpendicular at 10 m/s stops at |(10, 0.9)| < 20
    expected = [True, False, True, False, True, True]
    assert admissible_mask(vel, acc, LIMITS).tolist() == expected


# --- the planner: properties ----------------------------------------------------------------------

command_kind = st.sampled_from(["random", "bang", "zero", "full"])


@st.composite
def scenarios(draw: st.DrawFn) -> tuple[KinematicLimits, float, np.ndarray, np.ndarray, np.ndarray]:
    """Limits over wide ranges, admissible starting states, and command sequences of every kind."""
    limits = KinematicLimits(
        speed_max_mps=draw(st.floats(1.0, 40.0)),
        accel_max_mps2=draw(st.floats(0.5, 15.0)),
        jerk_max_mps3=draw(st.floats(0.5, 30.0)),
    )
    slot_s = draw(st.sampled_from([0.5, 1.0, 2.0]))
    n = draw(st.integers(1, 3))
    v_max, a_max, j_max = limits.speed_max_mps, limits.accel_max_mps2, limits.jerk_max_mps3
    vel, acc = np.zeros((n, 2)), np.zeros((n, 2))
    for m in range(n):
        # |a|^2 / (2 j) <= 2 v_max, so the stopping segment fits the disc; then put its midpoint so that
        # both ends are inside: v and v_s = v + a |a| / (2 j) within v_max.
        a_cap = min(a_max, math.sqrt(4.0 * j_max * v_max))
        a = draw(st.floats(0.0, 1.0)) * a_cap * unit(draw(st.floats(0.0, 2 * math.pi)))
        d = a * np.linalg.norm(a) / (2.0 * j_max)
        room = max(v_max - np.linalg.norm(d) / 2.0, 0.0)
        mid = draw(st.floats(0.0, 1.0)) * room * unit(draw(st.floats(0.0, 2 * math.pi)))
        vel[m], acc[m] = mid - d / 2.0, a
    slots = draw(st.integers(2, 6))
    commands = np.zeros((slots, n, 2))
    axis = draw(st.floats(0.0, 2 * math.pi))
    for k in range(slots):
        kind = draw(command_kind)
        for m in range(n):
            if kind == "random":
                commands[k, m] = draw(st.floats(0.0, 1.0)) * a_max * unit(draw(st.floats(0.0, 2 * math.pi)))
            elif kind == "bang":
                commands[k, m] = a_max * unit(axis + math.pi * (k % 2))  # full a_max, alternating
            elif kind == "full":
                commands[k, m] = a_max * unit(axis + m)
    return limits, slot_s, vel, acc, commands


@given(scenarios())
def test_reference_stays_inside_the_norm_limits_and_joins_continuously(
    scenario: tuple[KinematicLimits, float, np.ndarray, np.ndarray, np.ndarray],
) -> None:
    limits, slot_s, vel0, acc0, commands = scenario
    n = vel0.shape[0]
    planner = JerkLimitedPlanner(n, limits, slot_s=slot_s, setpoint_rate_hz=10.0)
    start = np.arange(2 * n, dtype=float).reshape(n, 2) * 10.0 + 100.0
    planner.reset(start, vel0, acc0)
    refs = fly(planner, commands)

    # Dense samples with the reference's own velocities and accelerations (jerk from their differences).
    t, pos, vel, acc = dense(refs, 200.0)
    report = validate_trajectory(
        t, pos, limits, vel_xyz_mps=vel, accel_xyz_mps2=acc, checks=REFERENCE_CHECKS, rel_slack=1e-9
    )
    assert report.ok, report.summary()

    # Positions only, differentiated: rounding of third differences of positions is ~8 eps |p| / dt^3.
    t, pos, _, _ = dense(refs, 100.0)
    dt = 0.01
    slack = 16 * EPS * np.abs(pos).max() / dt**3 / min(limits.jerk_max_mps3, limits.accel_max_mps2) + 1e-9
    report = validate_trajectory(t, pos, limits, checks=REFERENCE_CHECKS, rel_slack=slack)
    assert report.ok, report.summary()

    # Slot joins: the end of each slot is the start of the next, in position, velocity and acceleration.
    scale = 1.0 + np.abs(pos).max()
    for before, after in itertools.pairwise(refs):
        end = before.sample([slot_s])
        first = after.sample([0.0])
        for e, f, stored in zip(
            end, first, (before.end_pos_xy_m, before.end_vel_xy_mps, before.end_accel_xy_mps2), strict=True
        ):
            np.testing.assert_allclose(e[:, 0], stored, rtol=0, atol=1e-12 * scale)
            np.testing.assert_allclose(f[:, 0], stored, rtol=0, atol=1e-12 * scale)
    np.testing.assert_array_equal(refs[0].sample([0.0])[0][:, 0], start)

    for ref in refs:
        # Every slot ends admissible, and every target is within v_max.
        assert admissible_mask(ref.end_vel_xy_mps, ref.end_accel_xy_mps2, limits, rel_tol=1e-9).all()
        assert np.all(np.linalg.norm(ref.target_vel_xy_mps, axis=1) <= limits.speed_max_mps * (1 + 1e-12))
        assert np.all((ref.shrink_scale >= 0.0) & (ref.shrink_scale <= 1.0))
        # The setpoints are the exact reference at the setpoint times.
        for stored, sampled in zip(
            (ref.pos_xy_m, ref.vel_xy_mps, ref.accel_xy_mps2), ref.sample(ref.times_s), strict=True
        ):
            np.testing.assert_array_equal(stored, sampled)


# --- the planner: worked examples -----------------------------------------------------------------


def test_small_steady_command_reaches_the_commanded_velocity_every_slot() -> None:
    # |a| = 1 m/s^2 over 1 s: dv = 1 m/s, a triangle of acceleration at j = 5 lasting T = 2 sqrt(dv / j)
    # = 0.894 s, so each slot ends exactly at the commanded velocity with zero acceleration.
    planner = JerkLimitedPlanner(2, LIMITS)
    planner.reset(np.array([[100.0, 100.0], [500.0, 500.0]]))
    cmd = np.array([[0.6, 0.8], [-1.0, 0.0]])
    refs = fly(planner, np.repeat(cmd[None], 5, axis=0))
    tri = 2.0 * math.sqrt(1.0 / 5.0)
    for k, ref in enumerate(refs, start=1):
        np.testing.assert_allclose(ref.end_vel_xy_mps, k * cmd, atol=1e-12)
        np.testing.assert_allclose(ref.end_accel_xy_mps2, 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.target_vel_xy_mps, k * cmd, atol=1e-12)
        assert np.all(ref.shrink_scale == 1.0)
    # First slot: straight along the command; at the triangle's peak |a| = j T / 2 and v = dv / 2;
    # the symmetric ramp averages dv / 2 over T, then flies at dv: p(1) = dv (1 - T / 2).
    pos, vel, acc = refs[0].sample([tri / 2.0, 1.0])
    np.testing.assert_allclose(acc[:, 0], 5.0 * tri / 2.0 * cmd, atol=1e-12)
    np.testing.assert_allclose(vel[:, 0], 0.5 * cmd, atol=1e-12)
    np.testing.assert_allclose(
        pos[:, 1] - [[100.0, 100.0], [500.0, 500.0]], (1.0 - tri / 2.0) * cmd, atol=1e-12
    )


def test_full_diagonal_command_uses_the_norm_a_max_not_a_per_axis_box() -> None:
    # dv = 5 m/s along the diagonal from rest: ramp to a_max = 5 (norm) in 1 s, back to 0 in the next.
    planner = JerkLimitedPlanner(1, LIMITS)
    planner.reset(np.array([[300.0, 300.0]]))
    diag = np.array([1.0, 1.0]) / math.sqrt(2.0)
    ref = planner.plan_slot(5.0 * diag[None])
    pos, vel, acc = ref.sample([0.5, 1.0])
    np.testing.assert_allclose(acc[0], [2.5 * diag, 5.0 * diag], atol=1e-12)  # a = j t
    np.testing.assert_allclose(vel[0], [0.625 * diag, 2.5 * diag], atol=1e-12)  # v = j t^2 / 2
    np.testing.assert_allclose(pos[0] - 300.0, [5.0 / 48.0 * diag, 5.0 / 6.0 * diag], atol=1e-12)  # j t^3 / 6
    assert np.linalg.norm(ref.end_accel_xy_mps2[0]) == pytest.approx(5.0, rel=1e-12)


def test_steady_full_command_reaches_v_max_in_its_direction_and_stays() -> None:
    planner = JerkLimitedPlanner(1, LIMITS)
    planner.reset(np.array([[100.0, 900.0]]))
    heading = np.array([0.8, -0.6])
    refs = fly(planner, np.repeat((5.0 * heading)[None, None], 10, axis=0))
    np.testing.assert_allclose(refs[-1].end_vel_xy_mps[0], 20.0 * heading, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(refs[-1].end_accel_xy_mps2[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(refs[-1].target_vel_xy_mps[0], 20.0 * heading, atol=1e-12)
    _, _, vel, _ = dense(refs, 200.0)
    assert np.linalg.norm(vel, axis=-1).max() <= 20.0 * (1 + ADMISSIBLE_REL_TOL)


def test_a_command_past_v_max_is_held_at_v_max() -> None:
    heading = np.array([0.6, 0.8])
    planner = JerkLimitedPlanner(1, LIMITS)
    planner.reset(np.array([[500.0, 500.0]]), (20.0 * heading)[None])
    refs = fly(planner, np.repeat((5.0 * heading)[None, None], 3, axis=0))
    _, _, vel, acc = dense(refs, 200.0)
    speed = np.linalg.norm(vel, axis=-1)
    np.testing.assert_allclose(speed, 20.0, rtol=1e-12)
    np.testing.assert_allclose(acc, 0.0, atol=1e-12)


@pytest.mark.parametrize("turn_deg", [30.0, 60.0, 90.0, 150.0])
def test_turning_at_v_max_never_exceeds_it(turn_deg: float) -> None:
    # Full a_max at an angle to the velocity, every slot: the plans press against v_max and the shrink
    # must hold them inside it.
    planner = JerkLimitedPlanner(1, LIMITS)
    planner.reset(np.array([[500.0, 500.0]]), np.array([[20.0, 0.0]]))
    refs = []
    for _ in range(8):
        _, v, _ = planner.state
        heading = math.atan2(v[0, 1], v[0, 0]) + math.radians(turn_deg)
        refs.append(planner.plan_slot((5.0 * unit(heading))[None]))
    t, pos, vel, acc = dense(refs, 200.0)
    report = validate_trajectory(t, pos, LIMITS, vel_xyz_mps=vel, accel_xyz_mps2=acc, checks=REFERENCE_CHECKS)
    assert report.ok, report.summary()
    assert report.extremes[Quantity.SPEED] > 19.0  # it did fly near the limit
    if turn_deg <= 90.0:
        assert any(np.any(ref.shrink_scale < 1.0) for ref in refs)  # and the shrink did its work


# --- the planner: bad input and the API -----------------------------------------------------------


def test_state_is_a_copy_of_the_reference_state() -> None:
    planner = JerkLimitedPlanner(2, LIMITS)
    planner.reset(np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([[1.0, 0.0], [0.0, 1.0]]))
    pos, _, acc = planner.state
    pos[:] = 0.0
    np.testing.assert_array_equal(planner.state[0], [[1.0, 2.0], [3.0, 4.0]])
    np.testing.assert_array_equal(planner.state[1], [[1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_array_equal(acc, 0.0)
    ref = planner.plan_slot(np.zeros((2, 2)))
    np.testing.assert_array_equal(planner.state[0], ref.end_pos_xy_m)
    assert ref.times_s.tolist() == [k / 10.0 for k in range(10)]
    assert ref.pos_xy_m.shape == ref.vel_xy_mps.shape == ref.accel_xy_mps2.shape == (2, 10, 2)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.nan, "UAV 2 has a NaN or infinite value"),
        (np.inf, "UAV 2 has a NaN or infinite value"),
        (5.1, "UAV 2 commands .* > a_max"),
    ],
)
def test_a_bad_command_raises_naming_the_uav(bad: float, match: str) -> None:
    planner = JerkLimitedPlanner(3, LIMITS)
    planner.reset(np.zeros((3, 2)))
    cmd = np.zeros((3, 2))
    cmd[2, 1] = bad
    with pytest.raises(ValueError, match=match):
        planner.plan_slot(cmd)
    np.testing.assert_array_equal(planner.state[0], 0.0)  # nothing was planned


def test_a_command_a_rounding_error_over_a_max_is_accepted_and_a_bad_shape_is_not() -> None:
    planner = JerkLimitedPlanner(2, LIMITS)
    planner.reset(np.zeros((2, 2)))
    planner.plan_slot(np.array([[5.0 * (1 + 1e-12), 0.0], 5.0 * unit(1.0)]))
    with pytest.raises(ValueError, match=r"must have shape \(2, 2\)"):
        planner.plan_slot(np.zeros((3, 2)))


@pytest.mark.parametrize(
    ("vel", "acc", "uav"),
    [
        ([20.0, 0.0], [0.5, 0.0], 1),  # at v_max, accelerating outward
        ([0.0, 20.5], [0.0, 0.0], 1),  # over v_max
        ([0.0, 0.0], [4.0, 3.1], 1),  # over a_max
        ([0.0, 19.99], [3.0, 0.0], 1),  # perpendicular near v_max: stops at |(0.9, 19.99)| > 20
    ],
)
def test_reset_refuses_an_inadmissible_state_naming_the_uav(
    vel: list[float], acc: list[float], uav: int
) -> None:
    planner = JerkLimitedPlanner(2, LIMITS)
    vels = np.array([[1.0, 1.0], vel])
    accs = np.array([[0.0, 0.0], acc])
    with pytest.raises(ValueError, match=f"UAV {uav}: state outside the admissible set"):
        planner.reset(np.zeros((2, 2)), vels, accs)
    with pytest.raises(RuntimeError, match="call reset"):
        planner.plan_slot(np.zeros((2, 2)))


def test_reset_accepts_the_rim_of_the_admissible_set() -> None:
    planner = JerkLimitedPlanner(2, LIMITS)
    planner.reset(np.zeros((2, 2)), np.array([[20.0, 0.0], [17.5, 0.0]]), np.array([[0.0, 0.0], [5.0, 0.0]]))
    refs = fly(planner, np.repeat(np.array([[[0.0, 5.0], [5.0, 0.0]]]), 3, axis=0))
    _, _, vel, _ = dense(refs, 200.0)
    assert np.linalg.norm(vel, axis=-1).max() <= 20.0 * (1 + 1e-9)


def test_reset_refuses_bad_shapes_and_nan() -> None:
    planner = JerkLimitedPlanner(2, LIMITS)
    with pytest.raises(ValueError, match=r"pos_xy_m must have shape \(2, 2\)"):
        planner.reset(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="vel_xy_mps: UAV 0 has a NaN"):
        planner.reset(np.zeros((2, 2)), np.array([[np.nan, 0.0], [0.0, 0.0]]))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_uavs": 0}, "num_uavs"),
        ({"num_uavs": 2.0}, "num_uavs"),
        ({"slot_s": 0.0}, "slot_s"),
        ({"slot_s": math.nan}, "slot_s"),
        ({"setpoint_rate_hz": -1.0}, "setpoint_rate_hz"),
        ({"slot_s": 1.0, "setpoint_rate_hz": 7.5}, "whole number"),
        ({"slot_s": 0.25, "setpoint_rate_hz": 10.0}, "whole number"),
        ({"limits": "default"}, "KinematicLimits"),
    ],
)
def test_constructor_refuses_bad_settings(kwargs: dict, match: str) -> None:
    args = {"num_uavs": 2, "limits": LIMITS, **kwargs}
    with pytest.raises(ValueError, match=match):
        JerkLimitedPlanner(**args)


def test_whole_setpoint_counts_are_accepted() -> None:
    planner = JerkLimitedPlanner(1, LIMITS, slot_s=0.5, setpoint_rate_hz=50.0)
    planner.reset(np.zeros((1, 2)))
    assert planner.plan_slot(np.zeros((1, 2))).times_s.size == 25


def test_sample_refuses_times_outside_the_slot() -> None:
    planner = JerkLimitedPlanner(1, LIMITS)
    planner.reset(np.zeros((1, 2)))
    ref = planner.plan_slot(np.array([[1.0, 0.0]]))
    ref.sample([-1e-12, 1.0 + 1e-12])  # rounding of slot-relative times is tolerated
    for bad in ([-0.01], [1.01], [np.nan]):
        with pytest.raises(ValueError, match="times_s"):
            ref.sample(bad)
    with pytest.raises(ValueError, match="1-D"):
        ref.sample([[0.0]])


class _FailingGenerator:
    """A ruckig generator whose calculation number fail_at returns an error (or raises)."""

    def __init__(self, real: ruckig.Ruckig, fail_at: int, raise_error: bool) -> None:
        self.real, self.fail_at, self.raise_error, self.calls = real, fail_at, raise_error, 0

    def calculate(self, inp: ruckig.InputParameter, traj: ruckig.Trajectory) -> ruckig.Result:
        self.calls += 1
        if self.calls == self.fail_at:
            if self.raise_error:
                raise ruckig.RuckigError("[ruckig] injected")
            return ruckig.Result.ErrorExecutionTimeCalculation
        return self.real.calculate(inp, traj)


@pytest.mark.parametrize("raise_error", [False, True])
def test_a_ruckig_failure_names_the_uav_and_its_input(raise_error: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    planner = JerkLimitedPlanner(3, LIMITS)
    planner.reset(np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]), np.array([[0, 0], [2.0, -1.0], [0, 0]]))
    # The UAVs are planned in one ruckig calculation; when it fails they are planned one by one, so that the
    # error names the UAV: fail the batch, then the second UAV's own plan.
    batch = planner_module._batch_solver

    def failing_batch(num_uavs: int) -> tuple:
        otg, inp, traj = batch(num_uavs)
        return _FailingGenerator(otg, 1, raise_error), inp, traj

    monkeypatch.setattr(planner_module, "_batch_solver", failing_batch)
    planner._otg = _FailingGenerator(planner._otg, 2, raise_error)  # the second UAV's plan
    with pytest.raises(RuntimeError) as info:
        planner.plan_slot(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]]))
    message = str(info.value)
    assert "ruckig failed for UAV 1" in message
    assert "current p = [3.0, 4.0]" in message and "v = [2.0, -1.0]" in message
    assert "target v = [3.0, -1.0]" in message
    assert "max_acceleration" in message and "max_jerk" in message and "speed_max_mps=20.0" in message
    assert ("injected" in message) == raise_error
