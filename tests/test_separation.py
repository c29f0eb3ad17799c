"""The separation guard (uavflight.guidance.separation): no pair of UAVs under d_min, in both flight modes; what it
did counted in the infos and metrics; the collision penalty scored on where the commands as given would have led.

The IDEAL checks use an independent model of the paper's kinematics written here: each slot's arc sampled densely
(every 10 ms), not the guard's closed-form minimum, and the stop simulated slot by slot.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from mec.config_io import with_overrides
from mec.core import EnvConfig, MecCore
from mec.env_parallel import parallel_env
from mec.params import ScenarioParams, SystemParams
from mec.rewards import collision_penalty, penalty
from missions import export, validate
from missions.tlog_tracks import read_tracks
from rl.config import TrainConfig
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.fleet.fleet import Fleet
from uavflight.guidance.fence import FenceMode, FenceParams, fence_command, fence_ideal
from uavflight.guidance.limits import KinematicLimits, Quantity, validate_trajectory
from uavflight.guidance.planner import JerkLimitedPlanner, admissible_mask
from uavflight.guidance.separation import (
    IdealMotion,
    ReferenceMotion,
    SeparationGuard,
    SeparationMode,
    SeparationParams,
    arc_min_distance_m,
    backed_off,
    braking_command,
    predict_stops,
)
from uavflight.mavlink.tlog import TlogWriter

LIMITS = KinematicLimits()
D_MIN = LIMITS.separation_min_m
GUARD = SeparationParams()
THRESHOLD = D_MIN + GUARD.margin_m
DENSE = np.linspace(0.0, 1.0, 101)  # every 10 ms of a 1 s slot, both ends


# --- an independent model of the paper's kinematics ------------------------------------------------------------


def ideal_slot(q, v, a, fence=True):
    """One slot of the paper's update (uavflight.fleet.ideal): the dense arc (N, 101, 2), end position, end velocity."""
    q1 = q + v + 0.5 * a
    v1 = v + a
    speed = np.linalg.norm(v1, axis=-1, keepdims=True)
    v1 = np.where(speed > LIMITS.speed_max_mps, v1 * LIMITS.speed_max_mps / np.maximum(speed, 1e-300), v1)
    if fence:
        q1, v1, _ = fence_ideal(q1, v1, LIMITS.region_size_m)
    a_arc = 2.0 * (q1 - q - v)  # the arc through the (fenced) end point
    t = DENSE[None, :, None]
    return q[:, None, :] + v[:, None, :] * t + 0.5 * a_arc[:, None, :] * t * t, q1, v1


def ideal_stop(q, v, fence=True):
    """Dense positions (N, T, 2) while braking (a = -v, capped at a_max) until at rest, 8 slots (4 suffice)."""
    arcs = []
    for _ in range(8):
        a = -v
        norm = np.linalg.norm(a, axis=-1, keepdims=True)
        a = np.where(norm > LIMITS.accel_max_mps2, a * LIMITS.accel_max_mps2 / np.maximum(norm, 1e-300), a)
        arc, q, v = ideal_slot(q, v, a, fence)
        arcs.append(arc)
    return np.concatenate(arcs, axis=1)


def pair_min(tracks):
    """Least distance over time of every pair of the tracks (N, T, 2): (N, N), inf on the diagonal."""
    d = np.linalg.norm(tracks[:, None] - tracks[None, :], axis=-1).min(axis=-1)
    np.fill_diagonal(d, np.inf)
    return d


def ideal_guard(m, params=GUARD):
    return SeparationGuard(1, m, params, LIMITS, 1.0, IdealMotion(LIMITS, 1.0, FenceParams()))


def reference_guard(m, params=GUARD):
    return SeparationGuard(1, m, params, LIMITS, 1.0, ReferenceMotion(LIMITS, 1.0, 10.0, FenceParams()))


# --- parts ------------------------------------------------------------------------------------------------------


def test_parameters_have_one_default_each_and_refuse_nonsense():
    assert FleetConfig().separation == SeparationParams(SeparationMode.PAIRS, 20.0, 4)
    with pytest.raises(ValueError, match="margin_m"):
        SeparationParams(margin_m=-1.0)
    with pytest.raises(ValueError, match="backoff_steps"):
        SeparationParams(backoff_steps=0)
    with pytest.raises(ValueError, match="mode"):
        SeparationParams(mode="pairs")
    with pytest.raises(ValueError, match="separation"):
        FleetConfig(separation=GUARD.margin_m)


def test_the_guard_is_reachable_from_the_command_line_config():
    config = with_overrides(TrainConfig(), {"env.fleet.separation.mode": "none", "env.fleet.separation.margin_m": "5"})
    assert config.env.fleet.separation == SeparationParams(SeparationMode.NONE, 5.0, 4)
    assert TrainConfig.from_json(config.to_json()) == config


@settings(max_examples=200, deadline=None)
@given(
    r0=st.tuples(*[st.floats(-100, 100)] * 2),
    w=st.tuples(*[st.floats(-40, 40)] * 2),
    c=st.tuples(*[st.floats(-10, 10)] * 2) | st.just((0.0, 0.0)),
)
def test_the_least_distance_on_an_arc_is_the_dense_minimum(r0, w, c):
    r0, w, c = (np.array([x]) for x in (r0, w, c))
    t = np.linspace(0.0, 1.0, 20001)[:, None]
    dense = np.linalg.norm(r0 + w * t + 0.5 * c * t * t, axis=-1).min()
    exact = arc_min_distance_m(r0, w, c, 1.0)[0]
    assert exact <= dense + 1e-9  # never above a sampled distance
    # and no lower than the samples allow: between samples 50 us apart the distance changes by at most the
    # relative speed (below ||w|| + ||c||) times 25 us.
    assert exact >= dense - (np.linalg.norm(w) + np.linalg.norm(c)) * 2.5e-5 - 1e-9


def test_braking_and_back_off_commands():
    v = np.array([[3.0, 4.0], [30.0, 40.0], [0.0, 0.0]])
    assert braking_command(v, 5.0, 1.0).tolist() == [[-3.0, -4.0], [-3.0, -4.0], [0.0, 0.0]]
    raw, brake = np.array([[5.0, 0.0], [0.0, 5.0]]), np.array([[-5.0, 0.0], [0.0, 0.0]])
    assert backed_off(raw, brake, np.array([0, 2]), 4).tolist() == [[5.0, 0.0], [0.0, 2.5]]
    assert backed_off(raw, brake, np.array([4, 4]), 4).tolist() == brake.tolist()


def test_the_ideal_stop_bound_holds():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(500, 2)) * 8.0
    v *= np.minimum(1.0, 20.0 / np.linalg.norm(v, axis=-1, keepdims=True))
    q = rng.uniform(0.0, 1000.0, size=(500, 2))
    travel = np.linalg.norm(ideal_stop(q, v) - q[:, None, :], axis=-1).max(axis=1)
    motion = IdealMotion(LIMITS, 1.0, FenceParams())
    assert np.all(travel <= motion.tail_travel_bound_m((q, v, np.zeros_like(v))) + 1e-9)


def random_reference_states(rng, limits, n):
    """n admissible reference states (v, a), a third accelerating along v and a third against it."""
    v = rng.normal(size=(n, 2))
    v *= rng.uniform(0.0, limits.speed_max_mps, (n, 1)) / np.linalg.norm(v, axis=1, keepdims=True)
    a = rng.normal(size=(n, 2))
    a *= rng.uniform(0.0, limits.accel_max_mps2, (n, 1)) / np.linalg.norm(a, axis=1, keepdims=True)
    k = n // 3
    along = v[:k] / np.maximum(np.linalg.norm(v[:k], axis=1, keepdims=True), 1e-9)
    a[:k] = along * rng.uniform(0.0, limits.accel_max_mps2, (k, 1))
    a[k : 2 * k] = -a[:k]
    ok = admissible_mask(v, a, limits)
    return v[ok], a[ok]


def stop_travel_ratio(limits, slot_s, n, seed):
    """Largest travel / bound of RUCKIG stops from random admissible states (each UAV alone in its world)."""
    rng = np.random.default_rng(seed)
    v, a = random_reference_states(rng, limits, n)
    motion = ReferenceMotion(limits, slot_s, 10.0, FenceParams(mode=FenceMode.NONE))
    state = (np.zeros_like(v), v, a)
    # All in one world with an unreachable threshold: every stop is predicted to the end.
    everyone = np.zeros(v.shape[0], dtype=np.intp)
    tracks = predict_stops(motion, state, everyone, np.arange(v.shape[0]), threshold_m=1e9)
    travel = np.linalg.norm(tracks - state[0][:, None, :], axis=-1).max(axis=1)
    return float(np.max(travel / np.maximum(motion.tail_travel_bound_m(state), 1e-12)))


def test_the_ruckig_stop_bound_holds_at_the_default_limits():
    assert stop_travel_ratio(LIMITS, 1.0, 300, 0) <= 0.75


@pytest.mark.slow
@pytest.mark.parametrize(
    ("limits", "slot_s"),
    [
        (KinematicLimits(), 1.0),
        (KinematicLimits(speed_max_mps=10.0), 1.0),
        (KinematicLimits(accel_max_mps2=2.0), 1.0),
        (KinematicLimits(jerk_max_mps3=2.0), 1.0),
        (KinematicLimits(speed_max_mps=30.0, accel_max_mps2=8.0, jerk_max_mps3=20.0), 1.0),
        (KinematicLimits(), 0.5),
        (KinematicLimits(), 2.0),
    ],
)
def test_the_ruckig_stop_bound_holds_at_other_limits(limits, slot_s):
    # The docstring of ReferenceMotion.tail_travel_bound_m quotes these: no stop beyond 0.7 of the bound.
    assert stop_travel_ratio(limits, slot_s, 2000, 1) <= 0.75


@pytest.mark.parametrize("mode", [FlightMode.IDEAL, FlightMode.RUCKIG])
def test_stops_cut_short_keep_every_distance_under_the_threshold_exact(mode):
    # predict_stops stops predicting a motion once it cannot matter: the distances it gives are those of the whole
    # stops wherever those are under the threshold, and at or above the threshold wherever those are.
    rng = np.random.default_rng(3)
    v, a = random_reference_states(rng, LIMITS, 40)
    q = rng.uniform(300.0, 700.0, size=(v.shape[0], 2))
    if mode is FlightMode.IDEAL:
        motion, a = IdealMotion(LIMITS, 1.0, FenceParams()), np.zeros_like(a)
    else:
        motion = ReferenceMotion(LIMITS, 1.0, 10.0, FenceParams())
    world = np.arange(v.shape[0]) // 8  # five worlds of eight
    uav = np.arange(v.shape[0])
    whole = predict_stops(motion, (q, v, a), world, uav, threshold_m=1e9)
    cut = predict_stops(motion, (q, v, a), world, uav, threshold_m=THRESHOLD)
    padded = np.concatenate((cut, np.repeat(cut[:, -1:], whole.shape[1] - cut.shape[1], axis=1)), axis=1)
    assert np.any(np.abs(padded - whole).max(axis=(1, 2)) > 1.0)  # some stops were cut short
    i, j = np.triu_indices(v.shape[0], k=1)
    same = world[i] == world[j]
    i, j = i[same], j[same]
    exact = motion.pair_min_distance_m(whole[i], whole[j])
    short = motion.pair_min_distance_m(padded[i], padded[j])
    under = exact < THRESHOLD
    assert under.any() and (~under).any()
    assert short[under] == pytest.approx(exact[under], abs=1e-9)
    assert np.all(short[~under] >= THRESHOLD)


# --- IDEAL: exact ---------------------------------------------------------------------------------------------


def _vectors(max_norm):
    return st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 2.0 * math.pi)).map(
        lambda rp: (max_norm * rp[0] * math.cos(rp[1]), max_norm * rp[0] * math.sin(rp[1]))
    )


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(
    st.integers(2, 4).flatmap(
        lambda m: st.tuples(
            st.lists(st.tuples(st.floats(0.0, 250.0), st.floats(0.0, 250.0)), min_size=m, max_size=m),
            st.lists(_vectors(LIMITS.speed_max_mps), min_size=m, max_size=m),
            st.lists(_vectors(LIMITS.accel_max_mps2), min_size=m, max_size=m),
        )
    )
)
def test_ideal_no_pair_comes_under_d_min_from_a_safe_start(drawn):
    # Feasible (a safe start): braking every UAV from here keeps every pair at d_min or more. Then the guarded
    # slot keeps every pair at d_min or more along its arcs, and the state it ends in is safe again, its pairs'
    # braking distances at least min(d_min + margin, what they were).
    q, v, a = (np.array(x, dtype=np.float64) for x in drawn)
    start_braking = pair_min(ideal_stop(q, v))
    assume(np.all(start_braking >= D_MIN + 1e-3))
    m = q.shape[0]
    applied, changed = ideal_guard(m).deconflict(q, v, np.zeros_like(v), a)
    assert np.all(np.linalg.norm(applied, axis=-1) <= LIMITS.accel_max_mps2 * (1 + 1e-12))
    assert np.array_equal(changed, np.any(applied != a, axis=1))
    arcs, q1, v1 = ideal_slot(q, v, applied)
    assert np.all(pair_min(arcs) >= D_MIN - 1e-3)
    end_braking = pair_min(ideal_stop(q1, v1))
    assert np.all(end_braking >= np.minimum(THRESHOLD, start_braking) - 1e-3)
    # A UAV whose every pair is too far apart to meet within the slot and the stops after it keeps its command:
    # each UAV stays within u + a_max / 2 + (u + a_max) + (u + a_max)^2 / (2 a_max) of where it is.
    u = np.linalg.norm(v, axis=-1)
    reach = u + 2.5 + (u + 5.0) + (u + 5.0) ** 2 / 10.0
    distance = np.linalg.norm(q[:, None] - q[None, :], axis=-1)
    np.fill_diagonal(distance, np.inf)
    far = np.all(distance > THRESHOLD + reach[:, None] + reach[None, :], axis=1)
    assert not np.any(changed & far)
    assert np.array_equal(applied[far], a[far])


def test_ideal_a_head_on_pair_is_deflected_and_held_apart():
    # 200 m apart, closing at 20 m/s, both accelerating at each other; a third UAV far off is left alone.
    q = np.array([[400.0, 500.0], [600.0, 500.0], [100.0, 900.0]])
    v = np.array([[10.0, 0.0], [-10.0, 0.0], [0.0, 0.0]])
    guard = ideal_guard(3)
    seen = []
    for _ in range(30):
        a = np.array([[5.0, 0.0], [-5.0, 0.0], [0.0, 3.0]])
        applied, changed = guard.deconflict(q, v, np.zeros_like(v), a)
        seen.append(changed)
        arcs, q, v = ideal_slot(q, v, applied)
        assert pair_min(arcs)[0, 1] >= THRESHOLD - 1e-6
    seen = np.array(seen)
    assert seen[:, 0].any() and seen[:, 1].any() and not seen[:, 2].any()
    # Without the guard the same commands take the pair through each other in the first few slots.
    q, v = np.array([[400.0, 500.0], [600.0, 500.0]]), np.array([[10.0, 0.0], [-10.0, 0.0]])
    arcs, _, _ = ideal_slot(q, v, np.array([[5.0, 0.0], [-5.0, 0.0]]))
    for _ in range(6):
        arcs, q, v = ideal_slot(q, v, np.array([[5.0, 0.0], [-5.0, 0.0]]))
        if pair_min(arcs)[0, 1] < D_MIN:
            break
    assert pair_min(arcs)[0, 1] < D_MIN


def test_ideal_a_pair_inside_the_margin_may_part_but_not_close():
    q = np.array([[500.0, 500.0], [555.0, 500.0]])
    zero = np.zeros((2, 2))
    guard = ideal_guard(2)
    closing, changed = guard.deconflict(q, zero, zero, np.array([[5.0, 0.0], [-5.0, 0.0]]))
    assert changed.all() and np.array_equal(closing, zero)  # both held: braking from rest is standing still
    parting, changed = guard.deconflict(q, zero, zero, np.array([[-5.0, 0.0], [5.0, 0.0]]))
    assert not changed.any() and parting.tolist() == [[-5.0, 0.0], [5.0, 0.0]]
    # Only the one closing is held when that is enough: UAV 1 moving away along y does not close.
    one, changed = guard.deconflict(q, zero, zero, np.array([[5.0, 0.0], [0.0, 5.0]]))
    assert changed.tolist() == [True, False] and one[1].tolist() == [0.0, 5.0]


# --- RUCKIG: the reference, exact; the flight, within the margin ----------------------------------------------------


class ReferenceChain:
    """The RUCKIG chain's ground side as the fleet runs it: the guard, the fence, the planner (no vehicles)."""

    def __init__(self, start_xy, vel=None, acc=None, params=GUARD):
        self.guard = reference_guard(start_xy.shape[0], params)
        self.planner = JerkLimitedPlanner(start_xy.shape[0], LIMITS, 1.0, 10.0)
        self.planner.reset(start_xy, vel, acc)

    def step(self, commands):
        p, v, a = self.planner.state
        applied, changed = self.guard.deconflict(p, v, a, commands)
        fenced, _ = fence_command(p, v, a, applied, 1.0, 1000.0, 5.0, 5.0, FenceParams())
        ref = self.planner.plan_slot(fenced)
        return ref.sample(np.linspace(0.0, 1.0, 201))[0], changed


def test_ruckig_a_head_on_pair_is_deflected_and_held_apart():
    chain = ReferenceChain(np.array([[400.0, 500.0], [600.0, 500.0], [100.0, 900.0]]))
    seen, least = [], np.inf
    for _ in range(30):
        dense, changed = chain.step(np.array([[5.0, 0.0], [-5.0, 0.0], [0.0, 3.0]]))
        seen.append(changed)
        least = min(least, np.linalg.norm(dense[0] - dense[1], axis=-1).min())
    seen = np.array(seen)
    assert seen[:, 0].any() and seen[:, 1].any() and not seen[:, 2].any()
    # Exact at the setpoints; between them (here every 5 ms) within 0.06 m.
    assert THRESHOLD - 0.06 <= least < THRESHOLD + 5.0


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(seed=st.integers(0, 2**32 - 1))
def test_ruckig_no_pair_comes_under_d_min_from_a_safe_start(seed):
    # Three UAVs in a 200 m square in random admissible reference states, random commands. Feasible: braking all
    # from here keeps every pair at d_min or more (predicted with the planner, every motion to the end). Then the
    # guarded slot's reference keeps every pair there, and so does braking after it.
    rng = np.random.default_rng(seed)
    v, a = random_reference_states(rng, LIMITS, 3)
    assume(v.shape[0] == 3)
    q = rng.uniform(400.0, 600.0, size=(3, 2))  # the guard acts in about a third
    motion = ReferenceMotion(LIMITS, 1.0, 10.0, FenceParams())
    everyone = np.zeros(3, dtype=np.intp)

    def braking_tracks(state):
        return predict_stops(motion, state, everyone, np.arange(3), threshold_m=1e9)

    assume(np.all(pair_min(braking_tracks((q, v, a))) >= D_MIN + 0.1))
    commands = np.array([[x * math.cos(h), x * math.sin(h)] for x, h in rng.uniform((0, 0), (5, 2 * math.pi), (3, 2))])
    chain = ReferenceChain(q, v, a)
    dense, _ = chain.step(commands)
    assert np.all(pair_min(dense) >= D_MIN - 0.06)
    assert np.all(pair_min(braking_tracks(chain.planner.state)) >= D_MIN - 0.06)


# --- whole episodes -------------------------------------------------------------------------------------------


def core_of(mode, separation=SeparationMode.PAIRS, num_worlds=1, slots=200, recorder=None):
    params = SystemParams(scenario=ScenarioParams(num_slots=slots))
    fleet = FleetConfig(mode=mode, separation=SeparationParams(mode=separation))
    return MecCore(EnvConfig(params=params, fleet=fleet), num_worlds=num_worlds, recorder=recorder)


def random_policy(core, rng, n):
    return rng.uniform(size=(core.num_worlds, core.params.num_uavs, core.layout.uav_action_dim))


def towards_the_centre(core, rng, n):
    """Every UAV at a_max towards the middle of the region: the bunching of a learned policy, at its worst."""
    xy = core.fleet.known_xy_m()
    heading = np.arctan2(500.0 - xy[..., 1], 500.0 - xy[..., 0])
    uav = np.ones((core.num_worlds, core.params.num_uavs, core.layout.uav_action_dim))
    uav[..., 1] = (heading / (2 * math.pi)) % 1.0
    return uav


def run(core, policy, seed=0, flown=False):
    """One episode: (slot infos, flights or None, episode summary)."""
    core.reset(seed)
    rng = np.random.default_rng(seed + 1)
    infos, flights = [], []
    while True:
        core.act_ues(rng.uniform(size=(core.num_worlds, core.params.num_ues, core.layout.ue_action_dim)))
        result = core.act_uavs(policy(core, rng, len(infos)))
        infos.append(result.info)
        if flown:
            flights.append(core.last_flight)
        if result.truncated:
            core.close()
            return infos, flights, result.episode


@pytest.mark.parametrize("policy", [random_policy, towards_the_centre])
def test_ideal_episodes_have_no_pair_under_d_min_and_count_the_interventions(policy):
    infos, _, episode = run(core_of(FlightMode.IDEAL, num_worlds=2), policy)
    assert sum(int(i.close_pairs.sum()) for i in infos) == 0
    flagged = sum(i.uav_deconflicted.sum(axis=1) for i in infos)
    assert flagged.min() > 0
    assert episode.separation_interventions.tolist() == flagged.tolist()
    assert episode.collisions.tolist() == [0.0, 0.0]
    # The same episodes without the guard: pairs under d_min.
    infos, _, episode = run(core_of(FlightMode.IDEAL, SeparationMode.NONE, num_worlds=2), policy)
    assert episode.collisions.min() > 0 and episode.separation_interventions.tolist() == [0.0, 0.0]


def test_the_collision_penalty_scores_where_the_commands_would_have_led():
    # Two UAVs at rest 52 m apart, both commanded at a_max towards each other. The guard holds them (braking from
    # rest is standing still: no back-off short of it keeps the 52 m), so no pair is under d_min; the commands
    # alone would have closed them to 52 - 2 x 2.5 = 47 m, and that is what P_c scores for both.
    params = SystemParams(scenario=ScenarioParams(num_ues=4, num_uavs=2, num_slots=3))
    for separation, held in ((SeparationMode.PAIRS, True), (SeparationMode.NONE, False)):
        fleet = FleetConfig(mode=FlightMode.IDEAL, separation=SeparationParams(mode=separation))
        core = MecCore(EnvConfig(params=params, fleet=fleet))
        core.reset(0)
        core.fleet.reset(np.array([[[500.0, 500.0], [552.0, 500.0]]]))
        core.act_ues(np.full((1, 4, 3), 0.5))
        uav = np.ones((1, 2, core.layout.uav_action_dim))
        uav[0, :, 1] = (0.0, 0.5)  # east, west
        result = core.act_uavs(uav)
        flight = core.last_flight
        expected = 2.0 - math.exp(-3.0 / 50.0)
        assert result.info.uav_collision_penalty[0] == pytest.approx([expected, expected], rel=1e-12)
        assert flight.unguarded_xy_m[0] == pytest.approx(np.array([[502.5, 500.0], [549.5, 500.0]]), abs=1e-9)
        assert flight.intended_xy_m[0] == pytest.approx(np.array([[502.5, 500.0], [549.5, 500.0]]), abs=1e-9)
        end = flight.pos_xyz_m[0, :, :2]
        assert result.info.uav_deconflicted[0].tolist() == [held, held]
        if held:
            assert end.tolist() == [[500.0, 500.0], [552.0, 500.0]] and result.info.close_pairs[0] == 0
        else:
            assert end == pytest.approx(flight.unguarded_xy_m[0]) and result.info.close_pairs[0] == 1
        core.close()
    # By hand through the reward itself: P_c follows collision_xy_m, the centroid term the positions flown.
    assert collision_penalty(np.array([[[0.0, 0.0], [0.0, 47.0]]]), params)[0] == pytest.approx([expected] * 2)
    assert penalty(50.0, 47.0, 50.0, params.reward.penalty_shape) == pytest.approx(expected)


def test_the_counts_reach_the_pettingzoo_infos():
    # Every UAV at a_max towards the middle: within a few slots the guard acts, and each UAV's info says so.
    env = parallel_env(config=EnvConfig(params=SystemParams(scenario=ScenarioParams(num_slots=40))), flight="ideal")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    flags, summary = [], None
    while env.agents:
        uav = towards_the_centre(env.core, rng, 0)[0]
        actions = {a: rng.uniform(size=env.action_space(a).shape) for a in env.agents if a.startswith("ue_")}
        actions |= {f"uav_{m}": uav[m] for m in range(env.core.params.num_uavs)}
        _, _, _, _, infos = env.step(actions)
        flags.append([infos[f"uav_{m}"]["deconflicted"] for m in range(env.core.params.num_uavs)])
        summary = env.last_result.episode
    env.close()
    assert np.sum(flags) > 0 and summary.separation_interventions[0] == np.sum(flags)


def test_metrics_have_the_column_and_files_written_before_it_are_still_read(tmp_path: Path):
    import csv

    from rl import compare, plot
    from rl.trainer import METRIC_COLUMNS

    assert METRIC_COLUMNS.index("separation_interventions") == METRIC_COLUMNS.index("fence_interventions") + 1
    # A metrics.csv of a run trained before the guard: every column but that one.
    old = [c for c in METRIC_COLUMNS if c != "separation_interventions"]
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.json").write_text(dataclasses.replace(TrainConfig(), episodes=2, n_envs=2).to_json())
    with (run_dir / "metrics.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=old)
        writer.writeheader()
        for episode in (1, 2):
            writer.writerow(dict.fromkeys(old, 0.0) | {"episode": episode, "ue_reward": -3.0 + episode})
    assert plot.read_run(run_dir).values["ue_reward"].tolist() == [-2.0, -1.0]
    assert compare.run_figures(run_dir, 2)[1]["ue_reward"] == -1.5


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("policy", [random_policy, towards_the_centre])
def test_ruckig_episodes_keep_the_flown_pairs_apart(policy, seed, tmp_path: Path):
    # The reference (every 10 ms), the true flown positions at every 10 ms physics step, the slot ends, and the
    # validator's noisy fixes. The module docstring of uavflight.guidance.separation quotes these six episodes.
    path = tmp_path / "m.tlog"
    recorder = TlogWriter(path)
    _, flights, episode = run(core_of(FlightMode.RUCKIG, recorder=recorder), policy, seed=seed, flown=True)
    recorder.close()
    assert episode.collisions.tolist() == [0.0] and episode.separation_interventions[0] > 0
    starts = flights[0].flown_pos_xyz_m[0, :, 0, :2]
    assert pair_min(starts[:, None, :]).min() >= THRESHOLD  # so the reference keeps the whole margin
    reference = np.concatenate([f.reference.sample(DENSE)[0] for f in flights], axis=1)
    assert pair_min(reference).min() >= THRESHOLD - 0.06
    times = np.concatenate([f.times_s[1:] for f in flights])
    flown = np.concatenate([f.flown_pos_xyz_m[0, :, 1:] for f in flights], axis=1)  # (M, T, 3), every 10 ms
    report = validate_trajectory(times, flown.transpose(1, 0, 2), LIMITS, checks=frozenset({Quantity.SEPARATION}))
    assert report.ok, report.summary()
    assert pair_min(flown[..., :2]).min() >= THRESHOLD - 2 * LIMITS.tracking_tolerance_m
    # The validator's fixes (GNSS noise, sigma 2.1 m per axis) too: the margin covers them.
    check = validate.validate_tracks(read_tracks(path), LIMITS)
    assert not [v for v in check.violations if v.quantity is Quantity.SEPARATION], check.summary()
    assert check.report.extremes[Quantity.SEPARATION] >= D_MIN


@pytest.mark.slow
def test_an_exported_random_mission_passes_the_validator(tmp_path: Path, run_main):
    out = tmp_path / "m.tlog"
    done = run_main(export.main, "--policy", "random", "--slots", "200", "--seed", "0", "--out", out, "--no-progress")
    assert done.returncode == 0, done.stderr
    assert "collisions 0" in done.stdout and "separation interventions" in done.stdout
    checked = run_main(validate.main, out)
    assert checked.returncode == 0, checked.stdout


@pytest.mark.slow
def test_an_exported_checkpoint_mission_passes_the_validator(tmp_path: Path, run_main, tiny_run: Path):
    out = tmp_path / "m.tlog"
    checkpoint = tiny_run / "checkpoint.pt"
    done = run_main(export.main, "--checkpoint", checkpoint, "--flight", "ruckig", "--out", out, "--no-progress")
    assert done.returncode == 0, done.stderr
    checked = run_main(validate.main, out)
    assert checked.returncode == 0, checked.stdout


def test_a_ruckig_fleet_reports_the_commands_as_given_and_as_its_chain_s_guard_flew_them():
    # RUCKIG: the chain guards on its planner's reference state; intended_xy_m is that of the command as given,
    # flown_accel_xy_mps2 the guard's commands (changed exactly where deconflicted).
    fleet = Fleet(1, 2, limits=LIMITS, config=FleetConfig(mode=FlightMode.RUCKIG))
    fleet.reset(np.array([[[450.0, 500.0], [550.0, 500.0]]]), seed=0)
    chain = fleet._backend
    for _ in range(4):
        ref_pos, ref_vel, _ = chain.planner.state
        commands = np.array([[[5.0, 0.0], [-5.0, 0.0]]])
        flight = fleet.step(commands)
        assert flight.intended_xy_m[0] == pytest.approx(ref_pos + ref_vel + 0.5 * commands[0], abs=1e-9)
        assert np.array_equal(chain.planner.state[0], flight.reference.end_pos_xy_m)
        assert flight.deconflicted.shape == (1, 2) and flight.unguarded_xy_m.shape == (1, 2, 2)
        changed = np.any(flight.flown_accel_xy_mps2 != commands, axis=-1)
        assert np.array_equal(changed, flight.deconflicted)
    assert flight.deconflicted.all()
    fleet.close()
    # With the guard off nothing is flagged and the scored positions are the flown ones.
    config = FleetConfig(mode=FlightMode.IDEAL, separation=dataclasses.replace(GUARD, mode=SeparationMode.NONE))
    fleet = Fleet(1, 2, limits=LIMITS, config=config)
    fleet.reset(np.array([[[450.0, 500.0], [550.0, 500.0]]]))
    flight = fleet.step(np.array([[[5.0, 0.0], [-5.0, 0.0]]]))
    assert not flight.deconflicted.any()
    assert np.array_equal(flight.unguarded_xy_m, flight.pos_xyz_m[..., :2])


def test_worker_processes_guard_their_worlds_as_one_process_guards_them_all():
    # Each RUCKIG chain guards its own worlds: split over two worker processes, 4 bunching worlds take the same
    # decisions, fly the same commands and end in the same places as in one process, bit for bit.
    runs = []
    for workers in (1, 2):
        params = SystemParams(scenario=ScenarioParams(num_slots=25))
        fleet = FleetConfig(mode=FlightMode.RUCKIG, workers=workers)
        core = MecCore(EnvConfig(params=params, fleet=fleet), num_worlds=4)
        _, flights, _ = run(core, towards_the_centre, seed=3, flown=True)
        runs.append(flights)
    one, two = runs
    assert sum(int(f.deconflicted.sum()) for f in one) > 10
    for a, b in zip(one, two, strict=True):
        assert np.array_equal(a.deconflicted, b.deconflicted)
        assert np.array_equal(a.flown_accel_xy_mps2, b.flown_accel_xy_mps2)
        assert np.array_equal(a.unguarded_xy_m, b.unguarded_xy_m)
        assert np.array_equal(a.reference.end_pos_xy_m, b.reference.end_pos_xy_m)
