"""The planner's compiled array work (uavflight.guidance.profile_kernel) and its batched ruckig calls against
the numpy functions and the one-UAV-at-a-time calls they replace (planner.py keeps both)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rl.bench import _random_commands
from uavflight.guidance import planner as P
from uavflight.guidance import profile_kernel
from uavflight.guidance.limits import KinematicLimits

LIMITS = KinematicLimits()


class ReferencePlanner(P.JerkLimitedPlanner):
    """The planner as it was: numpy array work, one ruckig calculation per UAV."""

    _compiled = False

    def _solve(self, *args: np.ndarray) -> np.ndarray:
        return self._solve_each(*args)


def _states(rng: np.random.Generator, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """m random admissible-ish (v, a, target) in the MEC frame, with the planner's special cases among them:
    no acceleration, no velocity change, a0 on the rim of a_max, a0 along dv."""
    speed = rng.uniform(0.0, 19.0, m)[:, None]
    heading = rng.uniform(0.0, 2 * np.pi, (m, 3))
    unit = np.stack((np.cos(heading), np.sin(heading)), axis=-1)
    vel = speed * unit[:, 0]
    acc = rng.uniform(0.0, 3.0, m)[:, None] * unit[:, 1]
    target = rng.uniform(0.0, 20.0, m)[:, None] * unit[:, 2]
    acc[0::7] = 0.0
    target[1::7] = vel[1::7]
    acc[2::7] = LIMITS.accel_max_mps2 * unit[2::7, 1]
    acc[3::7] = 2.0 * (target[3::7] - vel[3::7]) / np.maximum(np.linalg.norm(target[3::7] - vel[3::7]), 1e-9)
    return vel, acc, target


def test_one_ruckig_calculation_for_many_uavs_gives_each_its_own_profile() -> None:
    """UAVs' axes as the degrees of freedom of one Ruckig, unsynchronised: every axis's phases and jerks are
    those of its own calculation, bit for bit, in batches of up to _RUCKIG_BATCH_UAVS and beyond."""
    rng = np.random.default_rng(1)
    planner = P.JerkLimitedPlanner(1, LIMITS)
    for m in (1, 5, P._RUCKIG_BATCH_UAVS, 3 * P._RUCKIG_BATCH_UAVS + 7):
        vel, acc, target = _states(rng, m)
        _, box, a_lim, j_lim = P._box_frames(vel, acc, target, LIMITS)
        rows = np.arange(m)
        batched = np.concatenate(
            [
                planner._solve(rows[s], box[s], a_lim[s], j_lim[s], vel[s], acc[s], target[s])
                for s in (slice(k, k + P._RUCKIG_BATCH_UAVS) for k in range(0, m, P._RUCKIG_BATCH_UAVS))
            ]
        )
        alone = planner._solve_each(rows, box, a_lim, j_lim, vel, acc, target)
        np.testing.assert_array_equal(batched, alone)
        assert not batched[..., [0, 1, 9, 10]].any()  # a0 inside the box: no brake pre-profile


def test_a_failing_batch_names_its_uav() -> None:
    planner = P.JerkLimitedPlanner(3, LIMITS)
    box = np.zeros((3, 3, 2))
    box[:, 2] = 1.0
    a_lim, j_lim = np.full((3, 2), 1.0), np.full((3, 2), 1.0)
    j_lim[1] = -1.0  # a negative jerk limit: ruckig refuses the input
    with pytest.raises(RuntimeError, match="UAV 1"):
        planner._solve(np.arange(3), box, a_lim, j_lim, np.zeros((3, 2)), np.zeros((3, 2)), np.ones((3, 2)))


def _profiles(rng: np.random.Generator, m: int) -> tuple[P.JerkProfiles, np.ndarray]:
    """Real ruckig plans of m random states, by the numpy construction: (profiles, their rows)."""
    vel, acc, target = _states(rng, m)
    _, box, a_lim, j_lim = P._box_frames(vel, acc, target, LIMITS)
    rows = P.JerkLimitedPlanner(1, LIMITS)._solve_each(np.arange(m), box, a_lim, j_lim, vel, acc, target)
    return P.JerkProfiles.from_rows(rows, np.zeros((m, 2)), box[:, 0], box[:, 1]), rows


def test_profiles_and_their_evaluation_are_the_numpy_ones_bit_for_bit() -> None:
    rng = np.random.default_rng(2)
    profiles, rows = _profiles(rng, 60)
    vel, acc = rng.normal(size=(60, 2)), rng.normal(size=(60, 2))
    pos = rng.normal(size=(60, 2))
    coef = np.empty((60, 2, profile_kernel.PIECES, 5))
    profile_kernel.from_rows(rows, pos, vel, acc, coef)
    np.testing.assert_array_equal(coef, P.JerkProfiles.from_rows(rows, pos, vel, acc).coef)
    times = np.concatenate((np.linspace(0.0, 3.0, 301), [0.0, 1e-12, profiles.duration_s.max() + 1.0]))
    out = np.empty((3, 60, times.size, 2))
    profile_kernel.evaluate(profiles.coef, times, out)
    for got, want in zip(out, profiles.at(times), strict=True):
        np.testing.assert_array_equal(got, want)


def test_the_box_frames_are_the_numpy_ones_to_rounding() -> None:
    """numpy multiplies complex numbers with fused multiply-adds and has its own absolute value: the frames
    agree to the last bits, not bit for bit."""
    rng = np.random.default_rng(3)
    vel, acc, target = _states(rng, 200)
    acc[10] = 0.0
    target[10] = vel[10]  # neither: any frame
    turn, box, a_lim, j_lim = P._box_frames(vel, acc, target, LIMITS)
    got = [np.empty((200, 2)), np.empty((200, 3, 2)), np.empty((200, 2)), np.empty((200, 2))]
    profile_kernel.box_frames(
        vel, acc, target, LIMITS.accel_max_mps2, LIMITS.speed_max_mps, LIMITS.jerk_max_mps3, P._BETA_MIN_RAD, *got
    )
    # With a0 along the frame's direction (along dv, or a0's own where dv = 0) the box may turn to either
    # side, mirror images: the side is the sign of a product of rounding errors. Those frames are held to
    # their plans below.
    clear = ~np.isin(np.arange(200) % 7, (1, 3))  # _states's rows of no dv, and of a0 along dv
    np.testing.assert_allclose(got[0][clear], P._as_xy(turn)[clear], rtol=0.0, atol=1e-14)
    for g, want in zip(got[1:], (box, a_lim, j_lim), strict=True):
        np.testing.assert_allclose(g[clear], want[clear], rtol=0.0, atol=1e-13)
    rows = np.arange(200)[~clear]
    planner = P.JerkLimitedPlanner(1, LIMITS)
    dense = np.linspace(0.0, 2.0, 201)
    plans = []
    for frame_turn, frame_box, frame_a, frame_j in ((P._as_complex(got[0]), got[1], got[2], got[3]),
                                                    (turn, box, a_lim, j_lim)):  # fmt: skip
        profile_rows = planner._solve_each(rows, frame_box[rows], frame_a[rows], frame_j[rows], vel, acc, target)
        profiles = P.JerkProfiles.from_rows(profile_rows, np.zeros((rows.size, 2)), frame_box[rows, 0],
                                            frame_box[rows, 1])  # fmt: skip
        plans.append(P._unturn(frame_turn[rows], np.stack(profiles.at(dense), axis=1)))
    np.testing.assert_allclose(plans[0], plans[1], rtol=0.0, atol=1e-9)


@settings(max_examples=40)
@given(
    speed=st.floats(0.0, 20.0),
    accel=st.floats(0.0, 5.0),
    angles=st.tuples(*(st.floats(0.0, 6.3),) * 2),
    rel_tol=st.sampled_from([0.0, 1e-12]),
)
def test_the_admissible_set_is_numpy_s(speed: float, accel: float, angles: tuple[float, float], rel_tol: float) -> None:
    vel = speed * np.array([[np.cos(angles[0]), np.sin(angles[0])]])
    acc = accel * np.array([[np.cos(angles[1]), np.sin(angles[1])]])
    out = np.empty(1, dtype=np.bool_)
    lim = LIMITS
    profile_kernel.admissible(
        vel, acc, lim.accel_max_mps2 * (1 + rel_tol), lim.speed_max_mps * (1 + rel_tol), lim.jerk_max_mps3, out
    )
    assert out[0] == P.admissible_mask(vel, acc, lim, rel_tol)[0]


def test_the_speed_check_decides_as_numpy_s_near_and_far_from_the_limit() -> None:
    """On real plans, at limits spread around each plan's own peak speed (where the decision is closest):
    the compiled check accepts exactly the plans the numpy one does."""
    rng = np.random.default_rng(4)
    profiles, _ = _profiles(rng, 300)
    peak = profiles.peak_speed_mps()
    for factor in (0.9, 0.999, 1.0 - 1e-9, 1.0 + 1e-9, 1.001, 1.1):
        for limit in (LIMITS.speed_max_mps, *(peak[:40] * factor)):
            got = np.empty(300, dtype=np.bool_)
            profile_kernel.speed_within(profiles.coef, limit * limit, P._UNITY_XY, got)
            np.testing.assert_array_equal(got, profiles.speed_within(limit))


@pytest.mark.parametrize("style", ["bench", "bang-bang", "slow"])
def test_the_planner_plans_what_the_numpy_planner_plans(style: str) -> None:
    """Whole slots, the shrink at v_max included: the same decisions (shrink scales, targets) and the same
    reference, sampled every millisecond, to 1e-9 (measured 2e-11 m after 300 slots: rounding of the box
    frames; a near-trivial plan's phase lengths may differ more, its trajectory not)."""
    n, slots = 12, 100
    rng = np.random.default_rng({"bench": 5, "bang-bang": 6, "slow": 7}[style])
    compiled, reference = P.JerkLimitedPlanner(n, LIMITS), ReferencePlanner(n, LIMITS)
    start = rng.uniform(0.0, 1000.0, (n, 2))
    compiled.reset(start)
    reference.reset(start)
    dense = np.linspace(0.0, 1.0, 1001)
    shrunk = 0
    for k in range(slots):
        if style == "bench":
            cmd = _random_commands(rng, 1, n, LIMITS.accel_max_mps2)[0]
        elif style == "bang-bang":
            heading = rng.uniform(0.0, 2 * np.pi, n)
            cmd = LIMITS.accel_max_mps2 * np.stack((np.cos(heading), np.sin(heading)), -1) * (-1) ** (k // 6)
        else:
            cmd = rng.uniform(-0.3, 0.3, (n, 2))
        a, b = reference.plan_slot(cmd), compiled.plan_slot(cmd)
        np.testing.assert_array_equal(b.shrink_scale, a.shrink_scale)
        np.testing.assert_allclose(b.target_vel_xy_mps, a.target_vel_xy_mps, rtol=0.0, atol=1e-9)
        for got, want in zip(b.sample(dense), a.sample(dense), strict=True):
            np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9)
        for name in ("end_pos_xy_m", "end_vel_xy_mps", "end_accel_xy_mps2", "pos_xy_m", "vel_xy_mps"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0.0, atol=1e-9, err_msg=name)
        shrunk += int((b.shrink_scale < 1.0).sum())
    if style != "slow":
        assert shrunk > 10  # the shrink was exercised


def test_the_two_fused_calls_compute_what_the_separate_ones_compute_bit_for_bit() -> None:
    """_plan_commands (the goal with the box frames in one kernel call; the profiles, their evaluation and the
    acceptance in another) against the goal in numpy, _plan and _acceptable, which the shrink still calls."""
    rng = np.random.default_rng(8)
    planner = P.JerkLimitedPlanner(1, LIMITS)
    refused = 0
    for m in (1, 7, 40, 3 * P._RUCKIG_BATCH_UAVS + 1):
        vel, acc, _ = _states(rng, m)
        cmd = _random_commands(rng, 1, m, LIMITS.accel_max_mps2)[0]
        plans, ok = planner._plan_commands(vel, acc, cmd)
        goal = vel + cmd * planner.slot_s
        speed = np.linalg.norm(goal, axis=1)
        v_max = LIMITS.speed_max_mps
        goal *= np.where(speed > v_max, v_max / np.where(speed > 0.0, speed, 1.0), 1.0)[:, None]
        separate = planner._plan(np.arange(m), vel, acc, goal)
        np.testing.assert_array_equal(plans.target, goal)
        np.testing.assert_array_equal(plans.turn, separate.turn)
        np.testing.assert_array_equal(plans.profiles.coef, separate.profiles.coef)
        for name in ("pos", "vel", "acc"):
            np.testing.assert_array_equal(getattr(plans, name), getattr(separate, name), err_msg=name)
        np.testing.assert_array_equal(ok, planner._acceptable(separate))
        refused += int((~ok).sum())
    assert refused > 0  # plans the shrink replans among them
