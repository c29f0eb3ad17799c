"""The whole learning pipeline improves a policy when the reward says how: rollout, GAE, advantages and
the PPO update line up agent by agent. The UE reward is replaced by a contextual bandit (1 when a UE picks
the UAV its id names, else 0); a misaligned trace, a flipped advantage or a broken log-probability
leaves the share at chance (1/M) or drives it down."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import mec.core
from rl.config import Algo
from rl.train import build_parser, config_from_args
from rl.trainer import Trainer

pytestmark = pytest.mark.slow  # four trainings of 24 updates each


@pytest.mark.parametrize("ue_actor", ["mlp", "autoregressive"])
@pytest.mark.parametrize("algo", [Algo.BMAPPO, Algo.MAPPO])
def test_ue_policy_learns_a_contextual_bandit(tmp_path, monkeypatch, algo, ue_actor):
    real = mec.core.compute_rewards

    def bandit(params, outcome, decisions, *args, **kwargs):
        terms = real(params, outcome, decisions, *args, **kwargs)
        target = np.arange(params.num_ues) % params.num_uavs  # UE k's UAV is k mod M
        return dataclasses.replace(terms, ue_reward=(decisions.association == target).astype(float))

    monkeypatch.setattr(mec.core, "compute_rewards", bandit)
    args = ["--algo", algo.value, "--flight", "ideal", "--ues", "6", "--uavs", "3", "--episode-length", "25"]
    args += ["--n-envs", "4", "--episodes", "96", "--no-progress", "--set", f"mappo.ue_actor={ue_actor}"]
    trainer = Trainer(config_from_args(build_parser().parse_args(args)), tmp_path, progress=False)
    history = trainer.run().history
    hit = np.array([row["ue_reward"] for row in history])  # the share of UE-slots on their target
    assert abs(hit[:4].mean() - 1 / 3) < 0.08  # chance at the start
    # measured after 24 updates: 0.87 (Beta), 0.95 (Gaussian); autoregressive actor: see the test ids' run
    assert hit[-4:].mean() > 0.7
