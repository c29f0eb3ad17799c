"""mec.greedy: the UEs' choice on a hand-built slot worked out by hand, the acceleration on cases where one
command is clearly cheapest (by hand and by an independent brute force), the CPU rule against a brute-force
grid, the plan against mec.best_response's planned SlotProblem and against the core, and the CLIs
(rl.evaluate, rl.compare --baselines, missions.export) in-process."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mec.action_codec import ActionCodec, UeDecisions
from mec.best_response import lexicographic_best, lexicographically_greater
from mec.channel import EstimatedCsi, channel_vectors
from mec.computing import uav_frequencies_hz
from mec.controllers import SlotView, read_only
from mec.core import EnvConfig, MecCore
from mec.episode import run_episode, slot_view
from mec.greedy import (
    AccelScores,
    GreedyController,
    GreedyParams,
    accel_candidates_mps2,
    accel_scores,
    cpu_share_and_split,
    deadline_cpu_hz,
    greedy_ue_decisions,
    slot_planner,
)
from mec.heuristic import heuristic_decisions
from mec.params import SystemParams
from mec.tasks import KnownTasks
from uavflight.energy import propulsion_power_w

A = 4  # antennas (2 x 2, Table I)


def _params(k: int, m: int, **scenario: object) -> SystemParams:
    p = SystemParams()
    return dataclasses.replace(p, scenario=dataclasses.replace(p.scenario, num_ues=k, num_uavs=m, **scenario))


def _view(
    params: SystemParams,
    ue_xy: list,
    uav_xy: list,
    h_hat: np.ndarray,
    size_bits: list,
    c_hat: list,
    *,
    eps_rel: float,
    eps_z: float = 0.0,
    uav_vel: list | None = None,
) -> SlotView:
    """A one-world SlotView by hand; eps_abs = eps_rel ||h_hat|| per link (the model's relative bound)."""
    h = np.asarray(h_hat, dtype=np.complex128)[None]
    k, m = len(ue_xy), len(uav_xy)
    return SlotView(
        params=params,
        slot=0,
        ue_xy_m=read_only(np.array([ue_xy], dtype=float)),
        uav_xy_known_m=read_only(np.array([uav_xy], dtype=float)),
        uav_vel_known_mps=read_only(np.array([uav_vel if uav_vel is not None else [[0.0, 0.0]] * m], dtype=float)),
        tasks=KnownTasks(
            size_bits=read_only(np.array([size_bits], dtype=float)),
            type_idx=read_only(np.zeros((1, k), dtype=np.int64)),
            complexity_hat_cpb=read_only(np.array([c_hat], dtype=float)),
            complexity_error_cpb=eps_z,
        ),
        csi=EstimatedCsi(h_hat=read_only(h), eps_abs=read_only(eps_rel * np.linalg.norm(h, axis=-1))),
    )


def _gain_for_rate(rate_bps: float, params: SystemParams) -> float:
    """|h| whose single-user SNR p |h|^2 / sigma^2 gives rate_bps = B log2(1 + SNR)."""
    ch = params.channel
    return math.sqrt((2.0 ** (rate_bps / ch.bandwidth_hz) - 1.0) * ch.noise_power_w / ch.ue_tx_power_w)


# -- the hand-built two-UE, two-UAV slot ------------------------------------------------------------------
def _hand_slot() -> SlotView:
    """Two UEs, two UAVs, orthogonal channels (UE 0 on antenna 0 of UAV 0, UE 1 on antenna 1 of UAV 1, the
    cross links 1e-6 as strong on antennas 2 and 3), eps = 5 % of ||h_hat||, eps_z = 0 (c_hat = c_wc =
    1000 cycles/bit), d = 2 Mbit each. Orthogonal channels make every MMSE beamformer the antenna itself
    and every interference term 0, so the worst-case SNR is (1 - 0.05)^2 = 0.9025 of the nominal one. The
    gains are set for worst-case rates of 100 Mbit/s (UE 0 at UAV 0) and 1.25 Mbit/s (UE 1 at UAV 1)."""
    p = _params(2, 2)
    g0 = _gain_for_rate(100e6, p) / 0.95
    g1 = _gain_for_rate(1.25e6, p) / 0.95
    h = np.zeros((2, 2, A), dtype=complex)
    h[0, 0, 0], h[1, 1, 1] = g0, g1
    h[0, 1, 2], h[1, 0, 3] = 1e-6 * g0, 1e-6 * g1
    return _view(
        p,
        [[200.0, 500.0], [800.0, 500.0]],
        [[250.0, 500.0], [750.0, 500.0]],
        h,
        [2e6, 2e6],
        [1000.0, 1000.0],
        eps_rel=0.05,
    )


def test_greedy_picks_the_hand_worked_uav_and_rho_on_a_two_ue_two_uav_slot() -> None:
    # T = 1 s, f_k,max = 1 GHz, f_u,max = 10 GHz, kappa = 1e-28, p = 0.5 W, omega = 0.01, d = 2 Mbit, c = 1000.
    # A UE can only offload to the UAV it has a real channel to (the cross links carry ~nothing), and the
    # local part meets the deadline only for rho >= 1 - T f_k,max / (d c) = 0.5. With DVFS on the feasible
    # set E_l = kappa c^3 d^3 (1 - rho)^3 / T^2 = 0.8 (1 - rho)^3 J; Greedy's CPU gives the least clock that
    # meets the deadline, f_u = c rho d / (T - rho d / R_wc), so E_u = kappa c rho d f_u^2.
    #
    # UE 0 (R_wc = 100 Mbit/s; nominal SNR 1023 / 0.9025 = 1133.5, R = 101.48 Mbit/s):
    #   E_o = 0.5 * 2e6 rho / 1.0148e8 = 0.009854 rho;  omega E_u = 0.008 rho^3 / (1 - 0.02 rho)^2;  E(rho) =
    #   rho = 0.80: 0.0064 + 0.007883 + 0.004230 = 0.018513
    #   rho = 0.85: 0.0027 + 0.008376 + 0.005084 = 0.016160
    #   rho = 0.90: 0.0008 + 0.008869 + 0.006048 = 0.015717   <- the least on the grid
    #   rho = 0.95: 0.0001 + 0.009361 + 0.007127 = 0.016588
    #   rho = 1.00: 0      + 0.009854 + 0.008330 = 0.018184
    #   (the heuristic's start, rho* = 0.7042 on its full 10 GHz, plans 0.0305 J here: Greedy moves.)
    # UE 1 (R_wc = 1.25 Mbit/s; nominal 1.3788 Mbit/s): t_o = 1.6 rho s, so the UAV's need is
    #   c rho d / (1 - 1.6 rho): rho = 0.5 -> 5 GHz, 0.55 -> 9.17 GHz, 0.6 -> 30 GHz > f_u,max: only rho in
    #   {0.5, 0.55} meet the deadline. E_o = 0.7253 rho:
    #   rho = 0.50: E_l 0.1 + E_o 0.3626 + omega kappa c (1e6) (5e9)^2 = 0.025      -> 0.4876  <- chosen
    #   rho = 0.55: E_l 0.0729 + E_o 0.3989 + omega kappa c (1.1e6) (9.17e9)^2 = 0.0924 -> 0.5642
    #   rho = 0 would plan less (E_l = kappa d c f_k,max^2 = 0.2 J) but misses the deadline (local 2 s):
    #   the lexicographic rule (fewer misses first) keeps the deadline where it can be met.
    view = _hand_slot()
    controller = GreedyController()
    controller.reset(view)
    codec = ActionCodec.of(view.params)
    ue = codec.decode_ue(controller.ue_actions(np.zeros((1, 2, 3), np.float32), view))
    assert ue.association.tolist() == [[0, 1]]
    np.testing.assert_allclose(ue.rho, [[0.9, 0.5]], atol=1e-12)
    # The UAVs' turn: UAV 0 gives UE 0 1.8e9 / (1 - 0.018) Hz, UAV 1 gives UE 1 1e9 / (1 - 0.8) = 5 GHz.
    uav = codec.decode_uav(controller.uav_actions(np.zeros((1, 2, 5), np.float32), view.after_ues(ue)))
    clocks = uav_frequencies_hz(ue.association, uav.cpu_share, uav.cpu_split, view.params)
    np.testing.assert_allclose(clocks, [[1.8e9 / 0.982, 5e9]], rtol=1e-9)
    np.testing.assert_allclose(uav.cpu_share, [[1.8e9 / 0.982 / 10e9, 0.5]], rtol=1e-9)
    # The planned energies above, from the plan itself.
    plan = slot_planner(view).planned(ue.association, ue.rho)
    assert plan.deadline_met_wc.tolist() == [[True, True]]
    assert float(plan.energy_j[0]) == pytest.approx(0.015717 + 0.4876, rel=2e-4)


def _one_world(view: SlotView, w: int) -> SlotView:
    """World w of a view, as a view of its own."""
    b = slice(w, w + 1)
    t = view.tasks
    return dataclasses.replace(
        view,
        ue_xy_m=view.ue_xy_m[b],
        uav_xy_known_m=view.uav_xy_known_m[b],
        uav_vel_known_mps=view.uav_vel_known_mps[b],
        tasks=KnownTasks(t.size_bits[b], t.type_idx[b], t.complexity_hat_cpb[b], t.complexity_error_cpb),
        csi=EstimatedCsi(view.csi.h_hat[b], view.csi.eps_abs[b]),
    )


def test_the_plan_is_the_planned_slot_problem_s_and_the_core_s_and_a_world_s_own() -> None:
    # Greedy's own arithmetic against the generic scorer on the planning slot, then against the core.
    env = EnvConfig(params=_params(6, 2, num_slots=2))
    core = MecCore(env, num_worlds=3)
    try:
        core.reset(4)
        view = slot_view(core)
        planner = slot_planner(view)
        d = greedy_ue_decisions(planner, GreedyParams())
        plan = planner.planned(d.association, d.rho)
        np.testing.assert_allclose(
            uav_frequencies_hz(d.association, d.uav_cpu_share, d.uav_cpu_split, env.params),
            plan.uav_freq_hz,
            rtol=1e-12,
        )
        outcome, _ = planner.slot.score(d)
        assert np.array_equal(outcome.deadline_met_wc, plan.deadline_met_wc)
        omega = env.params.reward.energy_weight
        energy = outcome.energy_local_j + outcome.energy_offload_j + omega * outcome.energy_uav_compute_ue_j
        np.testing.assert_allclose(energy.sum(axis=1), plan.energy_j, rtol=1e-12)
        # Each world is searched as it would be alone.
        for w in range(3):
            alone = greedy_ue_decisions(slot_planner(_one_world(view, w)), GreedyParams())
            assert np.array_equal(alone.association[0], d.association[w])
            np.testing.assert_allclose(alone.rho[0], d.rho[w], rtol=0, atol=1e-15)
        controller = GreedyController()
        controller.reset(view)
        core.act_ues(controller.ue_actions(core.ue_observations(), view))
        after = view.after_ues(UeDecisions(core.association, core.rho))
        result = core.act_uavs(controller.uav_actions(core.uav_observations(), after))
        # The core's worst-case deadlines are the ones Greedy planned (same h_hat, same eps, same c_wc).
        assert np.array_equal(result.info.ue_deadline_met_wc, plan.deadline_met_wc)
    finally:
        core.close()


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**16))
def test_the_search_never_plans_worse_than_the_heuristic_start(seed: int) -> None:
    env = EnvConfig(params=_params(5, 2, num_slots=1))
    core = MecCore(env, num_worlds=1)
    try:
        core.reset(seed)
        view = slot_view(core)
    finally:
        core.close()
    planner = slot_planner(view)
    s = planner.slot
    start = heuristic_decisions(s.params, s.ue_xy_m, s.uav_xy_m, s.channel, s.tasks)
    best = greedy_ue_decisions(planner, GreedyParams(rho_points=6))

    def keys(d):  # (-misses, -E) of one slot, as the search ranks it: (1, 2)
        plan = planner.planned(d.association, d.rho)
        return np.array([[-float((~plan.deadline_met_wc).sum()), -float(plan.energy_j[0])]])

    assert not lexicographically_greater(keys(start), keys(best))[0]


def test_lexicographic_order_helpers() -> None:
    keys = np.array(
        [[[-1.0, -5.0], [0.0, -7.0], [0.0, -6.0], [0.0, -6.0]], [[0.0, 1.0], [0.0, 1.0], [-2.0, 9.0], [0.0, 0.0]]]
    )
    # Fewer misses first, then less energy, then the first of equals.
    assert lexicographic_best(keys).tolist() == [2, 0]
    assert lexicographic_best(keys[:, :, :1]).tolist() == np.argmax(keys[:, :, 0], axis=1).tolist()
    a, b = np.array([[0.0, -6.0], [0.0, -6.0], [1.0, -9.0]]), np.array([[0.0, -7.0], [0.0, -6.0], [0.0, 0.0]])
    assert lexicographically_greater(a, b).tolist() == [True, False, True]
    with pytest.raises(ValueError, match="NaN"):
        lexicographic_best(np.array([[[np.nan]]]))


# -- the CPU rule ------------------------------------------------------------------------------------------
def _deadline_met(offload_bits, c_wc, rate, f, t_max=1.0) -> np.ndarray:
    """t^o + t^u <= t^max (the local parts of these tasks are empty), for clocks f (N, K) at once."""
    cycles = np.broadcast_to(offload_bits * c_wc, np.shape(f))
    t_u = np.full(np.shape(f), np.inf)
    np.divide(cycles, f, out=t_u, where=f > 0)
    return offload_bits / rate + t_u <= t_max * (1 + 1e-9)


def _clock_grid(step_hz: float, k: int, f_max: float = 10e9):
    """Every k-tuple of clocks in [0, f_max] on the step whose sum is at most f_max, in chunks (N, k)."""
    axis = np.arange(0.0, f_max + 1.0, step_hz)
    rest = np.stack(np.meshgrid(*[axis] * (k - 1), indexing="ij"), axis=-1).reshape(-1, k - 1)
    for first in axis:
        rows = np.column_stack((np.full(len(rest), first), rest))
        yield rows[rows.sum(axis=1) <= f_max]


def test_cpu_rule_meets_every_deadline_with_the_least_compute_energy_when_all_fit() -> None:
    # One UAV, three UEs whose clock needs (c d^o / (T - d^o / R)) sum below f_u,max. A grid of every clock
    # triple in steps of 0.05 GHz under f_u,max: among those meeting all three deadlines, the least
    # kappa sum c d^o f^2 is at least the rule's, and within the grid's resolution of it.
    p = _params(3, 1)
    rho = np.array([[0.9, 0.7, 0.8]])
    size, c, rate = np.array([[2e6, 3e6, 2.5e6]]), np.array([[800.0, 1000.0, 1200.0]]), np.array([[40e6, 20e6, 30e6]])
    f = deadline_cpu_hz(np.zeros((1, 3), np.int64), rho, size, c, rate, 1, p)
    off = rho * size
    need = c * off / (1.0 - off / rate)
    np.testing.assert_allclose(f, need, rtol=1e-12)
    assert f.sum() <= p.compute.uav_cpu_max_hz
    assert _deadline_met(off, c, rate, f).all()
    energy = float((c * off * f**2).sum())
    best = np.inf
    for clocks in _clock_grid(0.05e9, 3):
        ok = _deadline_met(off, c, rate, clocks).all(axis=1)
        if ok.any():
            best = min(best, float((c * off * clocks[ok] ** 2).sum(axis=1).min()))
    assert energy <= best
    assert best <= energy * 1.1


def test_cpu_rule_admits_the_most_deadlines_when_not_all_fit() -> None:
    # Needs of 2, 3, 4.5 and 6 GHz on one 10 GHz UAV: at most three fit (2 + 3 + 4.5), never the 6 GHz one
    # with two others. A brute force over a 0.25 GHz grid of the four clocks finds no allocation meeting
    # four deadlines, and the rule meets three; the one left out gets what remains (0.5 GHz).
    p = _params(4, 1)
    size = np.array([[1e6, 1e6, 1e6, 1e6]])
    rate = np.full((1, 4), 2e6)  # t_o = 0.5 s for the whole task
    c = np.array([[1000.0, 1500.0, 2250.0, 3000.0]])  # needs: c d / (1 - 0.5) = 2, 3, 4.5, 6 GHz
    rho = np.ones((1, 4))
    f = deadline_cpu_hz(np.zeros((1, 4), np.int64), rho, size, c, rate, 1, p)
    np.testing.assert_allclose(f, [[2e9, 3e9, 4.5e9, 0.5e9]], rtol=1e-12)
    met = _deadline_met(size, c, rate, f)
    assert met.tolist() == [[True, True, True, False]]
    most = max(int(_deadline_met(size, c, rate, clocks).sum(axis=1).max()) for clocks in _clock_grid(0.25e9, 4))
    assert most == int(met.sum()) == 3


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    m=st.integers(1, 3),
    k=st.integers(1, 6),
)
def test_cpu_rule_invariants(seed: int, m: int, k: int) -> None:
    rng = np.random.default_rng(seed)
    p = _params(k, m)
    b = 3
    assoc = rng.integers(0, m, (b, k))
    rho = np.where(rng.uniform(size=(b, k)) < 0.2, 0.0, rng.uniform(size=(b, k)))
    size = rng.uniform(1e6, 5e6, (b, k))
    c = rng.uniform(500, 1500, (b, k))
    rate = np.where(rng.uniform(size=(b, k)) < 0.1, 0.0, rng.uniform(1e5, 5e7, (b, k)))
    f = deadline_cpu_hz(assoc, rho, size, c, rate, m, p)
    off = rho * size
    assert np.all(f >= 0) and np.all(np.isfinite(f))
    assert np.all(f[off == 0] == 0)
    per_uav = np.stack([np.bincount(assoc[i], weights=f[i], minlength=m) for i in range(b)])
    assert np.all(per_uav <= p.compute.uav_cpu_max_hz * (1 + 1e-12))
    # Decoded from its share and split, the CPU is the rule's.
    share, split = cpu_share_and_split(assoc, f, m, p)
    assert np.all((share >= 0) & (share <= 1)) and np.all((split >= 0) & (split <= 1))
    np.testing.assert_allclose(uav_frequencies_hz(assoc, share, split, p), f, rtol=1e-12, atol=1e-3)


# -- the acceleration ----------------------------------------------------------------------------------
def _los_view(params: SystemParams, ue_xy: list, uav_xy: list, uav_vel: list) -> SlotView:
    """Channels without fading (the LoS part of eq. 8) from the given positions; eps = 5 %."""
    ue, uav = np.array([ue_xy], float), np.array([uav_xy], float)
    h = channel_vectors(ue, uav, np.zeros((1, len(ue_xy), len(uav_xy), A), complex), params)[0]
    k = len(ue_xy)
    return _view(params, ue_xy, uav_xy, h, [4e6] * k, [1000.0] * k, eps_rel=0.05, uav_vel=uav_vel)


def _accel(view: SlotView, rho: float) -> AccelScores:
    """accel_scores of the one world of view (its one UE on UAV 0 with this rho), that world's arrays."""
    s = accel_scores(
        slot_planner(view), view.uav_vel_known_mps, np.zeros((1, 1), np.int64), np.array([[rho]]), GreedyParams()
    )
    world = {f.name: getattr(s, f.name)[0] for f in dataclasses.fields(s) if f.name != "candidates_mps2"}
    return dataclasses.replace(s, **world)


def test_a_uav_at_rest_far_from_its_ue_flies_at_a_max_towards_it() -> None:
    # By hand. From rest every command of one magnitude has the same speed profile ||a|| t, so the same
    # flight energy; P falls from its hover value P(0) = 138.1 W towards its minimum at 9.74 m/s, so a_max
    # (speed 0 -> 5 m/s) costs less than a_max / 2 or zero. Among the a_max commands, the UE's offload
    # energy (its path gain at the new distance) is least for the one that ends nearest to the UE: due east.
    p = _params(1, 1)
    view = _los_view(p, [[800.0, 500.0]], [[200.0, 500.0]], [[0.0, 0.0]])
    scores = _accel(view, 0.8)
    np.testing.assert_allclose(scores.accel_xy_mps2, [[5.0, 0.0]], atol=1e-12)
    assert scores.flight_j[0, 0] == pytest.approx(float(propulsion_power_w(0.0, p.power)) * p.scenario.slot_s)
    east, west = 9, 13  # a_max headings 0 and pi (zero, then 8 headings at a_max / 2, then 8 at a_max)
    assert scores.offload_j[east, 0] < scores.offload_j[0, 0] < scores.offload_j[west, 0]
    assert scores.flight_j[east, 0] == pytest.approx(scores.flight_j[west, 0], rel=1e-12)
    assert (scores.violation_m == 0).all()


@pytest.mark.parametrize(
    ("vel", "want"),
    [
        ([9.74, 0.0], [0.0, 0.0]),  # at the power minimum: any command moves the speed off it for the slot
        ([20.0, 0.0], [-5.0, 0.0]),  # at v_max: P rises with speed there, and braking along v slows it most
        ([0.0, -15.0], [0.0, 5.0]),
    ],
)
def test_a_uav_serving_no_offload_flies_the_cheapest_speed_profile(vel: list, want: list) -> None:
    # Its UE computes locally (rho = 0), so the cost is omega E_fly alone; checked by hand (want) and
    # against an independent brute force: each command's speed ||v + a t|| integrated finely.
    p = _params(1, 1)
    view = _los_view(p, [[500.0, 400.0]], [[500.0, 500.0]], [vel])
    scores = _accel(view, 0.0)
    np.testing.assert_allclose(scores.accel_xy_mps2[0], want, atol=1e-9)
    assert (scores.offload_j == 0).all()
    t = np.linspace(0.0, 1.0, 4001)
    brute = []
    for a in accel_candidates_mps2(GreedyParams(), p.flight.accel_max_mps2):
        speed = np.minimum(np.linalg.norm(np.asarray(vel) + a[None] * t[:, None], axis=1), 20.0)
        brute.append(np.trapezoid(propulsion_power_w(speed, p.power), t))
    assert int(scores.choice[0]) == int(np.argmin(brute))


def test_commands_that_leave_the_region_or_close_on_another_uav_are_excluded() -> None:
    # UAV 0 at (200, 500) at rest with its UE far east, so east at a_max would be its best (previous test);
    # UAV 1 hovers at (254, 500). d_min = 50 m, margin a_max delta^2 / 2 = 2.5 m: a command whose end point,
    # or whose stop point (braking at a_max / 4 = 1.25 m/s^2 from v' = a delta: v'^2 / 2.5 m further on),
    # comes within 52.5 m of UAV 1 (at rest: its coasting and stop points are where it is) is excluded.
    # East at a_max ends at (202.5, 500), 51.5 m away, and would stop at (212.5, 500), 41.5 m away.
    # UAV 0's choice must be the cheapest of the admissible commands.
    p = _params(1, 2)
    view = _los_view(p, [[800.0, 500.0]], [[200.0, 500.0], [254.0, 500.0]], [[0.0, 0.0], [0.0, 0.0]])
    scores = _accel(view, 0.8)
    # Independent: the violation of each of UAV 0's commands, one at a time (all inside the region here).
    violation = []
    for a in accel_candidates_mps2(GreedyParams(), 5.0):
        end = np.array([200.0, 500.0]) + 0.5 * a
        stop = end + a * np.linalg.norm(a) / 2.5
        violation.append(sum(max(52.5 - math.dist(x, (254.0, 500.0)), 0.0) for x in (end, stop)))
    np.testing.assert_allclose(scores.violation_m[:, 0], violation, atol=1e-9)
    assert violation[9] == pytest.approx(1.0 + 11.0)  # east at a_max is excluded
    admissible = np.flatnonzero(np.asarray(violation) == 0)
    assert admissible.size > 0
    assert int(scores.choice[0]) == int(admissible[np.argmin(scores.cost_j[admissible, 0])])
    # A UAV at 14 m/s, 10 m from the east wall: continuing east leaves the region (or cannot stop in it).
    wall = _los_view(p, [[800.0, 500.0]], [[990.0, 300.0], [500.0, 700.0]], [[14.0, 0.0], [0.0, 0.0]])
    s = _accel(wall, 0.8)
    least = s.violation_m[:, 0].min()
    assert s.violation_m[int(s.choice[0]), 0] == least
    assert s.accel_xy_mps2[0, 0] < 0  # it brakes


def test_greedy_params_are_validated() -> None:
    bad = (("rho_points", 1), ("max_sweeps", 0), ("headings", 0), ("flight_samples", 1), ("brake_accel_frac", 0.0))
    for field, value in (*bad, ("brake_accel_frac", 1.5), ("wall_margin_m", -1.0)):
        with pytest.raises(ValueError, match=field):
            GreedyParams(**{field: value})
    view = _los_view(_params(1, 1), [[800.0, 500.0]], [[200.0, 500.0]], [[0.0, 0.0]])
    with pytest.raises(ValueError, match="wall_margin_m"):
        accel_scores(
            slot_planner(view),
            view.uav_vel_known_mps,
            np.zeros((1, 1), np.int64),
            np.ones((1, 1)),
            GreedyParams(wall_margin_m=500.0),
        )
    for fractions in ((), (0.0,), (1.5,), (0.5, 0.5), [0.5]):
        with pytest.raises(ValueError, match="accel_fractions"):
            GreedyParams(accel_fractions=fractions)
    with pytest.raises(ValueError, match="GreedyParams"):
        GreedyController(params="fine")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="UE decisions"):
        GreedyController().uav_actions(np.zeros((1, 2, 5), np.float32), _hand_slot())


def test_a_tiny_episode_keeps_the_uavs_inside_and_apart() -> None:
    env = EnvConfig(params=_params(4, 3, num_slots=12))
    core = MecCore(env, num_worlds=2)
    try:
        summary = run_episode(core, GreedyController(), 3)
    finally:
        core.close()
    assert np.all(summary.collisions == 0) and np.all(summary.region_exits == 0)
    assert np.all(summary.actions_clipped == 0)


# -- the command lines -------------------------------------------------------------------------------------
# rl and missions are imported in the tests that run them: the tests above need neither (nor torch).
def test_rl_evaluate_policy_greedy(run_main) -> None:
    from rl import evaluate

    args = ("--policy", "greedy", "--episodes", "1", "--ues", "3", "--uavs", "2")
    done = run_main(evaluate.main, *args, "--set", "env.params.scenario.num_slots=3", "--json", "--no-progress")
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)
    assert figures["policy"] == "greedy" and figures["episodes"] == 1
    assert figures["weighted_energy_j"] > 0 and 0 <= figures["deadline_met_wc"] <= 1


def test_rl_compare_baselines_has_a_greedy_row(tiny_run, run_main) -> None:
    from rl import compare
    from rl.baselines import Baseline, controller_for

    assert isinstance(controller_for(Baseline.GREEDY, 0), GreedyController)
    done = run_main(
        compare.main, tiny_run, "--last", "2", "--baselines", "--baseline-episodes", "1", "--json", "--no-progress"
    )
    assert done.returncode == 0, done.stderr
    groups = json.loads(done.stdout)
    assert len(groups["greedy/ideal"]) == compare.BASELINE_SEEDS
    assert set(groups["greedy/ideal"][0]) == {*compare.FIGURES, compare.SCORE}


def test_missions_export_policy_greedy_validates(tmp_path, run_main) -> None:
    from missions import export, validate

    out = tmp_path / "greedy.tlog"
    done = run_main(
        export.main, "--policy", "greedy", "--ues", "3", "--uavs", "2", "--slots", "3", "--out", out, "--no-progress"
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["policy"] == "greedy" and summary["validation"]["ok"]
    assert run_main(validate.main, out).returncode == 0
