"""mec.rewards: the penalty, the UE and UAV rewards by hand, empty UAVs, collisions, region exits."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mec.channel import draw_channel_state
from mec.heuristic import heuristic_decisions
from mec.outcome import SlotDecisions, SlotOutcome, evaluate_slot
from mec.params import CollisionCombine, PenaltyShape, SystemParams
from mec.rewards import collision_penalty, compute_rewards, pair_distances_m, penalty
from mec.scenario import draw_positions
from mec.tasks import draw_tasks

HINGE, CEILING = PenaltyShape.HINGE, PenaltyShape.CEILING


def _params(k: int, m: int, **reward: object) -> SystemParams:
    p = SystemParams()
    return dataclasses.replace(
        p,
        scenario=dataclasses.replace(p.scenario, num_ues=k, num_uavs=m),
        reward=dataclasses.replace(p.reward, **reward),
    )


def _outcome(b: int, k: int, m: int, **given_fields: np.ndarray) -> SlotOutcome:
    """A SlotOutcome with the given fields and zeros (False) elsewhere."""
    values = {}
    for f in dataclasses.fields(SlotOutcome):
        per_uav = f.name in ("energy_uav_compute_j", "energy_uav_compute_wc_j", "num_served")
        shape = (b, m) if per_uav else (b, k)
        dtype = bool if f.name.startswith(("deadline_met", "transmitting")) else float
        dtype = np.int64 if f.name == "num_served" else dtype
        values[f.name] = np.asarray(given_fields.get(f.name, np.zeros(shape, dtype=dtype)))
    return SlotOutcome(**values)


def _decisions(association: list[list[int]], m: int) -> SlotDecisions:
    a = np.array(association, dtype=np.int64)
    b, k = a.shape
    return SlotDecisions(a, np.zeros((b, k)), np.ones((b, m)), np.ones((b, m, k)))


# --- the penalty ---------------------------------------------------------------------------------


def test_penalty_by_hand() -> None:
    assert penalty(0.5, 1.0, 1.0, HINGE) == 1.0
    assert penalty(1.0, 1.0, 1.0, HINGE) == 1.0
    assert math.isclose(penalty(1.5, 1.0, 1.0, HINGE), 2.0 - math.exp(-0.5))
    assert math.isclose(penalty(1.2, 1.0, 1.0, CEILING), 2.0 - math.exp(-1.0))
    assert math.isclose(penalty(2.0, 1.0, 1.0, CEILING), 2.0 - math.exp(-1.0))
    assert math.isclose(penalty(2.5, 1.0, 1.0, CEILING), 2.0 - math.exp(-2.0))
    assert penalty(0.99, 1.0, 1.0, CEILING) == 1.0
    assert penalty(np.inf, 1.0, 1.0, HINGE) == 2.0
    assert math.isclose(penalty(300.0, 100.0, 1000.0, HINGE), 2.0 - math.exp(-0.2))


def test_penalty_refuses_bad_input() -> None:
    with pytest.raises(ValueError, match="q"):
        penalty(1.0, 1.0, 0.0, HINGE)
    with pytest.raises(ValueError, match="NaN"):
        penalty(np.nan, 1.0, 1.0, HINGE)
    with pytest.raises(ValueError, match="PenaltyShape"):
        penalty(1.0, 1.0, 1.0, "hinge")  # type: ignore[arg-type]


@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.floats(1e-3, 1e6), st.floats(0.0, 1e3))
def test_penalty_invariants(r: float, p: float, q: float, step: float) -> None:
    for shape in (HINGE, CEILING):
        v = float(penalty(r, p, q, shape))
        assert 1.0 <= v <= 2.0
        assert float(penalty(r + step, p, q, shape)) >= v  # never rewards a larger violation
        if r <= p:
            assert v == 1.0
    assert float(penalty(r, p, q, CEILING)) >= float(penalty(r, p, q, HINGE))


# --- UE and UAV rewards by hand -----------------------------------------------------------------


def _hand_world() -> tuple:
    params = _params(3, 3)
    outcome = _outcome(
        1,
        3,
        3,
        energy_local_j=np.array([[0.1, 0.2, 0.3]]),
        energy_offload_j=np.array([[0.4, 0.5, 0.6]]),
        energy_uav_compute_j=np.array([[2.0, 1.0, 0.0]]),
        delay_wc_s=np.array([[0.5, 1.5, np.inf]]),
        delay_real_s=np.array([[9.0, 9.0, 9.0]]),  # rewards judge the worst case, not this
        num_served=np.array([[2, 1, 0]]),
    )
    decisions = _decisions([[0, 0, 1]], 3)
    ue = np.array([[[100.0, 300.0], [300.0, 100.0], [600.0, 650.0]]])
    uav = np.array([[[100.0, 100.0], [600.0, 600.0], [1010.0, 500.0]]])
    fly = np.array([[100.0, 120.0, 138.1]])
    return params, outcome, decisions, ue, uav, fly


def test_ue_rewards_by_hand() -> None:
    params, outcome, decisions, ue, uav, fly = _hand_world()
    terms = compute_rewards(params, outcome, decisions, ue, uav, fly)
    np.testing.assert_allclose(terms.ue_weighted_energy_j, [[0.5 + 1.02, 0.7 + 1.02, 0.9 + 1.21]], rtol=1e-12)
    np.testing.assert_allclose(terms.ue_penalty, [[1.0, 2.0 - math.exp(-0.5), 2.0]], rtol=1e-12)
    np.testing.assert_allclose(
        terms.ue_reward, [[-1.52, -1.72 * (2.0 - math.exp(-0.5)), -2.11 * 2.0]], rtol=1e-12
    )


def test_uav_rewards_by_hand() -> None:
    params, outcome, decisions, ue, uav, fly = _hand_world()
    terms = compute_rewards(params, outcome, decisions, ue, uav, fly)
    centroid_0 = 2.0 - math.exp(-(math.hypot(100.0, 100.0) - 100.0) / 1000.0)  # centroid (200, 200)
    np.testing.assert_allclose(terms.uav_energy_term, [[0.6 + 1.02, 0.9 + 1.21, 1.381]], rtol=1e-12)
    np.testing.assert_allclose(terms.uav_centroid_penalty, [[centroid_0, 1.0, 0.0]], rtol=1e-12)
    np.testing.assert_allclose(terms.uav_deadline_penalty, [[(3.0 - math.exp(-0.5)) / 2.0, 2.0, 1.0]])
    np.testing.assert_allclose(terms.uav_region_penalty, [[1.0, 1.0, 1.5]])
    np.testing.assert_array_equal(terms.uav_collision_penalty, [[1.0, 1.0, 1.0]])
    k1, k2 = params.reward.uav_energy_coef, params.reward.uav_distance_coef
    expected = [
        -(k1 * 1.62 + k2 * centroid_0) * (3.0 - math.exp(-0.5)) / 2.0,
        -(k1 * 2.11 + k2 * 1.0) * 2.0,
        -k1 * 1.381 * 1.5,  # empty: varpi E_fly only, no centroid term, P_T = 1, outside by 10 m
    ]
    np.testing.assert_allclose(terms.uav_reward, [expected], rtol=1e-12)


def test_reward_weights_enter_as_written() -> None:
    _, outcome, decisions, ue, uav, fly = _hand_world()
    weighted = _params(
        3, 3, energy_weight=0.1, uav_energy_weight=0.0, uav_energy_coef=2.0, uav_distance_coef=0.0
    )
    terms = compute_rewards(weighted, outcome, decisions, ue, uav, fly)
    np.testing.assert_allclose(terms.ue_weighted_energy_j, [[0.5 + 10.2, 0.7 + 10.2, 0.9 + 12.1]], rtol=1e-12)
    np.testing.assert_allclose(terms.uav_energy_term, [[0.6, 0.9, 0.0]], rtol=1e-12)
    np.testing.assert_allclose(
        terms.uav_reward, [[-1.2 * (3.0 - math.exp(-0.5)) / 2.0, -1.8 * 2.0, -0.0]], rtol=1e-12
    )


def test_infinite_energy_with_zero_energy_coefficient_makes_no_nan() -> None:
    _, outcome, decisions, ue, uav, fly = _hand_world()
    inf_outcome = dataclasses.replace(outcome, energy_offload_j=np.array([[np.inf, 0.5, 0.6]]))
    terms = compute_rewards(_params(3, 3, uav_energy_coef=0.0), inf_outcome, decisions, ue, uav, fly)
    assert not np.any(np.isnan(terms.uav_reward)) and not np.any(np.isnan(terms.ue_reward))
    assert terms.ue_reward[0, 0] == -np.inf


# --- collisions and region exits -----------------------------------------------------------------


def test_safe_uavs_have_collision_factor_exactly_one() -> None:
    p = _params(1, 3)
    safe = np.array([[[0.0, 0.0], [50.0, 0.0], [500.0, 500.0]]])  # 50 m is exactly d_min: still safe
    np.testing.assert_array_equal(collision_penalty(safe, p), [[1.0, 1.0, 1.0]])
    mean = _params(1, 3, collision_combine=CollisionCombine.MEAN)
    np.testing.assert_array_equal(collision_penalty(safe, mean), [[1.0, 1.0, 1.0]])


def test_one_close_pair() -> None:
    uav = np.array([[[0.0, 0.0], [30.0, 0.0], [500.0, 500.0]]])
    close = 2.0 - math.exp(-0.4)  # P(50, 30, 50)
    np.testing.assert_allclose(collision_penalty(uav, _params(1, 3)), [[close, close, 1.0]], rtol=1e-12)
    mean = collision_penalty(uav, _params(1, 3, collision_combine=CollisionCombine.MEAN))
    np.testing.assert_allclose(mean, [[(close + 1) / 2, (close + 1) / 2, 1.0]], rtol=1e-12)


def test_two_close_neighbours() -> None:
    uav = np.array([[[0.0, 0.0], [30.0, 0.0], [0.0, 40.0]]])  # UAVs 1 and 2 are exactly 50 m apart
    a, b = 2.0 - math.exp(-0.4), 2.0 - math.exp(-0.2)
    np.testing.assert_allclose(collision_penalty(uav, _params(1, 3)), [[a * b, a, b]], rtol=1e-12)
    mean = collision_penalty(uav, _params(1, 3, collision_combine=CollisionCombine.MEAN))
    np.testing.assert_allclose(mean, [[(a + b) / 2, (a + 1) / 2, (b + 1) / 2]], rtol=1e-12)
    ceiling = collision_penalty(uav, _params(1, 3, penalty_shape=CEILING))
    c = 2.0 - math.exp(-1.0)
    np.testing.assert_allclose(ceiling, [[c * c, c, c]], rtol=1e-12)


def test_collision_factor_is_one_without_a_separation_or_a_neighbour() -> None:
    p = _params(1, 2)
    no_sep = dataclasses.replace(p, flight=dataclasses.replace(p.flight, separation_min_m=0.0))
    np.testing.assert_array_equal(collision_penalty(np.zeros((1, 2, 2)), no_sep), [[1.0, 1.0]])
    np.testing.assert_array_equal(collision_penalty(np.zeros((2, 1, 2)), _params(1, 1)), [[1.0], [1.0]])


def test_collisions_and_region_exits_scale_the_uav_reward() -> None:
    params = _params(2, 2)
    outcome = _outcome(
        1,
        2,
        2,
        energy_local_j=np.array([[1.0, 1.0]]),
        num_served=np.array([[1, 1]]),
        delay_wc_s=np.ones((1, 2)),
    )
    decisions = _decisions([[0, 1]], 2)
    ue = np.array([[[0.0, 0.0], [0.0, 0.0]]])
    fly = np.zeros((1, 2))
    apart = compute_rewards(params, outcome, decisions, ue, np.array([[[0.0, 0.0], [0.0, 60.0]]]), fly)
    close = compute_rewards(params, outcome, decisions, ue, np.array([[[0.0, 0.0], [0.0, 25.0]]]), fly)
    factor = 2.0 - math.exp(-0.5)
    np.testing.assert_allclose(close.uav_collision_penalty, [[factor, factor]])
    np.testing.assert_allclose(close.uav_reward[0, 0], apart.uav_reward[0, 0] * factor, rtol=1e-12)
    out = compute_rewards(params, outcome, decisions, ue, np.array([[[-30.0, 1040.0], [0.0, 60.0]]]), fly)
    assert math.isclose(out.uav_region_penalty[0, 0], 1.0 + 50.0 / 20.0)
    assert out.uav_region_penalty[0, 1] == 1.0


def test_ceiling_versus_hinge_on_the_deadline() -> None:
    params, outcome, decisions, ue, uav, fly = _hand_world()
    hinge = compute_rewards(params, outcome, decisions, ue, uav, fly)
    ceil = compute_rewards(_params(3, 3, penalty_shape=CEILING), outcome, decisions, ue, uav, fly)
    np.testing.assert_allclose(ceil.ue_penalty, [[1.0, 2.0 - math.exp(-1.0), 2.0]], rtol=1e-12)
    assert ceil.ue_reward[0, 1] < hinge.ue_reward[0, 1]
    assert ceil.ue_reward[0, 0] == hinge.ue_reward[0, 0]


def test_bad_shapes_are_refused() -> None:
    params, outcome, decisions, ue, uav, fly = _hand_world()
    with pytest.raises(ValueError, match="energy_fly_j"):
        compute_rewards(params, outcome, decisions, ue, uav, fly[:, :2])
    with pytest.raises(ValueError, match="uav_xy_m"):
        compute_rewards(params, outcome, decisions, ue, uav[:, :2], fly)
    with pytest.raises(ValueError, match="energy_fly_j"):
        compute_rewards(params, outcome, decisions, ue, uav, -fly)
    with pytest.raises(ValueError, match="finite"):
        compute_rewards(params, outcome, decisions, ue, np.full_like(uav, np.nan), fly)


def test_rewards_of_a_real_slot_are_finite_and_negative() -> None:
    params = _params(8, 3)
    rng = np.random.default_rng(4)
    ue, uav = draw_positions(rng, 3, params)
    tasks = draw_tasks(rng, 3, params)
    channel = draw_channel_state(params, ue, uav, uav, rng)
    decisions = heuristic_decisions(params, ue, uav, channel, tasks)
    outcome = evaluate_slot(params, ue, channel, tasks, decisions)
    terms = compute_rewards(params, outcome, decisions, ue, uav, np.full((3, 3), 138.1))
    assert terms.ue_reward.shape == (3, 8) and terms.uav_reward.shape == (3, 3)
    assert np.all(np.isfinite(terms.ue_reward)) and np.all(terms.ue_reward < 0)
    assert np.all(np.isfinite(terms.uav_reward)) and np.all(terms.uav_reward < 0)


# --- the fast arithmetic against the plain one ---------------------------------------------------


def _plain_rewards(params, outcome, decisions, ue, uav, fly) -> dict[str, np.ndarray]:
    """The rewards written the straightforward way (masks over (B, K, M), einsum, np.linalg.norm)."""
    b = outcome.delay_wc_s.shape[0]
    m = outcome.num_served.shape[1]
    rw, t_max = params.reward, params.deadline_s
    assoc = decisions.association
    uav_energy = outcome.energy_uav_compute_j + fly
    ue_energy = outcome.energy_local_j + outcome.energy_offload_j
    ue_penalty = penalty(outcome.delay_wc_s, t_max, t_max, rw.penalty_shape)
    ue_weighted = ue_energy + rw.energy_weight * uav_energy[np.arange(b)[:, None], assoc]
    served = assoc[:, :, None] == np.arange(m)
    count = outcome.num_served.astype(np.float64)
    per_ue = np.maximum(count, 1.0)

    def mean_over_served(x):
        return np.where(served, x[:, :, None], 0.0).sum(axis=1) / per_ue

    energy_term = mean_over_served(ue_energy) + rw.uav_energy_weight * uav_energy
    centroid = np.einsum("bkm,bkc->bmc", served.astype(np.float64), ue) / per_ue[..., None]
    centroid_penalty = np.where(
        count > 0,
        penalty(np.linalg.norm(uav - centroid, axis=-1), rw.centroid_threshold_m, params.region_size_m,
                rw.penalty_shape),
        0.0,
    )
    deadline_penalty = np.where(count > 0, mean_over_served(ue_penalty), 1.0)
    region_penalty = 1.0 + np.linalg.norm(uav - np.clip(uav, 0.0, params.region_size_m), axis=-1) / (
        params.flight.speed_max_mps
    )
    diff = uav[:, :, None, :] - uav[:, None, :, :]
    pair = penalty(params.flight.separation_min_m, np.sqrt(np.einsum("bijc,bijc->bij", diff, diff)),
                   params.flight.separation_min_m, rw.penalty_shape)
    off = ~np.eye(m, dtype=bool)
    if m < 2:
        collision = np.ones((b, m))
    elif rw.collision_combine is CollisionCombine.PRODUCT:
        collision = np.where(off, pair, 1.0).prod(axis=2)
    else:
        collision = np.where(off, pair, 0.0).sum(axis=2) / (m - 1)
    uav_reward = (
        -(rw.uav_energy_coef * energy_term + rw.uav_distance_coef * centroid_penalty)
        * deadline_penalty * region_penalty * collision
    )
    return {
        "ue_reward": -ue_weighted * ue_penalty, "uav_reward": uav_reward, "ue_weighted_energy_j": ue_weighted,
        "ue_penalty": ue_penalty, "uav_energy_term": energy_term, "uav_centroid_penalty": centroid_penalty,
        "uav_deadline_penalty": deadline_penalty, "uav_region_penalty": region_penalty,
        "uav_collision_penalty": collision,
    }


@given(
    st.integers(1, 5), st.integers(1, 25), st.integers(1, 6), st.integers(0, 10_000),
    st.sampled_from(list(CollisionCombine)),
)
def test_rewards_are_the_plain_arithmetic_to_the_bit(b: int, k: int, m: int, seed: int, combine) -> None:
    # numpy sums a masked (B, K, M) array over K one UE after another when M > 1 and pairwise when
    # M = 1; the rewards' per-UAV sums must give those numbers exactly, whatever the shape.
    rng = np.random.default_rng(seed)
    params = _params(k, m, collision_combine=combine)
    assoc = rng.integers(0, m, (b, k))
    offload = rng.uniform(0.0, 2.0, (b, k))
    offload[rng.uniform(size=(b, k)) < 0.05] = np.inf  # a zero worst-case rate
    delay = rng.uniform(0.2, 3.0, (b, k))
    delay[rng.uniform(size=(b, k)) < 0.05] = np.inf
    outcome = _outcome(
        b, k, m,
        energy_local_j=rng.uniform(0.0, 1.0, (b, k)),
        energy_offload_j=offload,
        energy_uav_compute_j=rng.uniform(0.0, 3.0, (b, m)),
        delay_wc_s=delay,
        num_served=(assoc[:, :, None] == np.arange(m)).sum(axis=1),
    )
    decisions = SlotDecisions(assoc, np.zeros((b, k)), np.ones((b, m)), np.ones((b, m, k)))
    ue = rng.uniform(0.0, 1000.0, (b, k, 2))
    uav = rng.uniform(-100.0, 1100.0, (b, m, 2))
    if m > 1:
        uav[:, 1] = uav[:, 0] + rng.normal(0.0, 30.0, (b, 2))  # a close pair
    fly = rng.uniform(90.0, 140.0, (b, m))
    plain = _plain_rewards(params, outcome, decisions, ue, uav, fly)
    terms = compute_rewards(params, outcome, decisions, ue, uav, fly)
    for name, value in plain.items():
        np.testing.assert_array_equal(getattr(terms, name), value, err_msg=name)


def test_pair_distances_by_brute_force() -> None:
    xy = np.random.default_rng(2).uniform(-50.0, 1050.0, (3, 4, 2))
    d = pair_distances_m(xy)
    for b in range(3):
        for i in range(4):
            for j in range(4):
                assert math.isclose(d[b, i, j], math.hypot(*(xy[b, i] - xy[b, j])), rel_tol=1e-15)
