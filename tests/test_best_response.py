"""mec.best_response: the brute-force best responses, against a closed form, an independent search and
mec.inspect's world; the CLI in-process (main(argv)) and once through subprocess."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mec import best_response
from mec.best_response import (
    ROWS,
    BestResponseConfig,
    Objective,
    Placement,
    SlotProblem,
    lloyd_placement,
    run_best_response,
    uav_best_shares,
    ue_best_responses,
)
from mec.channel import draw_channel_state
from mec.heuristic import heuristic_decisions
from mec.inspect import run_inspection
from mec.outcome import SlotDecisions, evaluate_slot
from mec.params import PenaltyShape, SystemParams
from mec.rewards import compute_rewards
from mec.scenario import draw_positions
from mec.tasks import draw_tasks
from uavflight.energy import propulsion_power_w

FIGURES = {
    "deadline_met_wc",
    "deadline_met_real",
    "ue_reward",
    "uav_reward",
    "weighted_energy_j",
    "ue_energy_j",
    "uav_energy_j",
    "offloading_share",
    "rho_mean",
    "nearest_share",
    "cpu_share_mean",
}


def _params(k: int, m: int, slots: int = 3, shape: PenaltyShape = PenaltyShape.HINGE) -> SystemParams:
    p = SystemParams()
    return dataclasses.replace(
        p,
        scenario=dataclasses.replace(p.scenario, num_ues=k, num_uavs=m, num_slots=slots),
        reward=dataclasses.replace(p.reward, penalty_shape=shape),
    )


def _slot(params: SystemParams, seed: int) -> tuple[SlotProblem, SlotDecisions]:
    rng = np.random.default_rng(seed)
    ue, uav = draw_positions(rng, 1, params)
    tasks = draw_tasks(rng, 1, params)
    channel = draw_channel_state(params, ue, uav, uav, rng)
    fly = np.full((1, params.num_uavs), float(propulsion_power_w(0.0, params.power)) * params.scenario.slot_s)
    return SlotProblem(params, ue, uav, fly, channel, tasks), heuristic_decisions(params, ue, uav, channel, tasks)


def _hand_reward(slot: SlotProblem, rho: float) -> float:
    """docs/model.md's UE reward for K = M = 1 worked out by hand: no interference, so the MMSE beamformer is
    h_hat / ||h_hat||, the worst-case SINR p (||h_hat|| - eps)^2 / sigma^2 and the realised one
    p |w^H h|^2 / sigma^2; DVFS on the worst-case cycles; the UAV's whole CPU for the one UE."""
    p = slot.params
    ch, c = p.channel, p.compute
    h_hat, h = slot.channel.h_hat[0, 0, 0], slot.channel.h_true[0, 0, 0]
    eps = slot.channel.eps_abs[0, 0, 0]
    norm = float(np.linalg.norm(h_hat))
    rate_wc = ch.bandwidth_hz * math.log2(1 + ch.ue_tx_power_w * max(norm - eps, 0.0) ** 2 / ch.noise_power_w)
    gain = abs(np.vdot(h_hat / norm, h)) ** 2
    rate_real = ch.bandwidth_hz * math.log2(1 + ch.ue_tx_power_w * gain / ch.noise_power_w)
    d = float(slot.tasks.size_bits[0, 0])
    c_true, c_wc = float(slot.tasks.complexity_true_cpb[0, 0]), float(slot.tasks.complexity_wc_cpb[0, 0])
    local, off = (1 - rho) * d, rho * d
    f_k = min(c.ue_cpu_max_hz, local * c_wc / p.deadline_s)
    f_u = c.uav_cpu_max_hz
    t_local = local * c_wc / f_k if local > 0 else 0.0
    delay_wc = max(off / rate_wc + off * c_wc / f_u, t_local)
    energy = c.switched_capacitance * local * c_true * f_k**2 + ch.ue_tx_power_w * off / rate_real
    uav = c.switched_capacitance * off * c_true * f_u**2 + float(slot.fly_j[0, 0])
    penalty = 2 - math.exp(-max((delay_wc - p.deadline_s) / p.deadline_s, 0.0))
    return -(energy + p.reward.energy_weight * uav) * penalty


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_one_ue_picks_the_best_rho_of_the_hand_worked_reward(seed: int) -> None:
    params = _params(1, 1)
    slot, start = _slot(params, seed)
    config = BestResponseConfig(rho_points=41)
    best = ue_best_responses(slot, start, config)
    candidates = [float(start.rho[0, 0]), *np.linspace(0, 1, 41)]
    by_hand = [_hand_reward(slot, r) for r in candidates]
    _, terms = slot.score(best)
    assert float(terms.ue_reward[0, 0]) == pytest.approx(max(by_hand), rel=1e-9)
    assert float(best.rho[0, 0]) == pytest.approx(candidates[int(np.argmax(by_hand))])
    # The scorer itself agrees with the hand-worked reward at every candidate.
    for r, want in zip(candidates, by_hand, strict=True):
        d = SlotDecisions(start.association, np.array([[r]]), start.uav_cpu_share, start.uav_cpu_split)
        assert float(slot.score(d)[1].ue_reward[0, 0]) == pytest.approx(want, rel=1e-9)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**16), shape=st.sampled_from(list(PenaltyShape)))
def test_team_sweeps_never_lower_the_mean_ue_reward(seed: int, shape: PenaltyShape) -> None:
    params = _params(4, 2, shape=shape)
    slot, start = _slot(params, seed)
    best = ue_best_responses(slot, start, BestResponseConfig(objective=Objective.TEAM, rho_points=6))
    before = float(slot.score(start)[1].ue_reward.mean())
    after = float(slot.score(best)[1].ue_reward.mean())
    assert after >= before - 1e-12


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**16))
def test_own_sweeps_end_where_no_ue_gains_by_moving_alone(seed: int) -> None:
    params = _params(3, 2)
    slot, start = _slot(params, seed)
    config = BestResponseConfig(rho_points=6, max_sweeps=50)
    best = ue_best_responses(slot, start, config)
    own = slot.score(best)[1].ue_reward[0]
    # Every single-UE deviation on the grid, scored one at a time (not batched like the search).
    for k in range(params.num_ues):
        for m in range(params.num_uavs):
            for r in np.linspace(0, 1, 6):
                assoc, rho = best.association.copy(), best.rho.copy()
                assoc[0, k], rho[0, k] = m, r
                d = SlotDecisions(assoc, rho, best.uav_cpu_share, best.uav_cpu_split)
                assert float(slot.score(d)[1].ue_reward[0, k]) <= own[k] + 1e-12


def test_uav_shares_match_a_one_uav_at_a_time_search() -> None:
    params = _params(6, 3)
    slot, start = _slot(params, 5)
    config = BestResponseConfig(share_points=6)
    got = uav_best_shares(slot, start, config).uav_cpu_share[0]
    grid = np.linspace(0, 1, 6)
    for m in range(params.num_uavs):
        rewards = []
        for s in grid:
            share = start.uav_cpu_share.copy()
            share[0, m] = s
            d = SlotDecisions(start.association, start.rho, share, start.uav_cpu_split)
            rewards.append(float(slot.score(d)[1].uav_reward[0, m]))
        assert got[m] == grid[int(np.argmax(rewards))]


def test_the_heuristic_row_is_mec_inspect_s_world() -> None:
    params = _params(5, 2, slots=4)
    figures = run_best_response(params, 3, BestResponseConfig(rho_points=5, max_sweeps=1))
    assert set(figures) == set(ROWS)
    for row in ROWS:
        assert set(figures[row]) == FIGURES
    assert figures["heuristic"]["deadline_met_wc"] == run_inspection(params, 3)["deadline_met_wc"]
    assert figures["heuristic"]["nearest_share"] == 1.0
    assert figures["heuristic"]["cpu_share_mean"] == 1.0
    assert figures["ue_best"]["cpu_share_mean"] == 1.0


def test_lloyd_placement_moves_each_uav_to_its_cluster() -> None:
    # Two clusters of three UEs; UAV 0 starts nearer the left one, UAV 1 the right; UAV 2 is nearest to none.
    ue = np.array([[[100.0, 100.0], [120.0, 80.0], [80.0, 120.0], [900.0, 500.0], [920.0, 520.0], [880.0, 480.0]]])
    uav = np.array([[[300.0, 300.0], [700.0, 500.0], [500.0, 990.0]]])
    placed = lloyd_placement(ue, uav)
    np.testing.assert_allclose(placed[0], [[100.0, 100.0], [900.0, 500.0], [500.0, 990.0]])
    assert uav[0, 0, 0] == 300.0  # the input is not written to


def test_centroid_placement_changes_the_world_not_the_draws() -> None:
    params = _params(6, 2, slots=2)
    config = BestResponseConfig(rho_points=3, max_sweeps=1, placement=Placement.CENTROIDS)
    at_centroids = run_best_response(params, 4, config)
    at_starts = run_best_response(params, 4, dataclasses.replace(config, placement=Placement.START))
    assert at_centroids["heuristic"]["ue_reward"] != at_starts["heuristic"]["ue_reward"]
    assert at_centroids["heuristic"]["nearest_share"] == 1.0


def test_same_seed_same_numbers() -> None:
    params = _params(3, 2, slots=2)
    config = BestResponseConfig(rho_points=4, share_points=3)
    assert run_best_response(params, 7, config) == run_best_response(params, 7, config)


@pytest.mark.parametrize(
    ("field", "value"),
    [("rho_points", 1), ("share_points", 0), ("max_sweeps", 0), ("objective", "own"), ("placement", "start")],
)
def test_bad_config_is_refused_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        BestResponseConfig(**{field: value})


def test_bad_seed_is_refused() -> None:
    with pytest.raises(ValueError, match="seed"):
        run_best_response(_params(2, 1), -1)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mec.best_response", *args], capture_output=True, text=True, timeout=120, check=False
    )


def test_candidates_sharing_their_transmitters_share_the_plain_scores_numbers() -> None:
    # SlotProblem.score computes the SINRs once per distinct (world, association, transmitters); every row must
    # be what evaluate_slot computes for it alone, with its own SINRs.
    params = _params(5, 3)
    rng = np.random.default_rng(9)
    ue, uav = draw_positions(rng, 2, params)
    tasks = draw_tasks(rng, 2, params)
    channel = draw_channel_state(params, ue, uav, uav, rng)
    fly = np.full((2, 3), 138.0)
    slot = SlotProblem(params, ue, uav, fly, channel, tasks)
    n = 7
    association = rng.integers(0, 3, (2 * n, 5))
    association[1:4] = association[0]  # repeated rows, some with another rho
    rho = rng.choice([0.0, 0.3, 0.7, 1.0], (2 * n, 5))
    rho[2] = np.where(rho[0] > 0, 0.5, 0.0)
    decisions = SlotDecisions(association, rho, rng.uniform(0, 1, (2 * n, 3)), rng.uniform(0, 1, (2 * n, 3, 5)))
    outcome, terms = slot.score(decisions)
    for row in range(2 * n):
        w = row // n
        one_channel, one_tasks = (_world(x, w) for x in (channel, tasks))
        d = SlotDecisions(*(np.asarray(x)[row : row + 1] for x in dataclasses.astuple(decisions)))
        plain = evaluate_slot(params, ue[w : w + 1], one_channel, one_tasks, d)  # its own SINRs, computed alone
        plain_terms = compute_rewards(params, plain, d, ue[w : w + 1], uav[w : w + 1], fly[w : w + 1])
        np.testing.assert_array_equal(outcome.sinr_wc[row], plain.sinr_wc[0])
        np.testing.assert_array_equal(outcome.sinr_real[row], plain.sinr_real[0])
        np.testing.assert_array_equal(terms.ue_reward[row], plain_terms.ue_reward[0])
        np.testing.assert_array_equal(terms.uav_reward[row], plain_terms.uav_reward[0])


def _world(obj, w: int):
    """World w of a dataclass of (B, ...) arrays (a channel state, tasks): a batch of one."""
    values = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        values[f.name] = value[w : w + 1] if isinstance(value, np.ndarray) else value
    return type(obj)(**values)


def test_worlds_played_together_give_each_world_alone_s_numbers() -> None:
    params = _params(5, 2, slots=3)
    config = BestResponseConfig(rho_points=5, share_points=4, max_sweeps=2, placement=Placement.CENTROIDS)
    together = best_response.run_best_response_in_worlds(params, 11, 3, config)
    seeds = best_response.world_seeds(11, 3)
    alone = [best_response.run_best_response_in_worlds(params, seeds[i : i + 1], 1, config)[0] for i in range(3)]
    assert together == alone
    assert together[0] != together[1]  # three worlds, not one thrice
    ticks = []
    best_response.run_best_response_in_worlds(params, 11, 2, config, on_slot=lambda: ticks.append(1))
    assert len(ticks) == params.scenario.num_slots


def test_cli_json_and_table(run_main) -> None:
    args = ("--seed", "1", "--ues", "3", "--uavs", "2", "--slots", "2", "--objective", "team", "--penalty", "ceiling")
    args = (*args, "--placement", "centroids")
    done = run_main(best_response.main, *args, "--json")
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)
    assert set(figures) == set(ROWS)
    for row in ROWS:
        assert 0.0 <= figures[row]["deadline_met_wc"] <= 1.0
        assert figures[row]["ue_reward"] < 0.0
    table = run_main(best_response.main, *args)
    assert table.returncode == 0, table.stderr
    assert "objective team, penalty ceiling, UAVs at centroids" in table.stdout
    assert all(row in table.stdout for row in ROWS)


@pytest.mark.parametrize(("flag", "value"), [("--slots", "0"), ("--seed", "-1"), ("--ues", "0")])
def test_cli_refuses_bad_numbers(flag: str, value: str, run_main) -> None:
    done = run_main(best_response.main, flag, value)
    assert done.returncode == 2
    assert flag in done.stderr


@pytest.mark.slow
def test_python_m_mec_best_response_prints_what_main_prints(run_main) -> None:
    args = ("--seed", "1", "--ues", "3", "--uavs", "2", "--slots", "2", "--json")
    done = _cli(*args)
    assert done.returncode == 0, done.stderr
    assert done.stdout == run_main(best_response.main, *args).stdout
    assert _cli("--slots", "0").returncode == 2
