"""The autoregressive UE actor: rho drawn from the branch of the UAV the scores pick; its log-probabilities
against scipy, its conditional structure by sampling, and a tiny training run through the CLI."""

import numpy as np
import pytest
import torch
from scipy import stats
from torch.distributions import Beta, Normal
from ue_observations import OBS_DIM, K, M, observations

from rl import train
from rl.distributions import AssociationThenPartition, PolicyDistribution
from rl.mappo import MappoConfig, MappoGroup
from rl.networks import AutoregressiveUeActor, UeActorKind
from rl.trainer import load_policy


def actor(kind):
    torch.manual_seed(0)
    return AutoregressiveUeActor(K, M, OBS_DIM, (16, 16), kind, gaussian_init_std=0.3)


@pytest.mark.parametrize("kind", list(PolicyDistribution))
def test_samples_have_the_ue_action_shape_and_start_centred(kind):
    a = actor(kind)
    dist = a(observations(4000))
    samples = dist.sample()
    assert samples.shape == (4000, M + 1)
    if kind is PolicyDistribution.BETA:
        assert torch.all((samples > 0) & (samples < 1))
    # Output gain 0.01: every mean starts near the box's centre, as the MLP actor's (a Gaussian score's
    # mean is the sum of two such layers, unsquashed: within 0.05 of it).
    atol = 0.02 if kind is PolicyDistribution.BETA else 0.05
    assert torch.allclose(a.mode(dist), torch.full_like(samples, 0.5), atol=atol)


def test_beta_log_prob_is_the_scores_plus_the_chosen_branch_by_scipy():
    a = actor(PolicyDistribution.BETA)
    obs = observations(200, seed=1)
    dist = a(obs)
    actions = a.prepare(dist.sample())
    got = dist.log_prob(actions).detach().numpy().astype(np.float64)
    s_a, s_b = dist.score_dist.concentration1.detach().numpy(), dist.score_dist.concentration0.detach().numpy()
    r_a, r_b = dist.rho_dist.concentration1.detach().numpy(), dist.rho_dist.concentration0.detach().numpy()
    x = actions.numpy().astype(np.float64)
    chosen = np.argmax(np.clip(x[:, :M], 0, 1), axis=1)  # the environment's pick
    rows = np.arange(len(x))
    want = stats.beta.logpdf(x[:, :M], s_a, s_b).sum(axis=1)
    want += stats.beta.logpdf(x[:, M], r_a[rows, chosen], r_b[rows, chosen])
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)
    entropy = stats.beta.entropy(s_a, s_b).sum(axis=1) + stats.beta.entropy(r_a, r_b).mean(axis=1)
    np.testing.assert_allclose(dist.entropy().detach().numpy(), entropy, rtol=1e-4, atol=1e-5)


def test_rho_follows_the_branch_the_scores_pick():
    # Hand-set parameters: UAV m's branch has mean rho (m + 1) / 4; the scores favour nobody much.
    score = Beta(torch.full((1, M), 2.0), torch.full((1, M), 2.0))
    conc = torch.tensor([[1.0, 2.0, 3.0]]) * 20
    rho = Beta(conc, 80.0 - conc)  # means 0.25, 0.5, 0.75
    dist = AssociationThenPartition(score, rho)
    torch.manual_seed(3)
    samples = dist.sample((60_000,))[:, 0]  # (N, M + 1)
    picked = samples[:, :M].argmax(dim=-1)
    for m in range(M):
        share = samples[picked == m, M]
        assert len(share) > 15_000  # each UAV picked about a third of the time
        assert share.mean().item() == pytest.approx((m + 1) / 4, abs=0.005)
    mean = dist.mean[0]
    assert torch.allclose(mean[:M], torch.full((M,), 0.5))
    assert mean[M].item() == pytest.approx(0.25)  # all scores tie at 0.5: the lowest index, as the env picks


def test_gaussian_picks_as_the_environment_clips():
    score = Normal(torch.tensor([[1.4, 1.2, 0.3]]), torch.full((1, M), 1e-6))  # both first two clip to 1
    rho = Normal(torch.tensor([[0.1, 0.6, 0.9]]), torch.full((1, M), 1e-6))
    dist = AssociationThenPartition(score, rho)
    assert dist.chosen(score.mean).item() == 0  # clipped tie 1 = 1: the lower index
    assert dist.sample()[0, M].item() == pytest.approx(0.1, abs=1e-4)
    action = torch.tensor([[0.2, 1.3, 0.1, 0.6]])
    want = score.log_prob(action[:, :M]).sum(-1) + Normal(0.6, 1e-6).log_prob(torch.tensor(0.6))
    assert torch.allclose(dist.log_prob(action), want)


@pytest.mark.parametrize("kind", list(PolicyDistribution))
def test_log_probs_at_rollout_and_update_time_agree(kind):
    cfg = MappoConfig(ue_actor=UeActorKind.AUTOREGRESSIVE)
    group = MappoGroup(OBS_DIM, M + 1, 7, K, (16, 16), kind, cfg, actor(kind))
    obs = observations(256, seed=2)
    actions, logp = group.act(obs)
    again = group.actor(obs).log_prob(group.actor.prepare(actions))
    assert torch.allclose(logp, again, atol=1e-5)


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="ue_actor"):
        MappoConfig(ue_actor="autoregressive")
    with pytest.raises(ValueError, match="obs_dim"):
        AutoregressiveUeActor(K, M, K + 2 * M, (16,), PolicyDistribution.BETA, 0.3)
    with pytest.raises(ValueError, match="batch shape"):
        AssociationThenPartition(Beta(torch.ones(2, M), torch.ones(2, M)), Beta(torch.ones(M), torch.ones(M)))


@pytest.mark.parametrize("algo", ["bmappo", pytest.param("mappo", marks=pytest.mark.slow)])
def test_a_tiny_run_through_the_cli(tmp_path, algo, capsys):
    out = tmp_path / "run"
    argv = ["--algo", algo, "--episodes", "2", "--n-envs", "1", "--episode-length", "8", "--ues", "4", "--uavs", "2"]
    argv += ["--out", str(out), "--no-progress", "--eval-episodes", "1", "--flight", "ideal"]
    argv += ["--set", "mappo.ue_actor=autoregressive"]
    assert train.main(argv) == 0
    config = (out / "config.json").read_text()
    assert '"ue_actor": "autoregressive"' in config
    _, ue, _ = load_policy(out / "checkpoint.pt")
    assert isinstance(ue.actor, AutoregressiveUeActor)
