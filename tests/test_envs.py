"""The PettingZoo views: API and seed tests, and that each is a B = 1 window on the core, nothing more."""

import dataclasses

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test

import mec.env_aec
import mec.env_parallel
from mec.core import EnvConfig, MecCore
from mec.env_aec import MecAECEnv, env
from mec.env_parallel import MecParallelEnv, parallel_env
from mec.params import ScenarioParams, SystemParams
from uavflight.fleet.config import FleetConfig, FlightMode

SMALL = SystemParams(scenario=ScenarioParams(num_ues=4, num_uavs=2, num_slots=12))


def small_config(flight=FlightMode.IDEAL):
    return EnvConfig(params=SMALL, fleet=FleetConfig(mode=flight))


@pytest.mark.parametrize("flight", [FlightMode.IDEAL, FlightMode.RUCKIG])
def test_aec_api(flight):
    api_test(env(config=small_config(flight)), num_cycles=30)


@pytest.mark.parametrize("flight", [FlightMode.IDEAL, FlightMode.RUCKIG])
def test_parallel_api(flight):
    parallel_api_test(parallel_env(config=small_config(flight)), num_cycles=30)


@pytest.mark.parametrize("flight", [FlightMode.IDEAL, FlightMode.RUCKIG])
def test_seeds(flight):
    seed_test(lambda: env(config=small_config(flight)), num_cycles=15)
    parallel_seed_test(lambda: parallel_env(config=small_config(flight)), num_cycles=15)


def _actions(rng, core):
    lay = core.layout
    return rng.uniform(size=(1, lay.num_ues, lay.ue_action_dim)), rng.uniform(
        size=(1, lay.num_uavs, lay.uav_action_dim)
    )


@pytest.mark.parametrize("flight", [FlightMode.IDEAL, FlightMode.RUCKIG])
def test_aec_view_equals_the_core(flight):
    cfg = small_config(flight)
    view = MecAECEnv(config=cfg)
    core = MecCore(cfg)
    view.reset(seed=11)
    core.reset(11)
    rng = np.random.default_rng(0)
    for _ in range(cfg.params.scenario.num_slots):
        ue_a, uav_a = _actions(rng, core)
        ue_obs = core.ue_observations()
        for k in range(4):
            assert view.agent_selection == f"ue_{k}"
            assert np.array_equal(view.observe(f"ue_{k}"), ue_obs[0, k])
            view.step(ue_a[0, k].astype(np.float32))
        core.act_ues(ue_a.astype(np.float32))
        uav_obs = core.uav_observations()
        for m in range(2):
            assert view.agent_selection == f"uav_{m}"
            assert np.array_equal(view.observe(f"uav_{m}"), uav_obs[0, m])
            view.step(uav_a[0, m].astype(np.float32))
        result = core.act_uavs(uav_a.astype(np.float32))
        for k in range(4):
            assert view.rewards[f"ue_{k}"] == result.ue_reward[0, k]
            assert view.infos[f"ue_{k}"]["energy_offload_j"] == result.info.ue_energy_offload_j[0, k]
        for m in range(2):
            assert view.rewards[f"uav_{m}"] == result.uav_reward[0, m]
    assert all(view.truncations.values())
    assert view.infos["ue_0"]["episode"] == result.episode.world(0)


@pytest.mark.parametrize("flight", [FlightMode.IDEAL, FlightMode.RUCKIG])
def test_parallel_view_equals_the_core_with_uavs_seeing_the_previous_slot(flight):
    cfg = small_config(flight)
    view = MecParallelEnv(config=cfg)
    core = MecCore(cfg)
    obs, _ = view.reset(seed=5)
    core.reset(5)
    rng = np.random.default_rng(1)
    first = True
    for _ in range(cfg.params.scenario.num_slots):
        uav_obs = core.uav_observations()  # before the UEs act: last slot's decisions
        if first:
            # No decision yet: every UE block is zero.
            assert np.all(uav_obs[0, :, -4 * (5 + SMALL.tasks.num_types) :] == 0)
            first = False
        assert np.array_equal(obs["uav_1"], uav_obs[0, 1])
        assert np.array_equal(obs["ue_3"], core.ue_observations()[0, 3])
        ue_a, uav_a = _actions(rng, core)
        actions = {f"ue_{k}": ue_a[0, k] for k in range(4)} | {f"uav_{m}": uav_a[0, m] for m in range(2)}
        obs, rewards, _, truncations, infos = view.step(actions)
        core.act_ues(ue_a)
        result = core.act_uavs(uav_a)
        assert rewards["uav_0"] == result.uav_reward[0, 0]
        assert rewards["ue_2"] == result.ue_reward[0, 2]
    assert all(truncations.values()) and view.agents == []
    assert infos["uav_1"]["episode"]["weighted_energy_j"] == result.episode.world(0)["weighted_energy_j"]


def test_bad_actions_name_the_agent_and_clipping_is_counted():
    par = MecParallelEnv(config=small_config())
    par.reset(seed=0)
    actions = {a: par.action_space(a).sample() for a in par.agents}
    actions["uav_1"] = np.full(par.action_space("uav_1").shape, np.nan, dtype=np.float32)
    with pytest.raises(ValueError, match="uav_1"):
        par.step(actions)
    actions["uav_1"] = par.action_space("uav_1").sample()
    actions["ue_2"] = np.array([1.5, -0.2, 0.5], dtype=np.float32)
    _, _, _, _, infos = par.step(actions)
    assert infos["ue_2"]["actions_clipped"] == 2
    assert infos["ue_1"]["actions_clipped"] == 0

    aec = MecAECEnv(config=small_config())
    aec.reset(seed=0)
    with pytest.raises(ValueError, match="ue_0"):
        aec.step(np.array([np.inf, 0.0, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match=r"ue_0.*shape"):
        aec.step(np.zeros(5, dtype=np.float32))


def test_unknown_arguments_raise_and_overrides_apply():
    with pytest.raises(TypeError, match="nonsense"):
        env(nonsense=1)
    with pytest.raises(TypeError, match="nonsense"):
        parallel_env(nonsense=1)
    with pytest.raises(ValueError, match="render_mode"):
        env(render_mode="human")
    with pytest.raises(ValueError, match="flight"):
        env(flight="warp")
    e = parallel_env(flight="ruckig", num_ues=3, num_uavs=2)
    assert e.core.config.flight is FlightMode.RUCKIG
    assert e.possible_agents == ["ue_0", "ue_1", "ue_2", "uav_0", "uav_1"]
    e.close()


def test_docstrings_are_doc_pages():
    for module in (mec.env_aec, mec.env_parallel):
        doc = module.__doc__
        for section in ("Agents", "Arguments", "Version history"):
            assert section in doc, (module.__name__, section)
    for section in ("Observation spaces", "Action spaces", "Rewards", "Infos"):
        assert section in mec.env_aec.__doc__
    assert "PREVIOUS slot" in mec.env_parallel.__doc__


def test_spaces_are_cached_and_fit_the_layout():
    e = parallel_env(config=small_config())
    lay = e.layout
    assert e.observation_space("ue_0") is e.observation_space("ue_0")
    assert e.observation_space("ue_0").shape == (lay.ue_obs_dim,)
    assert e.observation_space("uav_0").shape == (lay.uav_obs_dim,)
    assert e.action_space("uav_1").shape == (3 + 4,)
    obs, _ = e.reset(seed=3)
    assert all(e.observation_space(a).contains(o) for a, o in obs.items())


def test_episode_length_follows_the_parameters():
    cfg = dataclasses.replace(
        small_config(), params=dataclasses.replace(SMALL, scenario=dataclasses.replace(SMALL.scenario, num_slots=3))
    )
    e = parallel_env(config=cfg)
    e.reset(seed=0)
    for n in range(3):
        _, _, _, trunc, _ = e.step({a: e.action_space(a).sample() for a in e.agents})
        assert all(trunc.values()) == (n == 2)
