"""The Beta and Gaussian policy heads, GAE and value normalisation, against hand-worked values."""

import math

import numpy as np
import pytest
import torch

from rl.distributions import BETA_EDGE, PolicyDistribution
from rl.gae import gae
from rl.mappo import GroupBatch, MappoConfig, MappoGroup
from rl.networks import Actor
from rl.normalization import ValueNorm


def actor(dist, obs_dim=6, act_dim=3):
    torch.manual_seed(0)
    return Actor(obs_dim, act_dim, (16, 16), dist, gaussian_init_std=0.3)


def test_beta_samples_lie_inside_the_box_and_start_centred():
    a = actor(PolicyDistribution.BETA)
    obs = torch.randn(5000, 6)
    dist = a(obs)
    samples = dist.sample()
    assert torch.all((samples > 0) & (samples < 1))
    # Output gain 0.01: alpha = beta = softplus(~0) + 1, so the mean starts at the box's centre.
    assert torch.allclose(a.mode(dist), torch.full_like(samples, 0.5), atol=0.02)


def test_beta_sample_mean_matches_alpha_over_alpha_plus_beta():
    a = actor(PolicyDistribution.BETA)
    with torch.no_grad():
        a.head.linear.bias.copy_(torch.tensor([2.0, -1.0, 0.5, -1.5, 1.0, 0.0]))
    dist = a(torch.zeros(1, 6))
    alpha = torch.nn.functional.softplus(torch.tensor([2.0, -1.0, 0.5])) + 1
    beta = torch.nn.functional.softplus(torch.tensor([-1.5, 1.0, 0.0])) + 1
    expected = alpha / (alpha + beta)
    assert torch.allclose(a.mode(dist)[0], expected, atol=1e-3)  # the weights' contribution is tiny
    torch.manual_seed(1)
    samples = dist.sample((200_000,))[:, 0]
    assert torch.allclose(samples.mean(0), a.mode(dist)[0], atol=3e-3)


def test_log_probs_at_rollout_and_update_time_agree():
    for dist_kind in PolicyDistribution:
        group = MappoGroup(6, 3, 5, 2, (16, 16), dist_kind, MappoConfig())
        obs = torch.randn(64, 6)
        actions, logp = group.act(obs)
        again = group.actor(obs).log_prob(group.actor.prepare(actions))
        assert torch.allclose(logp, again, atol=1e-5), dist_kind


def test_beta_edges_are_clamped_before_log_prob():
    a = actor(PolicyDistribution.BETA)
    dist = a(torch.zeros(2, 6))
    edge = torch.tensor([[0.0, 1.0, 0.5], [1.0, 0.0, 0.0]])
    logp = dist.log_prob(a.prepare(edge))
    assert torch.all(torch.isfinite(logp))
    assert a.prepare(edge).min() == BETA_EDGE and a.prepare(edge).max() == 1 - BETA_EDGE


def test_gaussian_is_unbounded_and_centred_with_its_init_std():
    a = actor(PolicyDistribution.GAUSSIAN)
    dist = a(torch.randn(20000, 6))
    samples = dist.sample()
    assert torch.allclose(a.mode(dist).mean(), torch.tensor(0.5), atol=0.02)
    assert samples.std().item() == pytest.approx(0.3, rel=0.05)
    assert (samples < 0).any() and (samples > 1).any()  # what the environment has to clip


def test_gae_by_hand():
    # Three steps, gamma 0.5, lambda 0.5, episode ends after the last step.
    r = torch.tensor([1.0, 2.0, 3.0])
    v = torch.tensor([0.5, 1.0, 1.5])
    adv, ret = gae(r, v, gamma=0.5, lam=0.5)
    d2 = 3.0 - 1.5
    d1 = 2.0 + 0.5 * 1.5 - 1.0
    d0 = 1.0 + 0.5 * 1.0 - 0.5
    a2, a1 = d2, d1 + 0.25 * d2
    a0 = d0 + 0.25 * a1
    assert torch.allclose(adv, torch.tensor([a0, a1, a2]))
    assert torch.allclose(ret, adv + v)
    # lambda = 1: returns are the discounted reward sums.
    _, ret1 = gae(r, v, gamma=0.5, lam=1.0)
    assert torch.allclose(ret1, torch.tensor([1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3, 3.0]))


def test_gae_is_batched_over_trailing_axes():
    rng = np.random.default_rng(0)
    r = torch.tensor(rng.normal(size=(7, 3, 4)))
    v = torch.tensor(rng.normal(size=(7, 3, 4)))
    adv, _ = gae(r, v, 0.9, 0.8)
    one, _ = gae(r[:, 1, 2], v[:, 1, 2], 0.9, 0.8)
    assert torch.allclose(adv[:, 1, 2], one)


def test_value_norm_tracks_mean_and_std_and_round_trips():
    norm = ValueNorm(beta=0.99)
    torch.manual_seed(0)
    for _ in range(2000):
        norm.update(torch.randn(256) * 3.0 + 7.0)
    mean, var = norm._stats()
    assert mean.item() == pytest.approx(7.0, abs=0.1)
    assert math.sqrt(var.item()) == pytest.approx(3.0, rel=0.05)
    x = torch.linspace(-5, 20, 11)
    assert torch.allclose(norm.denormalize(norm.normalize(x)), x, atol=1e-5)
    normalised = norm.normalize(torch.randn(10000) * 3.0 + 7.0)
    assert normalised.mean().abs() < 0.1 and (normalised.std() - 1).abs() < 0.05


def test_ppo_update_moves_the_policy_towards_positive_advantages():
    group = MappoGroup(
        4, 2, 3, 1, (16,), PolicyDistribution.BETA, MappoConfig(epochs=10, minibatches=1, learning_rate=1e-2)
    )
    torch.manual_seed(0)
    obs = torch.randn(512, 4)
    actions, logp = group.act(obs)
    adv = (actions[:, 0] - 0.5) * 10  # reward a high first component
    batch = GroupBatch(obs, actions, logp, adv, torch.zeros(512, 3), torch.zeros(512, 1), torch.zeros(512, 1))
    before = group.actor.mode(group.actor(obs))[:, 0].mean().item()
    stats = group.update(batch)
    with torch.no_grad():
        new_logp = group.actor(obs).log_prob(group.actor.prepare(actions))
        after = group.actor.mode(group.actor(obs))[:, 0].mean().item()
    assert (adv * (new_logp - logp)).mean() > 0  # more likely where the advantage is positive
    assert after > before + 0.01
    assert 0.0 <= stats.clip_fraction <= 1.0 and math.isfinite(stats.value_loss)
