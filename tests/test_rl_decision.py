"""rl.decision and rl.policy_action: the deterministic decision against scipy, Monte Carlo counts and hand-worked
cases; the controller's three actions, its own seeded sampling stream, and MADDPG's groups."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from scipy import special
from torch.distributions import Beta, Independent, Normal

from mec.action_codec import ActionCodec
from mec.params import SystemParams
from rl.decision import most_probable, uav_decision, ue_decision
from rl.distributions import AssociationThenPartition, argmax_probabilities, mode
from rl.maddpg import MaddpgConfig, MaddpgGroup
from rl.mappo import MappoConfig, MappoGroup
from rl.policy_action import DEFAULT_ACTION, PolicyAction
from rl.rollout import PolicyController

EPS = SystemParams().agent.rho_hat_margin  # rho_hat = -eps + (1 + eps) x: local below x = eps / (1 + eps)


def _mc_counts(draws: np.ndarray) -> np.ndarray:
    """How often each score is the environment's pick (clip, then the first largest) in draws (N, M)."""
    picks = np.argmax(np.clip(draws, 0.0, 1.0), axis=1)
    return np.bincount(picks, minlength=draws.shape[1]) / draws.shape[0]


def test_the_rho_decision_is_the_beta_median_and_decodes_to_the_median_rho():
    # Beta(1.1, 5): its mean 0.180 is above the local threshold 1/6, its median (0.145) below it: most of the
    # mass computes locally, which the mean action hides (every such UE would transmit a sliver).
    alpha = torch.tensor([[2.0, 2.0, 1.1], [2.0, 2.0, 3.0]], dtype=torch.float64)
    beta = torch.tensor([[2.0, 2.0, 5.0], [2.0, 2.0, 1.0]], dtype=torch.float64)
    dist = Independent(Beta(alpha, beta), 1)
    actions = ue_decision(dist, num_uavs=2)
    x = actions[:, 2].double().numpy()
    np.testing.assert_allclose(x, special.betaincinv(alpha[:, 2].numpy(), beta[:, 2].numpy(), 0.5), rtol=1e-6)
    assert x[1] == pytest.approx(2.0 ** (-1.0 / 3.0), rel=1e-6)  # Beta(3, 1): F(x) = x^3
    threshold = EPS / (1.0 + EPS)
    assert float(dist.mean[0, 2]) > threshold > x[0]
    assert special.betainc(1.1, 5.0, threshold) > 0.5  # most of the mass is local indeed
    p = SystemParams()
    codec = ActionCodec.of(dataclasses.replace(p, scenario=dataclasses.replace(p.scenario, num_ues=2, num_uavs=2)))
    assert codec.decode_ue(actions[None].double().numpy()).rho[0, 0] == 0.0
    assert codec.decode_ue(dist.mean[None].numpy()).rho[0, 0] > 0.0


def test_the_association_is_the_most_probable_pick_not_the_argmax_of_the_means():
    # A broad, right-skewed score has the larger mean (0.286 against 0.27) but beats the tight one less often:
    # its median (0.25) lies below the tight one's value.
    scores = Beta(torch.tensor([1.2, 270.0]), torch.tensor([3.0, 730.0]))
    p = argmax_probabilities(scores)
    counts = _mc_counts(scores.sample((400_000,)).double().numpy())
    np.testing.assert_allclose(p.numpy(), counts, atol=4 * math.sqrt(0.25 / 400_000))
    assert int(scores.mean.argmax()) == 0 and int(most_probable(scores)) == 1
    assert float(p[1]) > 0.52
    dist = Independent(Beta(torch.tensor([[1.2, 270.0, 2.0]]), torch.tensor([[3.0, 730.0, 2.0]])), 1)
    np.testing.assert_array_equal(ue_decision(dist, num_uavs=2)[0, :2].numpy(), [0.0, 1.0])


def test_scores_with_concentrations_below_one_against_monte_carlo():
    # J- and U-shaped Betas (BetaShape.min_concentration < 1): the density is singular at an edge, where the
    # midpoint rule alone would miss most of the edge cell's mass.
    scores = Beta(
        torch.tensor([[0.2, 1.5, 0.6], [0.5, 0.5, 3.0]], dtype=torch.float64),
        torch.tensor([[0.7, 0.3, 2.0], [0.5, 0.2, 3.0]], dtype=torch.float64),
    )
    p = argmax_probabilities(scores)
    for row in range(2):
        counts = _mc_counts(scores.sample((400_000,))[:, row].numpy())
        np.testing.assert_allclose(p[row].numpy(), counts, atol=4 * math.sqrt(0.25 / 400_000) + 1e-3)
    np.testing.assert_allclose(p.sum(-1).numpy(), 1.0, atol=1e-9)


def test_clipped_gaussian_scores_tie_at_one_and_the_lower_index_wins():
    # Both means are above 1, so both draws clip to 1 most of the time and the environment's argmax takes the
    # first: UAV 0 wins though UAV 1's mean is higher. The atoms of the clip decide it.
    loc = torch.tensor([[1.2, 1.3, 0.4], [-0.5, -0.3, -1.0]])
    scores = Normal(loc, torch.tensor([[0.1, 0.1, 0.3], [0.3, 0.4, 0.05]]))
    p = argmax_probabilities(scores)
    for row in range(2):
        counts = _mc_counts(scores.sample((400_000,))[:, row].double().numpy())
        np.testing.assert_allclose(p[row].numpy(), counts, atol=4 * math.sqrt(0.25 / 400_000))
    assert int(scores.mean[0].argmax()) == 1 and int(most_probable(scores)[0]) == 0
    np.testing.assert_allclose(p.sum(-1).numpy(), 1.0, atol=1e-9)


def test_argmax_probabilities_sum_to_one_and_are_equal_for_identical_scores():
    scores = Beta(torch.full((3, 5), 2.5), torch.full((3, 5), 4.0))
    np.testing.assert_allclose(argmax_probabilities(scores).numpy(), 0.2, atol=1e-6)  # the midpoint rule's error
    rng = torch.Generator().manual_seed(0)
    a, b = 1 + 20 * torch.rand(64, 4, generator=rng), 1 + 20 * torch.rand(64, 4, generator=rng)
    np.testing.assert_allclose(argmax_probabilities(Beta(a, b)).sum(-1).numpy(), 1.0, atol=1e-5)


def test_the_heading_is_the_mode_of_its_density_on_the_circle():
    # Beta(1.2, 1.1): nearly flat, its mean 0.52 and median 0.52 point (almost) due west whatever its shape;
    # its density peaks at x = 0.2 / 0.3 = 2/3 (240 degrees). The ends x = 0 and 1 (east) carry no density.
    alpha = torch.tensor([[[2.0, 1.2, 3.0, 2.0, 5.0]]], dtype=torch.float64)
    beta = torch.tensor([[[3.0, 1.1, 1.5, 2.0, 1.0]]], dtype=torch.float64)
    dist = Independent(Beta(alpha, beta), 1)
    actions = uav_decision(dist)[0, 0].double()
    assert float(actions[1]) == pytest.approx(2.0 / 3.0, rel=1e-6)
    assert float(dist.mean[0, 0, 1]) == pytest.approx(1.2 / 2.3) and abs(float(dist.mean[0, 0, 1]) - 0.5) < 0.03
    grid = torch.linspace(1e-6, 1 - 1e-6, 200_001, dtype=torch.float64)  # the density's peak found by brute force
    assert float(grid[Beta(alpha[0, 0, 1], beta[0, 0, 1]).log_prob(grid).argmax()]) == pytest.approx(2 / 3, abs=1e-4)
    others = [0, 2, 3, 4]  # magnitude, CPU share, split weights: their medians
    want = special.betaincinv(alpha[0, 0, others].numpy(), beta[0, 0, others].numpy(), 0.5)
    np.testing.assert_allclose(actions[others].numpy(), want, rtol=1e-6)
    assert float(actions[4]) == pytest.approx(2.0 ** (-1 / 5), rel=1e-6)  # Beta(5, 1)


def test_mode_by_hand_and_its_edge_cases():
    got = mode(Beta(torch.tensor([3.0, 1.0, 4.0, 1.0]), torch.tensor([2.0, 3.0, 1.0, 1.0])))
    np.testing.assert_allclose(got.numpy(), [2 / 3, 0.0, 1.0, 0.5])  # the flat Beta(1, 1): its middle
    assert float(mode(Normal(torch.tensor(0.3), torch.tensor(2.0)))) == pytest.approx(0.3)
    # Below 1 the density rises without bound at that edge (brute force: the largest density on a fine grid).
    a, b = torch.tensor([0.5, 2.0, 0.3, 0.6, 0.4]), torch.tensor([2.0, 0.7, 0.6, 0.3, 0.4])
    np.testing.assert_allclose(mode(Beta(a, b)).numpy(), [0.0, 1.0, 0.0, 1.0, 0.0])
    grid = torch.linspace(1e-9, 1 - 1e-9, 10_001, dtype=torch.float64)
    for i in range(3):
        peak = grid[Beta(a[i].double(), b[i].double()).log_prob(grid).argmax()]
        assert float(peak) == pytest.approx(float(mode(Beta(a[i], b[i]))), abs=1e-6)
    with pytest.raises(ValueError, match="alpha, beta > 0"):
        mode(Beta(torch.tensor([-1.0]), torch.tensor([2.0]), validate_args=False))


def test_gaussian_decisions_are_its_means_and_the_clip_decides_the_association():
    loc = torch.tensor([[1.2, 1.3, -0.1]])
    dist = Independent(Normal(loc, torch.full_like(loc, 0.1)), 1)
    actions = ue_decision(dist, num_uavs=2)
    np.testing.assert_array_equal(actions[0, :2].numpy(), [1.0, 0.0])
    assert float(actions[0, 2]) == pytest.approx(-0.1)  # the environment clips it: rho = 0
    uav = Independent(Normal(torch.tensor([[0.4, 0.7, 1.3]]), torch.full((1, 3), 0.2)), 1)
    np.testing.assert_allclose(uav_decision(uav).numpy(), [[0.4, 0.7, 1.3]], rtol=1e-6)


def test_the_autoregressive_decision_takes_the_chosen_uavs_branch_median():
    scores = Beta(torch.tensor([[1.2, 270.0]]), torch.tensor([[3.0, 730.0]]))
    rho = Beta(torch.tensor([[2.0, 3.0]]), torch.tensor([[2.0, 1.0]]))
    actions = ue_decision(AssociationThenPartition(scores, rho), num_uavs=2)
    np.testing.assert_allclose(actions.numpy(), [[0.0, 1.0, 2.0 ** (-1 / 3)]], rtol=1e-6)


def test_bad_distributions_are_refused():
    with pytest.raises(ValueError, match="not M = 3 scores"):
        ue_decision(Independent(Beta(torch.ones(1, 6) * 2, torch.ones(1, 6) * 2), 1), num_uavs=3)
    with pytest.raises(ValueError, match="independent Beta or Normal"):
        uav_decision(Beta(torch.ones(2) * 2, torch.ones(2) * 2))
    with pytest.raises(ValueError, match="cells"):
        argmax_probabilities(Beta(torch.ones(2) * 2, torch.ones(2) * 2), cells=1)


# -- the controller --------------------------------------------------------------------------------------------
class _View:
    """What PolicyController reads of a SlotView: the parameters (M for the UE decision)."""

    def __init__(self, params: SystemParams) -> None:
        self.params = params


def _groups(seed: int = 0) -> tuple[MappoGroup, MappoGroup, SystemParams]:
    from rl.distributions import PolicyDistribution

    params = SystemParams()
    torch.manual_seed(seed)
    ue = MappoGroup(12, params.num_uavs + 1, 8, 3, (16,), PolicyDistribution.BETA, MappoConfig())
    uav = MappoGroup(10, 3 + params.num_ues, 8, 2, (16,), PolicyDistribution.BETA, MappoConfig())
    return ue, uav, params


def test_sampling_from_the_controllers_stream_is_reproducible_and_leaves_torchs_rng_alone():
    ue, uav, params = _groups()
    view = _View(params)
    obs = np.random.default_rng(0).normal(size=(2, 3, 12)).astype(np.float32)
    controller = PolicyController(ue, uav, PolicyAction.SAMPLE, seed=123)
    before = torch.get_rng_state()
    first = [controller.ue_actions(obs, view) for _ in range(2)]
    assert torch.equal(torch.get_rng_state(), before)
    assert not np.array_equal(first[0], first[1])  # the stream goes on within an episode
    controller.reset(view)
    again = [controller.ue_actions(obs, view) for _ in range(2)]
    np.testing.assert_array_equal(np.stack(first), np.stack(again))  # and restarts with it
    # The same numbers as seeding torch's global RNG with the seed (what rl.experiments did before): its rows keep
    # their values.
    torch.manual_seed(123)
    old = [ue.act(torch.from_numpy(obs))[0].numpy() for _ in range(2)]
    np.testing.assert_array_equal(np.stack(first), np.stack(old))


def test_mean_and_decision_actions_are_deterministic_and_differ():
    ue, uav, params = _groups(1)
    view = _View(params)
    obs = np.random.default_rng(1).normal(size=(2, 2, 10)).astype(np.float32)
    mean = PolicyController(ue, uav, PolicyAction.MEAN).uav_actions(obs, view)
    np.testing.assert_array_equal(mean, uav.act(torch.from_numpy(obs), deterministic=True)[0].numpy())
    decision = PolicyController(ue, uav, PolicyAction.DECISION).uav_actions(obs, view)
    with torch.no_grad():
        np.testing.assert_array_equal(decision, uav_decision(uav.actor(torch.from_numpy(obs))).numpy())
    assert not np.allclose(decision, mean)
    assert DEFAULT_ACTION is PolicyAction.SAMPLE


def test_maddpg_groups_act_with_their_actor_or_its_noise():
    config = MaddpgConfig()
    torch.manual_seed(0)
    group = MaddpgGroup(6, 4, 5, 3, (8,), config)
    obs = np.random.default_rng(2).normal(size=(2, 3, 6)).astype(np.float32)
    view = _View(SystemParams())
    own = group.act(torch.from_numpy(obs), deterministic=True)[0].numpy()
    for action in (PolicyAction.DECISION, PolicyAction.MEAN):
        np.testing.assert_array_equal(PolicyController(group, group, action).uav_actions(obs, view), own)
    noisy = PolicyController(group, group, PolicyAction.SAMPLE, seed=5).uav_actions(obs, view)
    assert noisy.shape == own.shape and not np.allclose(noisy, own) and ((noisy >= 0) & (noisy <= 1)).all()


def test_bad_controller_arguments_are_refused():
    ue, uav, _ = _groups()
    with pytest.raises(ValueError, match="PolicyAction"):
        PolicyController(ue, uav, "sample")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="seed"):
        PolicyController(ue, uav, PolicyAction.SAMPLE, seed=-1)
