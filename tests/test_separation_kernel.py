"""The compiled separation guard (uavflight.guidance.separation_kernel, SeparationKernel.NUMBA) against the numpy
reference (SeparationKernel.NUMPY, separation.py's _Deconfliction and predict_stops): the same commands, the same
counts, the same scored positions over whole random episodes of both flight modes; its parts against theirs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rl.bench import _random_commands
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.fleet.fleet import Fleet
from uavflight.guidance import separation_kernel
from uavflight.guidance.fence import FenceMode, FenceParams, fence_command
from uavflight.guidance.limits import KinematicLimits
from uavflight.guidance.planner import JerkLimitedPlanner
from uavflight.guidance.separation import (
    IdealMotion,
    ReferenceMotion,
    SeparationGuard,
    SeparationKernel,
    SeparationParams,
    arc_min_distance_m,
)

LIMITS = KinematicLimits()
M = 5


DEFAULT = SeparationParams()


def _pair(b: int, motion, params: SeparationParams = DEFAULT, limits: KinematicLimits = LIMITS):
    """The guard both ways for b worlds of M UAVs: (compiled, reference)."""
    return tuple(
        SeparationGuard(b, M, dataclasses.replace(params, kernel=kernel), limits, 1.0, motion)
        for kernel in (SeparationKernel.NUMBA, SeparationKernel.NUMPY)
    )


def _towards_the_centre(xy: np.ndarray, rng: np.random.Generator, a_max: float) -> np.ndarray:
    """a_max towards the middle of the region, a little noise on the heading: the bunching of a learned policy."""
    heading = np.arctan2(500.0 - xy[:, 1], 500.0 - xy[:, 0]) + rng.normal(0.0, 0.3, xy.shape[0])
    return a_max * np.stack((np.cos(heading), np.sin(heading)), axis=-1)


def _same(compiled, reference, state, commands) -> tuple[np.ndarray, int]:
    got, got_changed = compiled.deconflict(*state, commands)
    want, want_changed = reference.deconflict(*state, commands)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_changed, want_changed)
    return got, int(want_changed.sum())


def _ideal_episode(
    b: int, slots: int, seed: int, policy: str, params: SeparationParams = DEFAULT, limits: KinematicLimits = LIMITS
) -> tuple[int, SeparationGuard]:
    """An episode of the paper's kinematics (uavflight.fleet.ideal's update) deconflicted both ways, slot by slot
    from the same states; how many commands the guard changed, and the compiled guard."""
    compiled, reference = _pair(b, IdealMotion(limits, 1.0, FenceParams()), params, limits)
    rng = np.random.default_rng(seed)
    q, v = rng.uniform(100.0, 900.0, (b * M, 2)), np.zeros((b * M, 2))
    changed = 0
    for _ in range(slots):
        if policy == "centre":
            commands = _towards_the_centre(q, rng, limits.accel_max_mps2)
        else:
            commands = _random_commands(rng, b, M, limits.accel_max_mps2).reshape(-1, 2)
        flown, count = _same(compiled, reference, (q, v, np.zeros_like(v)), commands)
        changed += count
        motion = compiled.motion
        _, (q, v, _) = motion.first_slot((q, v, np.zeros_like(v)), flown)
    return changed, compiled


def _reference_episode(
    b: int, slots: int, seed: int, policy: str, params: SeparationParams = DEFAULT, limits: KinematicLimits = LIMITS
) -> tuple[int, SeparationGuard]:
    """An episode of the RUCKIG chain's ground side as the fleet runs it (the guard from the reference state,
    the fence, the planner), deconflicted both ways slot by slot; how many commands the guard changed, and the
    compiled guard."""
    compiled, reference = _pair(b, ReferenceMotion(limits, 1.0, 10.0, FenceParams()), params, limits)
    rng = np.random.default_rng(seed)
    planner = JerkLimitedPlanner(b * M, limits)
    planner.reset(rng.uniform(100.0, 900.0, (b * M, 2)))
    changed = 0
    for _ in range(slots):
        p, v, a = planner.state
        if policy == "centre":
            commands = _towards_the_centre(p, rng, limits.accel_max_mps2)
        else:
            commands = _random_commands(rng, b, M, limits.accel_max_mps2).reshape(-1, 2)
        flown, count = _same(compiled, reference, (p, v, a), commands)
        changed += count
        fenced, _ = fence_command(p, v, a, flown, 1.0, limits.region_size_m, limits.accel_max_mps2,
                                  limits.jerk_max_mps3, FenceParams())  # fmt: skip
        planner.plan_slot(fenced)
    return changed, compiled


# --- whole episodes ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("policy", ["centre", "random"])
def test_ideal_episodes_take_the_same_decisions(policy: str) -> None:
    assert _ideal_episode(2, 100, 0, policy)[0] > 0


@pytest.mark.parametrize(
    ("params", "limits"),
    [
        (SeparationParams(backoff_steps=1), LIMITS),
        (SeparationParams(backoff_steps=3, margin_m=0.0), LIMITS),
        (SeparationParams(), KinematicLimits(accel_max_mps2=2.0)),
    ],
)
def test_ideal_episodes_take_the_same_decisions_at_other_settings(params, limits) -> None:
    changed, guard = _ideal_episode(2, 60, 3, "centre", params, limits)
    assert changed > 0
    if limits.accel_max_mps2 == 2.0:  # braking from v_max takes 10 slots: the track store grew past its first size
        assert guard._compiled.store.shape[2] > 2 + 8


@pytest.mark.parametrize("policy", ["centre", "random"])
def test_ruckig_episodes_take_the_same_decisions(policy: str) -> None:
    assert _reference_episode(2, 40, 0, policy)[0] > 0


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["centre", "random"])
@pytest.mark.parametrize("seed", [1, 2])
def test_long_episodes_take_the_same_decisions(policy: str, seed: int) -> None:
    assert _ideal_episode(4, 200, seed, policy)[0] > 0
    assert _reference_episode(4, 200, seed, policy)[0] > 0
    assert _reference_episode(2, 80, seed, policy, SeparationParams(backoff_steps=2, margin_m=5.0))[0] > 0


@pytest.mark.slow
def test_ruckig_stops_longer_than_the_first_store_take_the_same_decisions() -> None:
    changed, guard = _reference_episode(2, 60, 3, "centre", limits=KinematicLimits(accel_max_mps2=2.0))
    assert changed > 0 and guard._compiled.store.shape[2] > guard._compiled._rows(8)


@pytest.mark.parametrize("mode", [FlightMode.IDEAL, FlightMode.RUCKIG])
def test_a_fleet_flies_the_same_slots_with_either_guard(mode: FlightMode) -> None:
    # The fleet itself, B = 2 worlds: the flown positions, the counts and the positions the collision penalty
    # scores are the same, number for number (RUCKIG: the whole chain, vehicles and MAVLink included).
    slots = 50 if mode is FlightMode.IDEAL else 25
    fleets = [
        Fleet(2, M, limits=LIMITS, config=FleetConfig(mode=mode, separation=SeparationParams(kernel=kernel)))
        for kernel in (SeparationKernel.NUMBA, SeparationKernel.NUMPY)
    ]
    rng = np.random.default_rng(4)
    start = rng.uniform(300.0, 700.0, (2, M, 2))
    for fleet in fleets:
        fleet.reset(start, seed=4)
    flagged = 0
    for _ in range(slots):
        commands = _towards_the_centre(fleets[0].known_xy_m().reshape(-1, 2), rng, LIMITS.accel_max_mps2)
        compiled, reference = (fleet.step(commands.reshape(2, M, 2)) for fleet in fleets)
        for name in ("deconflicted", "unguarded_xy_m", "intended_xy_m", "pos_xyz_m", "pos_est_xyz_m"):
            np.testing.assert_array_equal(getattr(compiled, name), getattr(reference, name), err_msg=name)
        flagged += int(compiled.deconflicted.sum())
    for fleet in fleets:
        fleet.close()
    assert flagged > 0


# --- parts ---------------------------------------------------------------------------------------------------


def test_the_kernel_is_a_parameter_with_one_default() -> None:
    assert SeparationParams().kernel is SeparationKernel.NUMBA
    with pytest.raises(ValueError, match="kernel"):
        SeparationParams(kernel="numba")


def _cfg(motion) -> np.ndarray:
    return SeparationGuard(1, 2, SeparationParams(), LIMITS, 1.0, motion).kernel_parameters


_finite = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    pos=st.tuples(st.floats(-50.0, 1050.0), st.floats(-50.0, 1050.0)) | st.sampled_from([(0.0, 1000.0), (10.0, 990.0)]),
    vel=st.tuples(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0)) | st.just((-0.0, 0.0)),
    acc=st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0)) | st.just((0.0, -0.0)),
    cmd=st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0)),
)
def test_the_compiled_fence_is_fence_command_bit_for_bit(pos, vel, acc, cmd) -> None:
    arrays = [np.array([x], dtype=np.float64) for x in (pos, vel, acc, cmd)]
    want, _ = fence_command(*arrays, 1.0, LIMITS.region_size_m, LIMITS.accel_max_mps2, LIMITS.jerk_max_mps3,
                            FenceParams())  # fmt: skip
    got = np.empty((1, 2))
    separation_kernel.fence_commands(*arrays, _cfg(ReferenceMotion(LIMITS, 1.0, 10.0, FenceParams())), got)
    assert got.tobytes() == want.tobytes()  # the signs of zeros too


@settings(max_examples=400, deadline=None)
@given(
    r0=st.tuples(st.floats(-150, 150), st.floats(-150, 150)),
    w=st.tuples(st.floats(-40, 40), st.floats(-40, 40)) | st.just((0.0, 0.0)),
    c=st.tuples(st.floats(-10, 10), st.floats(-10, 10)) | st.just((0.0, 0.0)) | st.just((1e-7, -1e-7)),
)
def test_the_compiled_least_distance_on_an_arc_is_the_reference_one(r0, w, c) -> None:
    # Below the threshold exact; the roots of the cubic are found another way, so to rounding; without the cubic
    # (no relative acceleration) and above the threshold (the lower bound) the very same number.
    cfg = _cfg(IdealMotion(LIMITS, 1.0, FenceParams()))
    threshold = cfg[separation_kernel.C_THRESHOLD]
    r0, w, c = (np.array([x], dtype=np.float64) for x in (r0, w, c))
    want = arc_min_distance_m(r0, w, c, 1.0, threshold)[0]
    got = np.empty(1)
    separation_kernel.arc_min_distances(np.concatenate((r0, w, c), axis=1), cfg, got)
    if not np.any(c):
        assert got[0] == want
    else:
        assert got[0] == pytest.approx(want, rel=1e-12, abs=1e-12)
    assert (got[0] < threshold) == (want < threshold) or abs(want - threshold) < 1e-9


def test_plan_states_is_reset_then_plan_slot_number_for_number() -> None:
    # From random states in and at the rim of the admissible set, with commands that make the planner shrink.
    rng = np.random.default_rng(7)
    n = 300
    planner = JerkLimitedPlanner(n, LIMITS)
    lean = JerkLimitedPlanner(1, LIMITS)
    planner.reset(rng.uniform(0.0, 1000.0, (n, 2)))
    shrunk = 0
    for _ in range(12):
        pos, vel, acc = planner.state
        commands = _random_commands(rng, 1, n, LIMITS.accel_max_mps2)[0]
        points, end_vel, end_acc = lean.plan_states(pos, vel, acc, commands)
        ref = planner.plan_slot(commands)
        np.testing.assert_array_equal(points[:, :-1], ref.pos_xy_m)
        np.testing.assert_array_equal(points[:, -1], ref.end_pos_xy_m)
        np.testing.assert_array_equal(end_vel, ref.end_vel_xy_mps)
        np.testing.assert_array_equal(end_acc, ref.end_accel_xy_mps2)
        shrunk += int((ref.shrink_scale < 1.0).sum())
    assert shrunk > 0


@pytest.mark.parametrize("fence", [FenceMode.REGION, FenceMode.NONE])
def test_ruckig_without_the_fence_and_with_bad_input(fence: FenceMode) -> None:
    compiled, reference = _pair(1, ReferenceMotion(LIMITS, 1.0, 10.0, FenceParams(mode=fence)))
    q = np.array([[400.0, 500.0], [470.0, 500.0], [100.0, 100.0], [900.0, 900.0], [500.0, 560.0]])
    v = np.array([[8.0, 0.0], [-8.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, -5.0]])
    a = np.zeros_like(v)
    _, count = _same(compiled, reference, (q, v, a), np.array([[5.0, 0.0], [-5.0, 0.0], [0, 0], [0, 0], [0, -5.0]]))
    assert count > 0
    # A state outside the admissible set, or a command over a_max: the same error either way.
    for state, commands in (((q, v * 3.0, a), np.zeros_like(v)), ((q, v, a), np.full_like(v, 5.0))):
        messages = []
        for guard in (compiled, reference):
            with pytest.raises(ValueError) as caught:
                guard.deconflict(*state, commands)
            messages.append(str(caught.value))
        assert messages[0] == messages[1]
