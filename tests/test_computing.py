"""mec.computing (delays, DVFS, energies), and the slot outcome built on it (mec.outcome, mec.tasks)."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mec.channel import ChannelState, draw_channel_state
from mec.computing import (
    DEADLINE_RTOL,
    dvfs_frequency_hz,
    local_delay_s,
    local_energy_j,
    meets_deadline,
    planned_and_realised_costs,
    service_cost,
    service_delay_s,
    split_bits,
    transmission_delay_s,
    transmission_energy_j,
    uav_compute_delay_s,
    uav_compute_energy_j,
    uav_frequencies_hz,
    work_time_s,
)
from mec.heuristic import heuristic_decisions
from mec.outcome import SlotDecisions, evaluate_slot, worst_case_rates
from mec.params import SystemParams, TaskParams
from mec.scenario import draw_positions
from mec.tasks import TaskBatch, draw_tasks

P = SystemParams()


def test_split_bits() -> None:
    local, offload = split_bits(np.array([[4e6, 4e6, 3e6]]), np.array([[0.0, 0.25, 1.0]]))
    np.testing.assert_array_equal(local, [[4e6, 3e6, 0.0]])
    np.testing.assert_array_equal(offload, [[0.0, 1e6, 3e6]])
    with pytest.raises(ValueError, match="rho"):
        split_bits(np.array([[1.0]]), np.array([[1.5]]))
    with pytest.raises(ValueError, match="size_bits"):
        split_bits(np.array([[-1.0]]), np.array([[0.5]]))


def test_dvfs_picks_the_slowest_clock_that_meets_the_deadline() -> None:
    # 1 Mbit at 520 cycles/bit is 5.2e8 cycles: 0.52 GHz meets 1 s; 2 Mbit needs 1.04 GHz, capped at 1 GHz.
    f = dvfs_frequency_hz(np.array([[1e6, 2e6, 0.0]]), np.array([[520.0, 520.0, 520.0]]), P)
    np.testing.assert_allclose(f, [[5.2e8, 1e9, 0.0]], rtol=1e-15)
    short = SystemParams(tasks=TaskParams(deadline_s=0.5))
    np.testing.assert_allclose(dvfs_frequency_hz(np.array([[1e6]]), np.array([[400.0]]), short), [[8e8]])


def test_local_delay_and_energy_by_hand() -> None:
    bits, f = np.array([[1e6]]), np.array([[5.2e8]])
    assert math.isclose(local_delay_s(bits, np.array([[520.0]]), f)[0, 0], 1.0, rel_tol=1e-15)
    assert math.isclose(local_delay_s(bits, np.array([[510.0]]), f)[0, 0], 510.0 / 520.0, rel_tol=1e-15)
    # kappa d c f^2 = 1e-28 * 5.1e8 * (5.2e8)^2 = 1.37904e-2 J.
    assert math.isclose(local_energy_j(bits, np.array([[510.0]]), f, P)[0, 0], 1.37904e-2, rel_tol=1e-12)


def test_offload_delay_and_energy_by_hand() -> None:
    bits = np.array([[2e6]])
    assert math.isclose(transmission_delay_s(bits, np.array([[4e6]]))[0, 0], 0.5, rel_tol=1e-15)
    assert math.isclose(transmission_energy_j(bits, np.array([[4e6]]), P)[0, 0], 0.25, rel_tol=1e-15)
    # 2e6 bits * 520 cycles/bit = 1.04e9 cycles at 2.5 GHz: 0.416 s; 1e-28 * 1.04e9 * 6.25e18 = 0.65 J.
    assert math.isclose(uav_compute_delay_s(bits, np.array([[520.0]]), np.array([[2.5e9]]))[0, 0], 0.416)
    assert math.isclose(uav_compute_energy_j(bits, np.array([[520.0]]), np.array([[2.5e9]]), P)[0, 0], 0.65)


def test_nothing_to_do_costs_nothing_and_stopped_stages_are_infinite() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(all="raise"):
            t = work_time_s(np.array([0.0, 0.0, 5.0, 5.0]), np.array([0.0, 3.0, 0.0, 2.0]))
            np.testing.assert_array_equal(t, [0.0, 0.0, np.inf, 2.5])
            assert transmission_energy_j(np.array([[1e6]]), np.array([[0.0]]), P)[0, 0] == np.inf
            assert transmission_energy_j(np.array([[0.0]]), np.array([[0.0]]), P)[0, 0] == 0.0
            assert (
                uav_compute_delay_s(np.array([[1e6]]), np.array([[500.0]]), np.array([[0.0]]))[0, 0] == np.inf
            )
            assert (
                uav_compute_energy_j(np.array([[1e6]]), np.array([[500.0]]), np.array([[0.0]]), P)[0, 0]
                == 0.0
            )
    with pytest.raises(ValueError, match="speed"):
        work_time_s(np.array([1.0]), np.array([-1.0]))


def test_service_delay_runs_the_parts_in_parallel() -> None:
    d = service_delay_s(np.array([0.5, 0.1, np.inf]), np.array([0.416, 0.1, 0.0]), np.array([1.0, 0.3, 0.2]))
    np.testing.assert_allclose(d, [1.0, 0.3, np.inf])


def test_deadline_check_has_only_rounding_slack() -> None:
    t = np.array([1.0, 1.0 + 0.5 * DEADLINE_RTOL, 1.0 + 1e-6, np.inf])
    np.testing.assert_array_equal(meets_deadline(t, P), [True, True, False, False])


def test_service_cost_of_one_task_by_hand() -> None:
    # d = 4 Mbit, rho = 0.5, c_wc = 520, c = 510, R = 4 Mbit/s, f_u = 2.5 GHz.
    one = np.array([[1.0]])
    cost = service_cost(4e6 * one, 0.5 * one, 510.0 * one, 520.0 * one, 4e6 * one, 2.5e9 * one, P)
    assert math.isclose(cost.ue_freq_hz[0, 0], 1e9)  # 2e6 * 520 = 1.04e9 cycles: capped
    assert math.isclose(cost.local_delay_s[0, 0], 1.02)  # 2e6 * 510 / 1e9
    assert math.isclose(cost.transmission_delay_s[0, 0], 0.5)
    assert math.isclose(cost.uav_compute_delay_s[0, 0], 2e6 * 510 / 2.5e9)
    assert math.isclose(cost.delay_s[0, 0], 1.02)
    assert math.isclose(cost.local_energy_j[0, 0], 1e-28 * 2e6 * 510 * 1e18)
    assert math.isclose(cost.transmission_energy_j[0, 0], 0.25)
    assert math.isclose(cost.uav_compute_energy_j[0, 0], 1e-28 * 510 * 2e6 * 6.25e18)


def test_uav_frequencies_by_hand() -> None:
    association = np.array([[0, 0, 1, 0]])
    share = np.array([[0.5, 1.0]])
    split = np.array([[[1.0, 3.0, 9.0, 0.0], [5.0, 5.0, 0.2, 5.0]]])  # UAV 0 serves 0, 1, 3; UAV 1 serves 2
    f = uav_frequencies_hz(association, share, split, P)
    np.testing.assert_allclose(f, [[1.25e9, 3.75e9, 1e10, 0.0]], rtol=1e-15)
    # A UAV whose served UEs all weigh 0 gives none of them CPU (and makes no NaN).
    f0 = uav_frequencies_hz(association, share, np.zeros((1, 2, 4)), P)
    np.testing.assert_array_equal(f0, np.zeros((1, 4)))


def test_uav_frequencies_refuse_bad_shapes() -> None:
    with pytest.raises(ValueError, match="association"):
        uav_frequencies_hz(np.array([[0, 2]]), np.ones((1, 2)), np.ones((1, 2, 2)), P)
    with pytest.raises(ValueError, match="uav_cpu_split"):
        uav_frequencies_hz(np.array([[0, 1]]), np.ones((1, 2)), np.ones((1, 2, 3)), P)
    with pytest.raises(ValueError, match="association"):
        uav_frequencies_hz(np.array([[0.0, 1.0]]), np.ones((1, 2)), np.ones((1, 2, 2)), P)


@given(
    st.integers(1, 6),
    st.integers(1, 4),
    st.integers(0, 10_000),
)
def test_uav_cpu_never_exceeds_its_share(k: int, m: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    association = rng.integers(0, m, size=(2, k))
    share = rng.uniform(size=(2, m))
    split = rng.uniform(size=(2, m, k)) * (rng.uniform(size=(2, m, k)) < 0.8)
    f = uav_frequencies_hz(association, share, split, P)
    assert np.all(f >= 0)
    for b in range(2):
        for j in range(m):
            served = association[b] == j
            total = f[b, served].sum()
            assert total <= share[b, j] * 1e10 * (1 + 1e-12)
            if split[b, j, served].sum() > 0:
                assert math.isclose(total, share[b, j] * 1e10, rel_tol=1e-12)


@given(
    st.floats(1e5, 5e6),
    st.floats(0.0, 1.0),
    st.floats(100.0, 2000.0),
    st.floats(0.0, 20.0),
    st.floats(0.0, 5e7),
    st.floats(0.0, 1e10),
)
def test_worst_case_bounds_the_realised_cost(
    size: float, rho: float, c_hat: float, eps: float, rate: float, f_u: float
) -> None:
    """With c <= c_wc and the same rate, the realised delay and energies never exceed the planned ones."""
    one = np.array([[1.0]])
    wc = service_cost(
        size * one, rho * one, (c_hat + eps) * one, (c_hat + eps) * one, rate * one, f_u * one, P
    )
    real = service_cost(
        size * one, rho * one, (c_hat - eps) * one, (c_hat + eps) * one, rate * one, f_u * one, P
    )
    assert real.delay_s[0, 0] <= wc.delay_s[0, 0]
    assert real.local_energy_j[0, 0] <= wc.local_energy_j[0, 0]
    assert real.uav_compute_energy_j[0, 0] <= wc.uav_compute_energy_j[0, 0]
    # DVFS: the planned local part never finishes after the deadline unless f_max is too slow for it.
    if (1 - rho) * size * (c_hat + eps) <= 1e9:
        assert wc.local_delay_s[0, 0] <= 1.0 * (1 + 1e-12)


# --- the slot outcome (mec.outcome) and the tasks it runs (mec.tasks) -----------------------------


def _one_antenna(k: int, m: int, eps_rel: float = 0.1) -> SystemParams:
    return dataclasses.replace(
        P,
        scenario=dataclasses.replace(P.scenario, num_ues=k, num_uavs=m),
        channel=dataclasses.replace(P.channel, antennas_x=1, antennas_y=1, csi_error_rel=eps_rel),
    )


def _two_ue_slot(h_true: list[float], eps_abs: list[float]) -> tuple:
    params = _one_antenna(2, 1)
    h_hat = np.array([2e-5, 1e-5], dtype=complex).reshape(1, 2, 1, 1)
    channel = ChannelState(
        h_hat=h_hat,
        h_true=np.array(h_true, dtype=complex).reshape(1, 2, 1, 1),
        eps_abs=np.array(eps_abs).reshape(1, 2, 1),
    )
    tasks = TaskBatch(
        size_bits=np.array([[4e6, 2e6]]),
        type_idx=np.array([[2, 0]]),
        complexity_hat_cpb=np.array([[1000.0, 500.0]]),
        complexity_true_cpb=np.array([[990.0, 510.0]]),
        complexity_error_cpb=20.0,
    )
    decisions = SlotDecisions(
        association=np.array([[0, 0]]),
        rho=np.array([[0.5, 0.25]]),
        uav_cpu_share=np.array([[1.0]]),
        uav_cpu_split=np.array([[[1.0, 3.0]]]),
    )
    return params, np.zeros((1, 2, 2)), channel, tasks, decisions


def test_slot_outcome_by_hand() -> None:
    params, ue, channel, tasks, decisions = _two_ue_slot([2.1e-5, 0.95e-5], [2e-6, 1e-6])
    out = evaluate_slot(params, ue, channel, tasks, decisions)
    p, n, bw = 0.5, params.channel.noise_power_w, 10e6
    sinr_wc = [p * 1.8e-5**2 / (p * 1.1e-5**2 + n), p * 0.9e-5**2 / (p * 2.2e-5**2 + n)]
    sinr_real = [p * 2.1e-5**2 / (p * 0.95e-5**2 + n), p * 0.95e-5**2 / (p * 2.1e-5**2 + n)]
    np.testing.assert_allclose(out.sinr_wc, [sinr_wc], rtol=1e-10)
    np.testing.assert_allclose(out.sinr_real, [sinr_real], rtol=1e-10)
    rate_wc = bw * np.log2(1 + np.array(sinr_wc))
    rate_real = bw * np.log2(1 + np.array(sinr_real))
    np.testing.assert_allclose(out.rate_wc_bps, [rate_wc], rtol=1e-10)
    np.testing.assert_array_equal(out.transmitting, [[True, True]])
    np.testing.assert_allclose(out.uav_freq_hz, [[2.5e9, 7.5e9]])
    # UE 0: 2 Mbit local at c_wc = 1020 needs 2.04 GHz: capped at 1 GHz. UE 1: 1.5 Mbit * 520 = 0.78 GHz.
    np.testing.assert_allclose(out.ue_freq_hz, [[1e9, 7.8e8]], rtol=1e-12)
    offload = np.array([2e6, 0.5e6])
    delay_wc = np.maximum(offload / rate_wc + np.array([1020, 520]) * offload / [2.5e9, 7.5e9], [2.04, 1.0])
    delay_real = np.maximum(
        offload / rate_real + np.array([990, 510]) * offload / [2.5e9, 7.5e9], [1.98, 510 / 520]
    )
    np.testing.assert_allclose(out.delay_wc_s, [delay_wc], rtol=1e-10)
    np.testing.assert_allclose(out.delay_real_s, [delay_real], rtol=1e-10)
    np.testing.assert_array_equal(out.deadline_met_wc, [delay_wc <= 1.0 + 1e-9])
    np.testing.assert_allclose(
        out.energy_local_j, [[1e-28 * 2e6 * 990 * 1e18, 1e-28 * 1.5e6 * 510 * 7.8e8**2]]
    )
    np.testing.assert_allclose(
        out.energy_local_wc_j, [[1e-28 * 2e6 * 1020 * 1e18, 1e-28 * 1.5e6 * 520 * 7.8e8**2]]
    )
    np.testing.assert_allclose(out.energy_offload_j, [0.5 * offload / rate_real], rtol=1e-10)
    np.testing.assert_allclose(out.energy_offload_wc_j, [0.5 * offload / rate_wc], rtol=1e-10)
    e_u = 1e-28 * np.array([990, 510]) * offload * np.array([2.5e9, 7.5e9]) ** 2
    np.testing.assert_allclose(out.energy_uav_compute_ue_j, [e_u], rtol=1e-12)
    np.testing.assert_allclose(out.energy_uav_compute_j, [[e_u.sum()]], rtol=1e-12)
    np.testing.assert_array_equal(out.num_served, [[2]])
    np.testing.assert_allclose(out.csi_rel_error, [[0.05, 0.05]], rtol=1e-10)


def test_zero_rates_give_infinite_delay_and_no_nan_or_warning() -> None:
    # UE 0's true channel vanishes (realised rate 0); UE 1's error ball swallows its estimate (worst case 0).
    params, ue, channel, tasks, decisions = _two_ue_slot([0.0, 1e-5], [2e-6, 2e-5])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(all="raise"):
            out = evaluate_slot(params, ue, channel, tasks, decisions)
    assert out.rate_real_bps[0, 0] == 0.0 and out.delay_real_s[0, 0] == np.inf
    assert out.energy_offload_j[0, 0] == np.inf and not out.deadline_met_real[0, 0]
    assert out.rate_wc_bps[0, 1] == 0.0 and out.delay_wc_s[0, 1] == np.inf
    assert out.energy_offload_wc_j[0, 1] == np.inf and not out.deadline_met_wc[0, 1]
    assert np.isfinite(out.energy_offload_j[0, 1])  # the realised energy uses the realised rate
    for f in dataclasses.fields(out):
        value = np.asarray(getattr(out, f.name))
        assert not np.any(np.isnan(value)), f.name


def test_a_local_only_ue_does_not_transmit_or_interfere() -> None:
    params, ue, channel, tasks, decisions = _two_ue_slot([2.1e-5, 0.95e-5], [2e-6, 1e-6])
    local = dataclasses.replace(decisions, rho=np.array([[0.5, 0.0]]))
    out = evaluate_slot(params, ue, channel, tasks, local)
    np.testing.assert_array_equal(out.transmitting, [[True, False]])
    n = params.channel.noise_power_w
    assert math.isclose(out.sinr_wc[0, 0], 0.5 * 1.8e-5**2 / n, rel_tol=1e-10)
    assert out.energy_offload_j[0, 1] == 0.0 and out.energy_uav_compute_ue_j[0, 1] == 0.0
    assert math.isclose(out.delay_wc_s[0, 1], 2e6 * 520 / 1e9)  # all local, capped clock


@given(st.integers(0, 10_000))
def test_with_a_perfect_position_estimate_the_worst_case_is_a_guarantee(seed: int) -> None:
    params = dataclasses.replace(P, scenario=dataclasses.replace(P.scenario, num_ues=6, num_uavs=2))
    rng = np.random.default_rng(seed)
    ue, uav = draw_positions(rng, 2, params)
    tasks = draw_tasks(rng, 2, params)
    channel = draw_channel_state(params, ue, uav, uav, rng)
    decisions = heuristic_decisions(params, ue, uav, channel, tasks)
    out = evaluate_slot(params, ue, channel, tasks, decisions)
    assert np.all(out.sinr_real >= out.sinr_wc * (1 - 1e-12))
    assert np.all(out.delay_real_s <= out.delay_wc_s * (1 + 1e-12))
    assert np.all(out.deadline_met_real | ~out.deadline_met_wc)
    assert np.all(out.csi_rel_error <= params.channel.csi_error_rel * (1 + 1e-12))
    np.testing.assert_allclose(
        worst_case_rates(params, channel, decisions.association, out.transmitting),
        out.rate_wc_bps,
        rtol=1e-12,
    )


def test_slot_decisions_are_validated_by_field() -> None:
    a, rho, share, split = np.zeros((1, 2), np.int64), np.zeros((1, 2)), np.ones((1, 3)), np.ones((1, 3, 2))
    SlotDecisions(a, rho, share, split)
    with pytest.raises(ValueError, match="association"):
        SlotDecisions(np.array([[0, 3]]), rho, share, split)
    with pytest.raises(ValueError, match="association"):
        SlotDecisions(a.astype(float), rho, share, split)
    with pytest.raises(ValueError, match="rho"):
        SlotDecisions(a, np.array([[0.5, 1.2]]), share, split)
    with pytest.raises(ValueError, match="rho"):
        SlotDecisions(a, np.zeros((1, 3)), share, split)
    with pytest.raises(ValueError, match="uav_cpu_share"):
        SlotDecisions(a, rho, np.array([[1.0, np.nan, 0.0]]), split)
    with pytest.raises(ValueError, match="uav_cpu_split"):
        SlotDecisions(a, rho, share, -split)
    with pytest.raises(ValueError, match="uav_cpu_split"):
        SlotDecisions(a, rho, share, np.ones((1, 2, 2)))


def test_evaluate_slot_refuses_mismatched_shapes() -> None:
    params, ue, channel, tasks, decisions = _two_ue_slot([2.1e-5, 0.95e-5], [2e-6, 1e-6])
    with pytest.raises(ValueError, match="ue_xy_m"):
        evaluate_slot(params, np.zeros((1, 3, 2)), channel, tasks, decisions)
    wider = SlotDecisions(decisions.association, decisions.rho, np.ones((1, 2)), np.ones((1, 2, 2)))
    with pytest.raises(ValueError, match="uav_cpu_share"):
        evaluate_slot(params, ue, channel, tasks, wider)


def test_draw_tasks() -> None:
    tasks = draw_tasks(np.random.default_rng(0), 50, P)
    assert tasks.size_bits.shape == tasks.type_idx.shape == (50, 20)
    assert tasks.type_idx.dtype == np.int64
    assert 3.5e6 <= tasks.size_bits.min() and tasks.size_bits.max() <= 4.5e6
    assert set(np.unique(tasks.type_idx)) == {0, 1, 2, 3, 4}
    np.testing.assert_array_equal(tasks.complexity_hat_cpb, P.tasks.complexity_hat_cpb[tasks.type_idx])
    delta = tasks.complexity_true_cpb - tasks.complexity_hat_cpb
    assert np.abs(delta).max() <= 20.0 and np.abs(delta).max() > 19.0
    assert abs(delta.mean()) < 1.0  # U[-20, 20]: mean 0, sd 20/sqrt(3) / sqrt(1000)
    np.testing.assert_array_equal(tasks.complexity_wc_cpb, tasks.complexity_hat_cpb + 20.0)
    again = draw_tasks(np.random.default_rng(0), 50, P)
    np.testing.assert_array_equal(again.size_bits, tasks.size_bits)
    with pytest.raises(ValueError, match="batch"):
        draw_tasks(np.random.default_rng(0), 0, P)


def test_task_batch_is_validated_by_field() -> None:
    ok = {
        "size_bits": np.ones((1, 2)),
        "type_idx": np.zeros((1, 2), np.int64),
        "complexity_hat_cpb": np.ones((1, 2)),
        "complexity_true_cpb": np.ones((1, 2)),
        "complexity_error_cpb": 0.0,
    }
    TaskBatch(**ok)
    for name, bad in (
        ("type_idx", np.zeros((1, 3), np.int64)),
        ("type_idx", np.zeros((1, 2))),
        ("size_bits", -np.ones((1, 2))),
        ("complexity_true_cpb", np.full((1, 2), np.nan)),
        ("complexity_error_cpb", -1.0),
    ):
        with pytest.raises(ValueError, match=name):
            TaskBatch(**{**ok, name: bad})


@given(st.integers(0, 10_000))
def test_planned_and_realised_costs_are_the_two_service_costs(seed: int) -> None:
    rng = np.random.default_rng(seed)
    shape = (3, 7)
    size = rng.uniform(3.5e6, 4.5e6, shape)
    rho = np.where(rng.uniform(size=shape) < 0.2, 0.0, rng.uniform(size=shape))
    rho[0, 0] = 1.0
    c_wc = rng.choice([520.0, 770.0, 1520.0], shape)
    c_true = c_wc - rng.uniform(0.0, 40.0, shape)
    rates = rng.uniform(0.0, 2e7, (2, *shape)) * (rng.uniform(size=(2, *shape)) > 0.1)  # some rates 0
    f_u = rng.uniform(0.0, 1e10, shape) * (rng.uniform(size=shape) > 0.1)
    planned, realised = planned_and_realised_costs(size, rho, c_true, c_wc, rates[0], rates[1], f_u, P)
    for got, want in (
        (planned, service_cost(size, rho, c_wc, c_wc, rates[0], f_u, P)),
        (realised, service_cost(size, rho, c_true, c_wc, rates[1], f_u, P)),
    ):
        for f in dataclasses.fields(got):
            np.testing.assert_array_equal(getattr(got, f.name), getattr(want, f.name), err_msg=f.name)


def test_planned_and_realised_costs_refuse_bad_input_by_name() -> None:
    one = np.ones((1, 2))
    args = dict(size_bits=4e6 * one, rho=0.5 * one, complexity_true_cpb=510 * one, complexity_wc_cpb=520 * one,
                rate_wc_bps=1e6 * one, rate_real_bps=2e6 * one, uav_freq_hz=1e9 * one)
    for name in ("complexity_true_cpb", "rate_wc_bps", "rate_real_bps", "uav_freq_hz"):
        bad = dict(args, **{name: np.array([[1.0, np.nan]])})
        with pytest.raises(ValueError, match=name):
            planned_and_realised_costs(**bad, params=P)
    with pytest.raises(ValueError, match="rho"):
        planned_and_realised_costs(**dict(args, rho=np.array([[0.5, 1.5]])), params=P)


def test_work_over_a_subnormal_speed_is_infinite_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t = work_time_s(np.array([1e10, 0.0]), np.array([1e-310, 1e-310]))
    assert t[0] == np.inf and t[1] == 0.0
