"""The trajectory validator (uavflight.guidance.limits) against hand-built trajectories with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from uavflight.guidance.limits import (
    FLOWN_CHECKS,
    REFERENCE_CHECKS,
    KinematicLimits,
    Quantity,
    ValidationReport,
    Violation,
    validate_trajectory,
)

LIMITS = KinematicLimits()  # v_max 20, a_max 5, j_max 5, d_min 50, X 1000, H 200, tolerances 2 and 3
SPEED = frozenset({Quantity.SPEED})


def straight_line(times_s: np.ndarray, start_xy_m: np.ndarray, vel_xy_mps: np.ndarray) -> np.ndarray:
    """(T, M, 2) positions of M UAVs flying at constant velocities (M, 2) from start (M, 2)."""
    return start_xy_m[None] + times_s[:, None, None] * vel_xy_mps[None]


# --- speed: norms, not per-axis boxes -------------------------------------------------------------


def test_diagonal_flight_at_v_max_is_at_the_limit_not_over_it() -> None:
    t = np.linspace(0.0, 10.0, 101)
    diagonal = 20.0 / math.sqrt(2.0)  # 14.1 m/s per axis: a per-axis check at v_max/sqrt(2) would flag it
    pos = straight_line(t, np.array([[100.0, 100.0]]), np.array([[diagonal, diagonal]]))
    report = validate_trajectory(t, pos, LIMITS, checks=SPEED)
    assert report.ok, report.summary()
    assert report.extremes[Quantity.SPEED] == pytest.approx(20.0, rel=1e-12)


def test_per_axis_speed_under_v_max_is_still_over_the_norm() -> None:
    t = np.linspace(0.0, 10.0, 101)
    pos = straight_line(t, np.array([[100.0, 100.0]]), np.array([[19.0, 19.0]]))  # each axis < 20
    report = validate_trajectory(t, pos, LIMITS, checks=SPEED)
    (violation,) = report.of(Quantity.SPEED)
    assert violation.value == pytest.approx(19.0 * math.sqrt(2.0), rel=1e-9)


def test_overspeed_reports_uav_time_value_and_limit() -> None:
    t = np.arange(0.0, 10.001, 0.5)
    vel = np.zeros((t.size, 3, 2))
    vel[:, :, 0] = 10.0
    # UAV 1 speeds up to 20.5 m/s on [3, 5] along a diagonal, peaking at t = 4.0 exactly.
    bump = np.clip(1.0 - np.abs(t - 4.0), 0.0, None)
    speed_1 = 19.5 + 1.0 * bump  # 20.5 at t = 4, 20.0 at t = 3.5 and 4.5, 19.5 outside [3, 5]
    vel[:, 1] = speed_1[:, None] / math.sqrt(2.0)
    pos = np.cumsum(vel, axis=0) * 0.5 + 100.0  # any positions: the given velocities are used
    report = validate_trajectory(t, pos, LIMITS, vel_xyz_mps=vel, checks=SPEED)
    (violation,) = report.violations
    assert violation.uav == 1
    assert violation.time_s == 4.0
    assert violation.value == pytest.approx(20.5, rel=1e-12)
    assert violation.limit == 20.0
    assert violation.quantity is Quantity.SPEED
    assert "UAV 1" in violation.describe() and "speed 20.5" in violation.describe()


def test_speed_at_the_limit_plus_rounding_passes_and_beyond_the_slack_fails() -> None:
    t = np.array([0.0, 1.0, 2.0])
    vel = np.zeros((3, 1, 2))
    vel[1, 0, 0] = 20.0 * (1.0 + 1e-10)
    pos = np.zeros((3, 1, 2))
    assert validate_trajectory(t, pos, LIMITS, vel_xyz_mps=vel, checks=SPEED).ok
    vel[1, 0, 0] = 20.0 * (1.0 + 1e-8)
    assert not validate_trajectory(t, pos, LIMITS, vel_xyz_mps=vel, checks=SPEED).ok
    assert validate_trajectory(t, pos, LIMITS, vel_xyz_mps=vel, checks=SPEED, rel_slack=1e-7).ok


# --- acceleration and jerk differentiated from positions ------------------------------------------


def cubic_path(times_s: np.ndarray, jerk_mps3: float) -> np.ndarray:
    """(T, 1, 2): p(t) = u j t^3 / 6 along the diagonal u, so a = j t and the jerk is j (as norms).

    Forward differences of a cubic on a uniform grid give the acceleration exactly at the grid points
    (the dt^2 terms of the two velocity averages cancel) and the jerk exactly.
    """
    u = np.array([1.0, 1.0]) / math.sqrt(2.0)
    return (jerk_mps3 * times_s**3 / 6.0)[:, None, None] * u[None, None, :]


def test_acceleration_and_jerk_from_differentiated_positions_of_a_known_cubic() -> None:
    dt = 0.01
    t = np.arange(0, 151) * dt  # 0 .. 1.5 s
    report = validate_trajectory(
        t, cubic_path(t, 4.0), LIMITS, checks=frozenset({Quantity.ACCELERATION, Quantity.JERK})
    )
    # a = 4 t passes a_max = 5 after 1.25 s; the differentiated accelerations sit at t_1 .. t_{T-2}.
    (violation,) = report.violations
    assert violation.quantity is Quantity.ACCELERATION
    assert violation.time_s == pytest.approx(t[-2], abs=1e-12)
    assert violation.value == pytest.approx(4.0 * t[-2], rel=1e-9)
    assert report.extremes[Quantity.JERK] == pytest.approx(4.0, rel=1e-6)


def test_jerk_above_the_limit_is_found_from_positions() -> None:
    dt = 0.01
    t = np.arange(0, 101) * dt  # a = 5.5 t stays under 5.5; the jerk 5.5 is over j_max = 5 throughout
    report = validate_trajectory(t, cubic_path(t, 5.5), LIMITS, checks=frozenset({Quantity.JERK}))
    (violation,) = report.violations  # one contiguous run, reported once
    assert violation.quantity is Quantity.JERK
    assert violation.value == pytest.approx(5.5, rel=1e-6)
    assert violation.limit == 5.0


def test_jerk_at_the_limit_passes_from_positions() -> None:
    dt = 0.01
    t = np.arange(0, 101) * dt
    report = validate_trajectory(
        t, cubic_path(t, 5.0), LIMITS, checks=REFERENCE_CHECKS, rel_slack=1e-6
    )  # slack for the rounding of third differences of positions, ~1e-16 * |p| / dt^3
    assert report.ok, report.summary()
    assert report.extremes[Quantity.JERK] == pytest.approx(5.0, rel=1e-6)


# --- given velocities and accelerations are used as given -----------------------------------------


def test_given_velocity_is_used_instead_of_positions() -> None:
    t = np.linspace(0.0, 2.0, 21)
    still = np.full((t.size, 1, 2), 300.0)
    fast = np.zeros_like(still)
    fast[..., 0] = 25.0
    report = validate_trajectory(t, still, LIMITS, vel_xyz_mps=fast, checks=SPEED)
    (violation,) = report.violations
    assert violation.value == 25.0
    assert violation.time_s == 0.0  # a flat run: its first sample is its peak

    moving = straight_line(t, np.array([[0.0, 0.0]]), np.array([[30.0, 0.0]]))
    slow = np.zeros_like(moving)
    assert validate_trajectory(t, moving, LIMITS, vel_xyz_mps=slow, checks=SPEED).ok


def test_given_acceleration_is_used_and_jerk_comes_from_it() -> None:
    t = np.linspace(0.0, 2.0, 21)  # dt = 0.1
    pos = np.zeros((t.size, 1, 2))
    acc = np.zeros_like(pos)
    acc[10:, 0, 1] = 6.0  # a step of 6 m/s^2 at t = 1.0: jerk 60 on the interval before it
    report = validate_trajectory(
        t, pos, LIMITS, vel_xyz_mps=np.zeros_like(pos), accel_xyz_mps2=acc, checks=REFERENCE_CHECKS
    )
    (accel,) = report.of(Quantity.ACCELERATION)
    assert (accel.value, accel.time_s) == (6.0, 1.0)
    (jerk,) = report.of(Quantity.JERK)
    assert jerk.value == pytest.approx(60.0, rel=1e-12)
    assert jerk.time_s == pytest.approx(0.95, abs=1e-12)
    assert not report.of(Quantity.SPEED)


# --- separation -----------------------------------------------------------------------------------


def test_separation_reports_the_pair_and_the_time_of_closest_approach() -> None:
    t = np.linspace(0.0, 20.0, 201)  # dt = 0.1, t = 10 is a sample
    start = np.array([[100.0, 500.0], [900.0, 100.0], [300.0, 530.0]])
    vel = np.array([[10.0, 0.0], [0.0, 0.0], [-10.0, 0.0]])
    pos = straight_line(t, start, vel)  # UAVs 0 and 2: distance sqrt((200 - 20 t)^2 + 30^2)
    report = validate_trajectory(t, pos, LIMITS, checks=frozenset({Quantity.SEPARATION}))
    (violation,) = report.violations
    assert (violation.uav, violation.other_uav) == (0, 2)
    assert violation.time_s == pytest.approx(10.0, abs=1e-9)
    assert violation.value == pytest.approx(30.0, rel=1e-9)
    assert violation.limit == 50.0
    assert report.extremes[Quantity.SEPARATION] == pytest.approx(30.0, rel=1e-9)
    assert "UAVs 0 and 2" in violation.describe()
    assert violation.to_dict()["other_uav"] == 2


def test_separation_at_exactly_d_min_passes() -> None:
    t = np.linspace(0.0, 1.0, 11)
    pos = straight_line(t, np.array([[100.0, 100.0], [100.0, 150.0]]), np.zeros((2, 2)))
    assert validate_trajectory(t, pos, LIMITS, checks=frozenset({Quantity.SEPARATION})).ok


# --- region, altitude, tracking -------------------------------------------------------------------


def test_region_exit_is_reported_once_at_its_farthest_point() -> None:
    t = np.linspace(0.0, 10.0, 101)
    pos = np.full((t.size, 2, 2), 500.0)
    pos[:, 1, 0] = 1000.0 + 5.0 * np.sin(np.pi * t / 10.0)  # out of the square on (0, 10), 5 m at t = 5
    pos[:, 0, 1] = -2.0 + 0.0 * t  # UAV 0 is 2 m south of the region the whole time
    report = validate_trajectory(t, pos, LIMITS, checks=frozenset({Quantity.REGION}))
    by_uav = {v.uav: v for v in report.violations}
    assert len(report.violations) == 2
    assert by_uav[1].time_s == pytest.approx(5.0, abs=1e-12)
    assert by_uav[1].value == pytest.approx(5.0, rel=1e-12)
    assert by_uav[1].limit == 0.0
    assert by_uav[0].value == pytest.approx(2.0, rel=1e-12)


def test_on_the_region_edge_is_inside() -> None:
    t = np.array([0.0, 1.0])
    pos = np.array([[[0.0, 0.0], [1000.0, 1000.0]], [[1000.0, 0.0], [0.0, 1000.0]]])
    assert validate_trajectory(t, pos, LIMITS, checks=frozenset({Quantity.REGION})).ok


def test_altitude_is_checked_in_3d_and_skipped_in_2d() -> None:
    t = np.linspace(0.0, 4.0, 41)
    pos = np.full((t.size, 2, 3), 500.0)
    pos[..., 2] = 200.0
    pos[:, 1, 2] = 200.0 - 4.0 * np.exp(-((t - 2.0) ** 2))  # 4 m low at t = 2, over the 3 m tolerance
    report = validate_trajectory(t, pos, LIMITS, checks=frozenset({Quantity.ALTITUDE}))
    (violation,) = report.violations
    assert (violation.uav, violation.quantity) == (1, Quantity.ALTITUDE)
    assert violation.time_s == pytest.approx(2.0, abs=1e-12)
    assert violation.value == pytest.approx(4.0, rel=1e-12)
    assert violation.limit == 3.0
    flat = validate_trajectory(t, pos[..., :2], LIMITS, checks=frozenset({Quantity.ALTITUDE}))
    assert flat.ok and Quantity.ALTITUDE not in flat.checked


def test_tracking_error_against_the_reference() -> None:
    t = np.linspace(0.0, 4.0, 41)
    ref = np.full((t.size, 2, 2), 400.0)
    flown = ref.copy()
    flown[:, 0, 0] += 4.0 * np.exp(-((t - 1.0) ** 2))  # 4 m off at t = 1, over the 3 m tolerance
    flown[:, 1] += np.array([1.5, 2.0])  # 2.5 m off all along: inside
    report = validate_trajectory(t, flown, LIMITS, reference_xyz_m=ref, checks=frozenset({Quantity.TRACKING}))
    (violation,) = report.violations
    assert violation.uav == 0
    assert violation.time_s == pytest.approx(1.0, abs=1e-12)
    assert violation.value == pytest.approx(4.0, rel=1e-12)
    assert violation.limit == 3.0
    assert report.extremes[Quantity.TRACKING] == pytest.approx(4.0, rel=1e-12)


# --- runs, ids, reports ---------------------------------------------------------------------------


def test_contiguous_runs_are_reported_once_each_at_their_peak() -> None:
    t = np.arange(0.0, 30.0, 1.0)
    speed = np.full(t.size, 10.0)
    speed[3:13] = 21.0 + np.arange(10) * 0.1  # one run of ten samples, peak 21.9 at t = 12
    speed[20:23] = [22.0, 23.0, 22.5]  # a second run, peak 23 at t = 21
    vel = np.zeros((t.size, 1, 2))
    vel[:, 0, 1] = speed
    report = validate_trajectory(t, np.zeros_like(vel), LIMITS, vel_xyz_mps=vel, checks=SPEED)
    assert [(v.time_s, v.value) for v in report.violations] == [
        (12.0, pytest.approx(21.9)),
        (21.0, 23.0),
    ]


def test_uav_ids_are_reported_for_single_uavs_and_pairs() -> None:
    t = np.linspace(0.0, 1.0, 11)
    start = np.array([[100.0, 100.0], [120.0, 100.0], [800.0, 800.0]])
    vel = np.array([[0.0, 0.0], [0.0, 0.0], [25.0, 0.0]])
    pos = straight_line(t, start, vel)
    report = validate_trajectory(
        t, pos, LIMITS, checks=frozenset({Quantity.SPEED, Quantity.SEPARATION}), uav_ids=[11, 12, 13]
    )
    (sep,) = report.of(Quantity.SEPARATION)
    (speed,) = report.of(Quantity.SPEED)
    assert (sep.uav, sep.other_uav) == (11, 12)
    assert speed.uav == 13


def test_violations_are_sorted_by_time_and_reports_merge() -> None:
    t = np.arange(0.0, 5.0, 1.0)
    vel = np.zeros((t.size, 2, 2))
    vel[3, 0, 0] = 30.0
    vel[1, 1, 0] = 30.0
    pos = np.full_like(vel, 500.0)
    pos[:, 1, 0] = 600.0
    speed = validate_trajectory(t, pos, LIMITS, vel_xyz_mps=vel, checks=SPEED)
    assert [(v.time_s, v.uav) for v in speed.violations] == [(1.0, 1), (3.0, 0)]
    region = validate_trajectory(t, pos + 1000.0, LIMITS, checks=frozenset({Quantity.REGION}))
    merged = speed.merged(region)
    assert merged.checked == SPEED | {Quantity.REGION}
    assert len(merged.violations) == len(speed.violations) + len(region.violations)
    times = [v.time_s for v in merged.violations]
    assert times == sorted(times)
    assert not merged.ok and "violation(s)" in merged.summary()
    assert ValidationReport(SPEED).summary() == "ok (speed)"


def test_merging_keeps_the_worse_extreme_per_direction() -> None:
    first = ValidationReport(
        frozenset({Quantity.SPEED, Quantity.SEPARATION}),
        (),
        {Quantity.SPEED: 10.0, Quantity.SEPARATION: 80.0},
    )
    second = ValidationReport(
        frozenset({Quantity.SPEED, Quantity.SEPARATION}),
        (),
        {Quantity.SPEED: 12.0, Quantity.SEPARATION: 90.0},
    )
    assert first.merged(second).extremes == {Quantity.SPEED: 12.0, Quantity.SEPARATION: 80.0}


def test_violation_to_dict_without_a_pair() -> None:
    v = Violation(3, 1.5, Quantity.JERK, 6.0, 5.0)
    assert v.to_dict() == {"uav": 3, "time_s": 1.5, "quantity": "jerk", "value": 6.0, "limit": 5.0}


def test_the_check_sets_split_reference_and_flown() -> None:
    assert REFERENCE_CHECKS == {Quantity.SPEED, Quantity.ACCELERATION, Quantity.JERK}
    assert FLOWN_CHECKS == {Quantity.SEPARATION, Quantity.REGION, Quantity.ALTITUDE}


# --- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("times", "pos", "match"),
    [
        (np.zeros((2, 2)), np.zeros((2, 1, 2)), "times_s must be 1-D"),
        (np.zeros(0), np.zeros((0, 1, 2)), "times_s must be 1-D and non-empty"),
        (np.arange(3.0), np.zeros((3, 2)), "pos_xyz_m must have shape"),
        (np.arange(3.0), np.zeros((4, 1, 2)), "pos_xyz_m must have shape"),
        (np.arange(3.0), np.zeros((3, 1, 4)), "pos_xyz_m must have shape"),
        (np.array([0.0, 1.0, 1.0]), np.zeros((3, 1, 2)), "strictly increasing"),
        (np.array([0.0, 2.0, 1.0]), np.zeros((3, 1, 2)), "strictly increasing"),
        (np.array([0.0, np.nan, 1.0]), np.zeros((3, 1, 2)), "strictly increasing|times_s holds NaN"),
    ],
)
def test_bad_times_and_positions_raise(times: np.ndarray, pos: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        validate_trajectory(times, pos, LIMITS)


def test_nan_and_inf_positions_raise() -> None:
    t = np.arange(3.0)
    for bad in (np.nan, np.inf):
        pos = np.zeros((3, 2, 2))
        pos[1, 1, 0] = bad
        with pytest.raises(ValueError, match="pos_xyz_m holds NaN or infinite"):
            validate_trajectory(t, pos, LIMITS)


def test_bad_derivative_reference_and_id_shapes_raise() -> None:
    t = np.arange(3.0)
    pos = np.zeros((3, 2, 2))
    with pytest.raises(ValueError, match="vel_xyz_mps must have the shape"):
        validate_trajectory(t, pos, LIMITS, vel_xyz_mps=np.zeros((3, 2, 3)))
    with pytest.raises(ValueError, match="accel_xyz_mps2 must have the shape"):
        validate_trajectory(t, pos, LIMITS, accel_xyz_mps2=np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="reference_xyz_m must have shape"):
        validate_trajectory(
            t, pos, LIMITS, reference_xyz_m=np.zeros((3, 3, 2)), checks=frozenset({Quantity.TRACKING})
        )
    with pytest.raises(ValueError, match="uav_ids must have shape"):
        validate_trajectory(t, pos, LIMITS, uav_ids=[1, 2, 3])
    with pytest.raises(ValueError, match="unknown checks"):
        validate_trajectory(t, pos, LIMITS, checks=frozenset({"speed"}))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "field", ["speed_max_mps", "accel_max_mps2", "jerk_max_mps3", "region_size_m", "tracking_tolerance_m"]
)
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_limits_refuse_non_positive_and_non_finite_values(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"KinematicLimits.{field}"):
        KinematicLimits(**{field: value})


def test_limits_allow_zero_separation_but_not_negative() -> None:
    assert KinematicLimits(separation_min_m=0.0).separation_min_m == 0.0
    with pytest.raises(ValueError, match="separation_min_m"):
        KinematicLimits(separation_min_m=-1.0)


# --- properties -----------------------------------------------------------------------------------


@given(
    speed=st.floats(0.0, 40.0),
    heading=st.floats(0.0, 2.0 * math.pi),
    v_max=st.floats(1.0, 50.0),
)
def test_constant_speed_is_flagged_exactly_when_its_norm_is_over_v_max(
    speed: float, heading: float, v_max: float
) -> None:
    t = np.linspace(0.0, 2.0, 9)
    vel = np.array([[speed * math.cos(heading), speed * math.sin(heading)]])
    pos = straight_line(t, np.array([[500.0, 500.0]]), vel)
    limits = KinematicLimits(speed_max_mps=v_max)
    report = validate_trajectory(t, pos, limits, checks=SPEED)
    measured = report.extremes[Quantity.SPEED]
    assert measured == pytest.approx(speed, rel=1e-9, abs=1e-9)
    assert report.ok == (measured <= v_max * (1.0 + 1e-9))
    if not report.ok:
        assert len(report.violations) == 1  # one run over the whole flight


@given(
    offsets=st.lists(st.floats(-0.5, 0.5), min_size=2, max_size=2),
    gap=st.floats(10.0, 100.0),
)
def test_separation_minimum_matches_a_brute_force_pairwise_distance(offsets: list[float], gap: float) -> None:
    t = np.linspace(0.0, 3.0, 31)
    start = np.array([[200.0, 200.0], [200.0 + gap, 200.0], [200.0, 200.0 + 2 * gap]])
    vel = np.array([[offsets[0], 0.0], [0.0, offsets[1]], [1.0, -1.0]])
    pos = straight_line(t, start, vel)
    report = validate_trajectory(t, pos, LIMITS, checks=frozenset({Quantity.SEPARATION}))
    brute = min(
        np.linalg.norm(pos[k, i] - pos[k, j]) for k in range(t.size) for i in range(3) for j in range(i)
    )
    assert report.extremes[Quantity.SEPARATION] == pytest.approx(brute, rel=1e-12)
    assert report.ok == (brute >= 50.0 * (1.0 - 1e-9))
