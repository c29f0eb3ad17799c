"""The batched core: the order of a slot, observations, episode figures, and the flight coupling."""

import dataclasses

import numpy as np
import pytest

from mec.core import EnvConfig, MecCore, NonFiniteActionError
from mec.episode import run_episode
from mec.params import ScenarioParams, SystemParams
from rl.baselines import HeuristicController
from uavflight.energy import propulsion_power_w
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.vehicle.params import MultirotorParams
from uavflight.vehicle.sensors import PositionFixNoise

PARAMS = SystemParams(scenario=ScenarioParams(num_ues=6, num_uavs=3, num_slots=10))


def core_of(b=2, flight=FlightMode.IDEAL, params=PARAMS, **fleet):
    return MecCore(EnvConfig(params=params, fleet=FleetConfig(mode=flight, **fleet)), num_worlds=b)


def random_actions(core, rng):
    lay = core.layout
    b = core.num_worlds
    return rng.uniform(size=(b, lay.num_ues, lay.ue_action_dim)), rng.uniform(
        size=(b, lay.num_uavs, lay.uav_action_dim)
    )


def test_slot_order_is_algorithm_1():
    core = core_of()
    with pytest.raises(RuntimeError, match="reset"):
        core.act_ues(np.zeros((2, 6, 4)))
    core.reset(0)
    rng = np.random.default_rng(0)
    ue, uav = random_actions(core, rng)
    with pytest.raises(RuntimeError, match="ues"):
        core.act_uavs(uav)
    before = core.uav_observations()
    core.act_ues(ue)
    after = core.uav_observations()
    # Before the UEs act there is no decision yet (all UE blocks zero); after, each UAV sees its own UEs.
    blocks = slice(-6 * (5 + 5), None)
    assert np.all(before[..., blocks] == 0)
    served = after[..., blocks].reshape(2, 3, 6, 10)[..., 0]
    assert np.array_equal(served.argmax(axis=1), core.association)
    assert np.all(served.sum(axis=1) == 1)
    with pytest.raises(RuntimeError, match="uavs"):
        core.act_ues(ue)
    core.act_uavs(uav)


def test_observations_are_normalised_float32():
    core = core_of()
    core.reset(3)
    ue = core.ue_observations()
    assert ue.dtype == np.float32 and ue.shape == (2, 6, core.layout.ue_obs_dim)
    assert np.array_equal(ue[0, :, :6], np.eye(6))  # the id, one-hot
    assert np.allclose(ue[..., -2:], core.ue_xy_m / 1000.0)
    assert np.allclose(ue[..., 6:12].reshape(2, 6, 3, 2)[:, 0], core.fleet.known_xy_m() / 1000.0)
    state = core.state()
    assert state.dtype == np.float32 and state.shape == (2, core.layout.state_dim)
    assert state[0, -1] == 0.0  # the slot index n / N
    uav = core.uav_observations()
    assert uav.shape == (2, 3, core.layout.uav_obs_dim)


def test_nonfinite_actions_name_the_agent_and_clipping_is_counted():
    core = core_of()
    core.reset(0)
    ue = np.full((2, 6, 4), 0.5)
    ue[1, 4, 2] = np.nan
    with pytest.raises(NonFiniteActionError, match=r"ue_4 \(world 1\)"):
        core.act_ues(ue)
    ue[1, 4, 2] = 1.7
    ue[0, 0, 0] = -3.0
    core.act_ues(ue)
    result = core.act_uavs(np.full((2, 3, 9), 0.5))
    assert result.info.ue_actions_clipped[1, 4] == 1 and result.info.ue_actions_clipped[0, 0] == 1
    assert result.info.ue_actions_clipped.sum() == 2


def test_episode_figures_add_up():
    core = core_of(b=3)
    core.reset(7)
    rng = np.random.default_rng(1)
    infos = []
    for _ in range(PARAMS.scenario.num_slots):
        ue, uav = random_actions(core, rng)
        core.act_ues(ue)
        result = core.act_uavs(uav)
        infos.append(result.info)
    assert result.truncated
    ep = result.episode
    omega = PARAMS.reward.energy_weight
    weighted = sum(i.ue_energy_local_j.sum(1) + i.ue_energy_offload_j.sum(1) for i in infos) + omega * sum(
        i.uav_energy_compute_j.sum(1) + i.uav_energy_fly_j.sum(1) for i in infos
    )
    assert np.allclose(ep.weighted_energy_j, weighted)
    met = np.mean([i.ue_deadline_met_wc.mean(axis=1) for i in infos], axis=0)
    assert np.allclose(ep.deadline_met_wc, met)
    assert np.allclose(ep.ue_reward, np.mean([i.ue_reward.mean(axis=1) for i in infos], axis=0))
    assert np.all((ep.deadline_met_real >= 0) & (ep.deadline_met_real <= 1))
    with pytest.raises(RuntimeError, match="reset"):
        core.act_ues(ue)


def test_rewards_are_the_models_rewards():
    core = core_of(b=1)
    core.reset(2)
    rng = np.random.default_rng(2)
    ue, uav = random_actions(core, rng)
    core.act_ues(ue)
    association = core.association.copy()
    result = core.act_uavs(uav)
    flight = core.last_flight
    assert np.array_equal(result.info.uav_energy_fly_j, flight.energy_fly_j)
    # Recompute from the infos' own factors: r_k = -E_k^w * P_k.
    assert np.allclose(result.ue_reward, -result.info.ue_weighted_energy_j * result.info.ue_penalty)
    assert np.array_equal(result.info.ue_association, association)
    assert np.allclose(result.info.ue_energy_uav_fly_j, flight.energy_fly_j[0][association[0]])


def test_heuristic_hovers_at_the_hover_power():
    core = core_of(b=2)
    summary = run_episode(core, HeuristicController(), seed=4)
    slots = PARAMS.scenario.num_slots
    assert np.allclose(summary.energy_uav_fly_j, 3 * slots * propulsion_power_w(0.0))
    assert np.all(summary.region_exits == 0)


def test_ruckig_mode_knows_the_filtered_positions_and_reports_csi_error():
    core = core_of(b=1, flight=FlightMode.RUCKIG)
    core.reset(9)
    rng = np.random.default_rng(3)
    errors, exceeded = [], []
    for _ in range(PARAMS.scenario.num_slots):
        ue, uav = random_actions(core, rng)
        core.act_ues(ue)
        result = core.act_uavs(uav)
        errors.append(result.info.ue_csi_rel_error)
        exceeded.append(result.info.ue_csi_error_exceeded)
        assert np.all(result.info.uav_tracking_error_max_m < PARAMS.flight.tracking_tolerance_m)
    known, true = core.fleet.known_xy_m(), core.fleet.true_xy_m()
    assert not np.array_equal(known, true)
    assert np.all(np.linalg.norm(known - true, axis=-1) < 10.0)
    # With GNSS-size fixes the estimate moves the CSI a little: errors above the drawn ones appear, rarely
    # past the 5 % bound.
    assert np.mean(np.concatenate(errors)) > 0
    assert result.episode.csi_error_exceeded[0] == pytest.approx(np.mean(exceeded))


def test_a_poor_position_estimate_breaks_the_robust_bound():
    noisy = MultirotorParams(gnss=PositionFixNoise(horizontal_sigma_m=40.0, vertical_sigma_m=0.5))
    core = core_of(b=1, flight=FlightMode.RUCKIG, vehicle=noisy)
    summary = run_episode(core, HeuristicController(), seed=1)
    quiet = run_episode(core_of(b=1, flight=FlightMode.RUCKIG), HeuristicController(), seed=1)
    assert summary.csi_error_exceeded[0] > quiet.csi_error_exceeded[0]
    assert summary.csi_error_exceeded[0] > 0.05


def test_same_seed_same_episode_other_seed_other_episode():
    def run(seed, flight):
        return run_episode(core_of(b=2, flight=flight), HeuristicController(), seed).mean()

    for flight in (FlightMode.IDEAL, FlightMode.RUCKIG):
        assert run(1, flight) == run(1, flight)
        assert run(1, flight) != run(2, flight)


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="params"):
        EnvConfig(params="paper")
    with pytest.raises(ValueError, match="num_worlds"):
        MecCore(EnvConfig(), num_worlds=0)
    with pytest.raises(ValueError, match="num_ues"):
        dataclasses.replace(PARAMS.scenario, num_ues=0)
