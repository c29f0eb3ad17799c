"""DRL+CVX (``--algo bmappo-cvx``): the environment's convex partition and the b-MAPPO that learns the rest.

The core with ``EnvConfig.partition = convex`` plays every slot with rho = mec.partition.optimal_partition on
the planner's worst-case rates (every UE assumed to transmit) and the CPU the UAVs gave; the UE action's rho
component is ignored and the UE actor learns the association only.
"""

import dataclasses
import json

import numpy as np
import pytest
import torch

from mec.channel import associated_beamformers, associated_sinr, rate_bps
from mec.computing import uav_frequencies_hz
from mec.core import EnvConfig, MecCore
from mec.params import ScenarioParams, SystemParams
from mec.partition import PartitionRule, optimal_partition
from mec.spaces import Layout
from missions import export
from rl import evaluate, train
from rl.config import Algo, TrainConfig
from rl.trainer import load_policy

SMALL = SystemParams(scenario=ScenarioParams(num_ues=6, num_uavs=3, num_slots=4))
TINY = ["--ues", "4", "--uavs", "2", "--episode-length", "8", "--n-envs", "2", "--eval-episodes", "2", "--no-progress"]


def convex_core(worlds=2):
    core = MecCore(EnvConfig(params=SMALL, partition=PartitionRule.CONVEX), worlds)
    core.reset(3)
    return core


def planned_rho(core, share, split):
    """rho* computed here from its definition: worst-case rates on h_hat with every UE transmitting, the clock
    of the UAV's share and split, optimal_partition."""
    p, ch = core.params, core.channel
    everyone = np.ones(core.association.shape, dtype=bool)
    w = associated_beamformers(ch.h_hat, everyone, core.association, p)
    rate = rate_bps(associated_sinr(w, ch.h_hat, core.association, everyone, p, eps_abs=ch.eps_abs), p)
    f_u = uav_frequencies_hz(core.association, share, split, p)
    rho, _ = optimal_partition(core.tasks.size_bits, core.tasks.complexity_wc_cpb, rate, f_u, p)
    return rho


def test_the_slot_is_played_with_the_convex_rho_on_the_cpu_the_uavs_gave():
    core = convex_core()
    rng = np.random.default_rng(0)
    lay = core.layout
    for _ in range(3):
        core.act_ues(rng.uniform(size=(2, lay.num_ues, lay.ue_action_dim)))
        uav_actions = rng.uniform(size=(2, lay.num_uavs, lay.uav_action_dim))
        decoded = core.codec.decode_uav(uav_actions)
        expected = planned_rho(core, decoded.cpu_share, decoded.cpu_split)
        result = core.act_uavs(uav_actions)
        np.testing.assert_array_equal(result.info.ue_rho, expected)
        assert np.all((expected >= 0) & (expected <= 1)) and np.any(expected > 0)


def test_the_uavs_observe_the_convex_rho_of_the_full_cpu_plan():
    core = convex_core()
    lay = core.layout
    core.act_ues(np.random.default_rng(1).uniform(size=(2, lay.num_ues, lay.ue_action_dim)))
    b, m, k = 2, lay.num_uavs, lay.num_ues
    np.testing.assert_array_equal(core.rho, planned_rho(core, np.ones((b, m)), np.ones((b, m, k))))


def test_the_rho_component_of_the_ue_action_is_ignored():
    results = []
    for rho_component in (0.0, 1.0):
        core = convex_core()
        lay = core.layout
        rng = np.random.default_rng(2)
        ue = rng.uniform(size=(2, lay.num_ues, lay.ue_action_dim))
        ue[..., lay.num_uavs] = rho_component
        core.act_ues(ue)
        results.append(core.act_uavs(rng.uniform(size=(2, lay.num_uavs, lay.uav_action_dim))))
    np.testing.assert_array_equal(results[0].ue_reward, results[1].ue_reward)
    np.testing.assert_array_equal(results[0].info.ue_rho, results[1].info.ue_rho)


def test_the_learned_partition_is_the_default_and_unchanged():
    assert EnvConfig().partition is PartitionRule.LEARNED
    core = MecCore(EnvConfig(params=SMALL), 1)
    core.reset(0)
    lay = core.layout
    ue = np.full((1, lay.num_ues, lay.ue_action_dim), 0.5)
    core.act_ues(ue)
    eps = SMALL.agent.rho_hat_margin
    np.testing.assert_allclose(core.rho, -eps + (1 + eps) * 0.5)


def test_bmappo_cvx_trains_evaluates_and_exports_through_the_clis(tmp_path, run_main):
    out = tmp_path / "cvx"
    result = run_main(train.main, *TINY, "--algo", "bmappo-cvx", "--episodes", "4", "--out", out)
    assert result.returncode == 0, result.stderr
    config = TrainConfig.from_json((out / "config.json").read_text())
    assert config.algo is Algo.BMAPPO_CVX and config.env.partition is PartitionRule.CONVEX
    _, ue, _ = load_policy(out / "checkpoint.pt")
    # The UE actor draws the M = 2 association scores only: rho is not its action.
    layout = Layout.of(config.env.params)
    actions, _ = ue.act(torch.zeros(1, layout.num_ues, layout.ue_obs_dim))
    assert actions.shape[-1] == config.env.params.num_uavs
    checkpoint = out / "checkpoint.pt"
    result = run_main(evaluate.main, "--checkpoint", checkpoint, "--episodes", "2", "--json", "--no-progress")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["algo"] == "bmappo-cvx"
    mission = tmp_path / "mission"
    result = run_main(export.main, "--checkpoint", out / "checkpoint.pt", "--slots", "4", "--out", mission)
    assert result.returncode == 0, result.stderr


def test_a_partition_that_does_not_fit_the_algorithm_is_refused(tmp_path, run_main):
    result = run_main(train.main, *TINY, "--algo", "bmappo-cvx", "--set", "env.partition=learned", "--out", tmp_path)
    assert result.returncode == 2
    assert "env.partition = learned does not fit algo = bmappo-cvx" in result.stderr
    with pytest.raises(ValueError, match=r"env\.partition = convex does not fit algo = bmappo:"):
        TrainConfig(env=dataclasses.replace(TrainConfig().env, partition=PartitionRule.CONVEX))


def test_the_autoregressive_ue_actor_is_refused_with_the_convex_partition(tmp_path, run_main):
    argv = [*TINY, "--algo", "bmappo-cvx", "--set", "mappo.ue_actor=autoregressive", "--out", tmp_path / "r"]
    result = run_main(train.main, *argv)
    assert result.returncode == 2
    assert "rho is not learned: use mappo.ue_actor = mlp" in result.stderr
