"""The whole learning pipeline improves a policy when the reward says how: rollout, GAE, advantages and
the PPO update line up agent by agent. The UE reward is replaced by a contextual bandit, 1 when a UE picks
its target UAV, else 0: the UAV its id names (k mod M), or the UAV nearest to it by the positions it
observes (the heuristic's association, a function of 2M + 2 observed coordinates); a misaligned trace, a
flipped advantage or a broken log-probability leaves the share at chance (1/M) or drives it down."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pytest

import mec.core
from rl.config import Algo
from rl.policy_action import PolicyAction
from rl.train import build_parser, config_from_args
from rl.trainer import Trainer

pytestmark = pytest.mark.slow  # trainings of 24 and 48 updates

#: The per-iteration figures of one world batch: 4 worlds, one row each.
N_ENVS = 4


def by_id(params, ue_obs: np.ndarray) -> np.ndarray:
    """UE k's target is UAV k mod M."""
    return np.broadcast_to(np.arange(params.num_ues) % params.num_uavs, ue_obs.shape[:2])


def nearest(params, ue_obs: np.ndarray) -> np.ndarray:
    """Each UE's target is the UAV nearest to it by the positions in its observation (mec.spaces: the UAVs'
    2M after the K-long id, its own in the last 2; both divided by the region's side)."""
    k, m = params.num_ues, params.num_uavs
    uav_xy = ue_obs[..., k : k + 2 * m].reshape(*ue_obs.shape[:2], m, 2)
    return np.linalg.norm(uav_xy - ue_obs[..., None, -2:], axis=-1).argmin(axis=-1)


def train_bandit(
    tmp_path, monkeypatch, algo: Algo, ue_actor: str, target: Callable, episodes: int
) -> tuple[np.ndarray, float]:
    """Train on 6 UEs and 3 UAVs, 25-slot episodes in 4 worlds, with the UE reward 1 where a UE picks
    target(params, the UE observations of the slot) (B, K), else 0. Returns the sampled policy's share on
    target per iteration (the UE reward's mean), and the share of its deterministic decision (4 worlds) at the
    end."""
    real = mec.core.compute_rewards
    real_obs = mec.core.MecCore.ue_observations
    seen = {}

    def observed(core):  # the slot's UE observations, which every slot reads before the UEs act
        seen["obs"] = real_obs(core)
        return seen["obs"]

    def bandit(params, outcome, decisions, *args, **kwargs):
        terms = real(params, outcome, decisions, *args, **kwargs)
        hit = decisions.association == target(params, seen["obs"])
        return dataclasses.replace(terms, ue_reward=hit.astype(float))

    monkeypatch.setattr(mec.core, "compute_rewards", bandit)
    monkeypatch.setattr(mec.core.MecCore, "ue_observations", observed)
    args = ["--algo", algo.value, "--flight", "ideal", "--ues", "6", "--uavs", "3", "--episode-length", "25"]
    args += ["--n-envs", str(N_ENVS), "--episodes", str(episodes), "--eval-episodes", "4", "--no-progress"]
    # The budgets below were measured at the paper's constant learning rate, which the bandit keeps.
    args += ["--set", f"mappo.ue_actor={ue_actor}", "--set", "mappo.lr_schedule=constant"]
    trainer = Trainer(config_from_args(build_parser().parse_args(args)), tmp_path, progress=False)
    result = trainer.run()
    hit = np.array([row["ue_reward"] for row in result.history]).reshape(-1, N_ENVS).mean(axis=1)
    return hit, trainer.evaluate(4, PolicyAction.DECISION)["ue_reward"]


@pytest.mark.parametrize("ue_actor", ["mlp", "autoregressive", "hybrid"])
@pytest.mark.parametrize("algo", [Algo.BMAPPO, Algo.MAPPO])
def test_ue_policy_learns_a_contextual_bandit(tmp_path, monkeypatch, algo, ue_actor):
    hit, _ = train_bandit(tmp_path, monkeypatch, algo, ue_actor, by_id, episodes=96)
    assert abs(hit[0] - 1 / 3) < 0.08  # chance at the start
    # measured, the share in the 24th update: MLP 0.88 (Beta), 0.95 (Gaussian); autoregressive 0.86, 0.90;
    # hybrid 0.96, 0.94 (80 % first reached in updates 22, 15; 23, 17; 14, 18)
    assert hit[-4:].mean() > 0.7


@pytest.mark.parametrize("algo", [Algo.BMAPPO, Algo.MAPPO])
def test_hybrid_ue_actor_learns_the_nearest_uav(tmp_path, monkeypatch, algo):
    # The budget: 48 updates of 600 UE-slots each (192 episodes of 25 slots in 4 worlds, 6 UEs), the paper's
    # learning rate. Measured: 80 % first reached after 20 (Beta) and 26 (Gaussian) updates, the last 8 at
    # 0.85 and 0.86, the deterministic evaluation (the likeliest UAV) at 0.975 and 0.99. With the same budget
    # the MLP actor stays at chance (0.31, 0.28 in the 48th update) and the autoregressive one reaches 0.66
    # and 0.73, never 80 %.
    hit, deterministic = train_bandit(tmp_path, monkeypatch, algo, "hybrid", nearest, episodes=192)
    assert abs(hit[0] - 1 / 3) < 0.08
    assert hit[-8:].mean() >= 0.8
    assert deterministic >= 0.9
