"""The hybrid UE actor: the UAV from a Categorical, then rho from the chosen UAV's branch. Its log-probabilities
and entropies against torch.distributions built by hand from its layers, its conditional structure, the
action box it hands the environment, its deterministic action (with beta_median against closed forms and
quadrature), and tiny training runs through the CLI. The bandits it must learn are in tests/test_rl_learns.py."""

import json

import numpy as np
import pytest
import torch
from scipy import stats
from torch.distributions import Beta, Categorical, Normal
from ue_observations import OBS_DIM, K, M, Z, observations

from mec.action_codec import ActionCodec
from mec.spaces import Layout
from rl import evaluate, train
from rl.distributions import CategoricalThenPartition, PolicyDistribution, beta_median
from rl.mappo import MappoConfig, MappoGroup
from rl.networks import OFFSET_SCALE, HybridUeActor, UeActorKind, uav_branch_inputs
from rl.trainer import load_policy

EPS = 0.2  # rho_hat's margin (AgentParams.rho_hat_margin's default)


def actor(kind, with_rho=True, seed=0):
    torch.manual_seed(seed)
    a = HybridUeActor(K, M, OBS_DIM, (16, 16), kind, gaussian_init_std=0.3, with_rho=with_rho)
    # Away from the near-uniform start, so that a wrong branch or a wrong weight shows.
    with torch.no_grad():
        for p in a.parameters():
            p.add_(0.5 * torch.randn_like(p))
    return a


def by_hand(a, obs):
    """The actor's distributions rebuilt from its layers, independently of HybridUeActor.forward: the
    Categorical over the UAVs and the per-UAV partition distributions (or None)."""
    embedding = a.trunk(obs)
    uav_xy = obs[:, K : K + 2 * M].reshape(-1, M, 2)
    offset = (uav_xy - obs[:, None, -2:]) * OFFSET_SCALE
    distance = torch.sqrt((offset**2).sum(-1, keepdim=True))
    inputs = torch.cat((offset, distance, embedding[:, None, :].expand(-1, M, -1)), dim=-1)
    features = a.branch(inputs)
    logits = a.logit_out(features)[..., 0] + a.logit_by_index(embedding)
    association = Categorical(logits=logits)
    if not a.with_rho:
        return association, None
    out = a.rho_out(features)
    if a.distribution is PolicyDistribution.BETA:
        sp = torch.nn.functional.softplus
        return association, Beta(sp(out[..., 0]) + 1.0, sp(out[..., 1]) + 1.0)
    return association, Normal(out[..., 0], torch.exp(a.log_std[0]).expand(out.shape[:-1]))


def branch(dist, index):
    """Branch `index` (N,) of a per-UAV distribution (N, M), built anew."""
    rows = torch.arange(index.shape[0])
    if isinstance(dist, Beta):
        return Beta(dist.concentration1[rows, index], dist.concentration0[rows, index])
    return Normal(dist.loc[rows, index], dist.scale[rows, index])


@pytest.mark.parametrize("kind", list(PolicyDistribution))
def test_samples_are_a_one_hot_then_x_and_start_uniform(kind):
    torch.manual_seed(0)
    fresh = HybridUeActor(K, M, OBS_DIM, (16, 16), kind, gaussian_init_std=0.3)
    dist = fresh(observations(4000))
    samples = dist.sample()
    assert samples.shape == (4000, M + 1)
    scores = samples[:, :M]
    assert torch.all((scores == 0) | (scores == 1)) and torch.all(scores.sum(-1) == 1)
    if kind is PolicyDistribution.BETA:
        assert torch.all((samples[:, M] > 0) & (samples[:, M] < 1))
    # Output gain 0.01: a uniform association, x centred (Beta median, Gaussian mean 0.5).
    assert torch.allclose(dist.association.probs, torch.full((4000, M), 1 / M), atol=0.01)
    assert torch.allclose(fresh.mode(dist)[:, M], torch.full((4000,), 0.5), atol=0.02)
    assert abs(scores.mean(0) - 1 / M).max() < 0.03  # the draws follow the probabilities


@pytest.mark.parametrize("with_rho", [True, False])
@pytest.mark.parametrize("kind", list(PolicyDistribution))
def test_log_prob_and_entropy_are_the_categorical_plus_the_chosen_branch(kind, with_rho):
    a = actor(kind, with_rho)
    obs = observations(300, seed=1)
    dist = a(obs)
    actions = a.prepare(dist.sample())
    association, partition = by_hand(a, obs)
    chosen = actions[:, :M].argmax(-1)
    want = association.log_prob(chosen)
    if with_rho:
        want = want + branch(partition, chosen).log_prob(actions[:, M])
    torch.testing.assert_close(dist.log_prob(actions), want, rtol=1e-5, atol=1e-5)
    # The joint's exact entropy: H(m) + sum_m pi_m H(x | m).
    h = association.entropy()
    if with_rho:
        h = h + (association.probs * partition.entropy()).sum(-1)
    torch.testing.assert_close(dist.entropy(), h, rtol=1e-5, atol=1e-5)
    if with_rho and kind is PolicyDistribution.BETA:  # and the Beta terms once more by scipy
        x = actions[:, M].detach().double().numpy()
        c1, c0 = (t.detach().double().numpy() for t in (partition.concentration1, partition.concentration0))
        rows = np.arange(len(x))
        logp = np.log(association.probs.detach().double().numpy()[rows, chosen.numpy()])
        logp += stats.beta.logpdf(x, c1[rows, chosen.numpy()], c0[rows, chosen.numpy()])
        np.testing.assert_allclose(dist.log_prob(actions).detach().numpy(), logp, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("kind", list(PolicyDistribution))
def test_rho_sees_the_chosen_uavs_branch_and_no_other(kind):
    a = actor(kind)
    obs = observations(50, seed=2)
    embedding = a.trunk(obs)
    base = a.head(embedding, _inputs(obs, embedding))
    zero = torch.zeros(50, dtype=torch.long)

    def moved(uav):
        inputs = _inputs(obs, embedding).clone()
        inputs[:, uav, :3] += torch.tensor([0.7, -0.4, 0.3])  # that UAV's offset and distance only
        return a.head(embedding, inputs)

    def params(d):
        b = d.rho_at(zero)
        return (b.concentration1, b.concentration0) if isinstance(b, Beta) else (b.loc, b.scale)

    same, other = moved(1), moved(0)
    for got, want in zip(params(same), params(base), strict=True):
        torch.testing.assert_close(got, want)  # UAV 1's branch moved: UAV 0's rho unchanged
    assert not torch.allclose(same.association.logits, base.association.logits)  # but the choice sees it
    assert not torch.allclose(params(other)[0], params(base)[0])  # UAV 0's own branch moved: its rho changes
    # The log-probability of an action takes x's density from the branch of the UAV its one-hot names.
    x = torch.full((50,), 0.3)
    for uav in range(M):
        action = torch.cat((torch.nn.functional.one_hot(torch.full((50,), uav), M).float(), x[:, None]), dim=-1)
        index = torch.full((50,), uav)
        want = base.association.log_prob(index) + base.rho_at(index).log_prob(x)
        torch.testing.assert_close(base.log_prob(action), want)
    assert not torch.allclose(base.rho_at(zero).log_prob(x), base.rho_at(zero + 1).log_prob(x))


def _inputs(obs, embedding):
    return uav_branch_inputs(obs, embedding, K, M)


def test_x_is_drawn_from_the_drawn_uavs_branch():
    # Hand-set: UAV m is drawn with probability (0.2, 0.3, 0.5) and its branch has mean x (m + 1) / 4.
    conc = torch.tensor([[1.0, 2.0, 3.0]]) * 20
    dist = CategoricalThenPartition(Categorical(probs=torch.tensor([[0.2, 0.3, 0.5]])), Beta(conc, 80.0 - conc))
    torch.manual_seed(3)
    samples = dist.sample((60_000,))[:, 0]
    picked = samples[:, :M].argmax(-1)
    for m, share in enumerate((0.2, 0.3, 0.5)):
        assert (picked == m).float().mean().item() == pytest.approx(share, abs=0.01)
        assert samples[picked == m, M].mean().item() == pytest.approx((m + 1) / 4, abs=0.005)


@pytest.mark.parametrize("kind", list(PolicyDistribution))
def test_the_action_decodes_to_the_sampled_uav_and_rho(kind):
    a = actor(kind)
    codec = ActionCodec(Layout(K, M, Z), EPS, 5.0)
    obs = observations(4 * K, seed=4).reshape(4, K, OBS_DIM)
    dist = a(obs)
    torch.manual_seed(5)
    actions = dist.sample().numpy()
    clipped = np.clip(actions, 0.0, 1.0)  # what the core does to every action first (a Gaussian x may leave)
    decisions = codec.decode_ue(clipped)
    np.testing.assert_array_equal(decisions.association, np.nonzero(actions[..., :M])[-1].reshape(4, K))
    np.testing.assert_array_equal(decisions.association, dist.chosen(torch.from_numpy(actions)).numpy())
    rho = np.maximum(-EPS + (1 + EPS) * clipped[..., M], 0.0)
    np.testing.assert_allclose(decisions.rho, rho, rtol=1e-6, atol=1e-7)
    # A Categorical sure of UAV 2 gives association 2 whatever the x.
    sure = CategoricalThenPartition(Categorical(logits=torch.tensor([[0.0, 0.0, 60.0]])), Beta(torch.ones(1, M), 1))
    assert codec.decode_ue(sure.sample().numpy()[None]).association.item() == 2


def test_the_deterministic_action_is_the_likeliest_uav_and_its_branch_median():
    # UAV 1 likeliest; its branch Beta(1, 4): median 1 - 2^(-1/4) = 0.1591, mean 0.2. With epsilon 0.2 the
    # threshold of local computing is x = 1/6 = 0.1667: the median decodes to rho = 0, the mean would transmit.
    logits = torch.tensor([[0.1, 2.0, -1.0]])
    dist = CategoricalThenPartition(
        Categorical(logits=logits), Beta(torch.tensor([[3.0, 1.0, 2.0]]), torch.tensor([[3.0, 4.0, 9.0]]))
    )
    action = dist.deterministic()
    torch.testing.assert_close(action, torch.tensor([[0.0, 1.0, 0.0, 1 - 0.5**0.25]]))
    codec = ActionCodec(Layout(1, M, Z), EPS, 5.0)
    assert codec.decode_ue(action.numpy()[None]).rho.item() == 0.0
    assert codec.decode_ue(np.array([[[0.0, 1.0, 0.0, 0.2]]])).rho.item() > 0.0  # the mean's decision
    gauss = CategoricalThenPartition(Categorical(logits=logits), Normal(torch.tensor([[0.9, 0.4, 0.1]]), 0.3))
    torch.testing.assert_close(gauss.deterministic(), torch.tensor([[0.0, 1.0, 0.0, 0.4]]))
    alone = CategoricalThenPartition(Categorical(logits=torch.tensor([[0.5, 0.5, 0.1]])))
    torch.testing.assert_close(alone.deterministic(), torch.tensor([[1.0, 0.0, 0.0]]))  # a tie: the lower index


def test_beta_median_against_closed_forms_and_quadrature():
    a = torch.tensor([1.0, 2.5, 7.0, 1.0, 1.0, 3.0, 40.0])
    b = torch.tensor([1.0, 2.5, 7.0, 4.0, 1.7, 1.0, 2.0])
    got = beta_median(a, b)
    assert got.dtype == torch.float32 and got.shape == (7,)
    closed = [0.5, 0.5, 0.5, 1 - 0.5**0.25, 1 - 0.5 ** (1 / 1.7), 0.5 ** (1 / 3)]  # a = b; a = 1; b = 1
    torch.testing.assert_close(got[:6], torch.tensor(closed), rtol=1e-6, atol=1e-7)
    # Any parameters: the CDF at the median is 1/2 (trapezoidal rule on torch's density, 2e5 intervals).
    rng = np.random.default_rng(0)
    c1 = torch.tensor(rng.uniform(1.1, 30.0, 20), dtype=torch.float64)
    c0 = torch.tensor(rng.uniform(1.1, 30.0, 20), dtype=torch.float64)
    median = beta_median(c1, c0)
    for al, be, x in zip(c1, c0, median, strict=True):
        grid = torch.linspace(0.0, float(x), 200_001, dtype=torch.float64)
        density = Beta(al, be).log_prob(grid[1:]).exp()
        density = torch.cat((torch.zeros(1, dtype=torch.float64), density))  # alpha > 1: 0 at x = 0
        assert float(torch.trapezoid(density, grid)) == pytest.approx(0.5, abs=1e-6)
    np.testing.assert_allclose(median.numpy(), stats.beta.median(c1.numpy(), c0.numpy()), rtol=1e-10)
    # Broadcast, and bad parameters refused.
    assert beta_median(torch.tensor([[2.0], [3.0]]), torch.tensor([2.0, 5.0, 9.0])).shape == (2, 3)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="concentration"):
            beta_median(torch.tensor([2.0, bad]), torch.tensor([2.0, 2.0]))


@pytest.mark.parametrize("with_rho", [True, False])
@pytest.mark.parametrize("kind", list(PolicyDistribution))
def test_log_probs_at_rollout_and_update_time_agree(kind, with_rho):
    cfg = MappoConfig(ue_actor=UeActorKind.HYBRID)
    group = MappoGroup(OBS_DIM, M + with_rho, 7, K, (16, 16), kind, cfg, actor(kind, with_rho))
    obs = observations(256, seed=6)
    for deterministic in (False, True):
        actions, logp = group.act(obs, deterministic)
        assert actions.shape == (256, M + with_rho)
        again = group.actor(obs).log_prob(group.actor.prepare(actions))
        torch.testing.assert_close(logp, again)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="obs_dim"):
        HybridUeActor(K, M, K + 2 * M, (16,), PolicyDistribution.BETA, 0.3)
    with pytest.raises(ValueError, match="gaussian_init_std"):
        HybridUeActor(K, M, OBS_DIM, (16,), PolicyDistribution.GAUSSIAN, 0.0)
    with pytest.raises(ValueError, match="batch shape"):
        CategoricalThenPartition(Categorical(logits=torch.zeros(2, M)), Beta(torch.ones(M), torch.ones(M)))
    with pytest.raises(ValueError, match="no rho"):
        CategoricalThenPartition(Categorical(logits=torch.zeros(2, M))).rho_at(torch.zeros(2, dtype=torch.long))


TINY = ["--episodes", "2", "--n-envs", "1", "--episode-length", "8", "--ues", "4", "--uavs", "2", "--flight", "ideal"]


SLOW = pytest.mark.slow


@pytest.mark.parametrize("algo", ["bmappo", pytest.param("mappo", marks=SLOW), pytest.param("bmappo-cvx", marks=SLOW)])
def test_a_tiny_run_through_the_cli_and_its_evaluation(tmp_path, run_main, algo):
    out = tmp_path / "run"
    argv = [*TINY, "--algo", algo, "--out", out, "--no-progress", "--eval-episodes", "1"]
    result = run_main(train.main, *argv, "--set", "mappo.ue_actor=hybrid")
    assert result.returncode == 0, result.stderr
    assert json.loads((out / "config.json").read_text())["mappo"]["ue_actor"] == "hybrid"
    config, ue, _ = load_policy(out / "checkpoint.pt")
    assert isinstance(ue.actor, HybridUeActor)
    # DRL+CVX: the convex step sets rho, so the actor is the Categorical alone (M = 2 components).
    assert ue.actor.with_rho is (algo != "bmappo-cvx")
    actions, _ = ue.act(torch.zeros(1, 4, Layout.of(config.env.params).ue_obs_dim), deterministic=True)
    assert actions.shape == (1, 4, 2 + ue.actor.with_rho)
    for action in ("sample", "decision", "mean"):  # rl.policy_action; the last two play the actor's decision
        argv = ["--checkpoint", out / "checkpoint.pt", "--episodes", "1", "--json", "--no-progress"]
        result = run_main(evaluate.main, *argv, "--action", action)
        assert result.returncode == 0, result.stderr
        figures = json.loads(result.stdout)
        assert figures["algo"] == algo and np.isfinite(figures["ue_reward"])
