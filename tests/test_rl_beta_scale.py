"""How the Beta heads' outputs become concentrations (rl.distributions.BetaShape; MappoConfig.beta_raw_scale and
beta_min_concentration): the concentrations by hand, the same initial policy at every scale, one Adam step moving
the Beta's mean about s times as far, a floor below 1 letting the policy put its mass at an edge, the options
reaching every actor the trainer builds, and bad values refused by name."""

from __future__ import annotations

import math

import pytest
import torch

from mec.spaces import Layout
from rl.config import TrainConfig
from rl.distributions import BETA_EDGE, PLAIN_BETA, BetaHead, BetaShape, PolicyDistribution
from rl.mappo import MappoConfig
from rl.networks import Actor, HybridUeActor, UeActorKind
from rl.trainer import build_groups


def softplus(x: float) -> float:
    return math.log1p(math.exp(x))


def test_the_concentrations_by_hand() -> None:
    dist = BetaShape(3.0, 0.25).distribution(torch.tensor([0.4, -1.0]), torch.tensor([-0.2, 0.0]))
    expected_a = [softplus(1.2) + 0.25, softplus(-3.0) + 0.25]
    expected_b = [softplus(-0.6) + 0.25, softplus(0.0) + 0.25]
    assert dist.concentration1.tolist() == pytest.approx(expected_a, rel=1e-6)
    assert dist.concentration0.tolist() == pytest.approx(expected_b, rel=1e-6)
    plain = PLAIN_BETA.distribution(torch.tensor([0.4]), torch.tensor([-0.2]))
    assert (plain.concentration1.item(), plain.concentration0.item()) == pytest.approx(
        (softplus(0.4) + 1, softplus(-0.2) + 1)
    )


def beta_actor(scale: float, floor: float = 1.0) -> Actor:
    torch.manual_seed(0)
    return Actor(6, 3, (16, 16), PolicyDistribution.BETA, 0.3, beta=BetaShape(scale, floor))


def test_every_scale_starts_from_nearly_the_same_policy() -> None:
    obs = torch.randn(256, 6)
    means = [beta_actor(s)(obs).mean for s in (1.0, 5.0)]
    centre = torch.full_like(means[0], 0.5)
    assert torch.allclose(means[0], centre, atol=0.01) and torch.allclose(means[1], centre, atol=0.05)


def test_one_adam_step_moves_the_mean_about_scale_times_as_far() -> None:
    # Adam's first step is lr times the gradient's sign for every parameter, whatever the gradient's size; the
    # same parameter change then moves the raw output s times as far.
    obs = torch.randn(64, 6)
    moved = {}
    for scale in (1.0, 5.0):
        actor = beta_actor(scale)
        optimiser = torch.optim.Adam(actor.parameters(), lr=1e-4, eps=1e-5)
        before = actor(obs).mean.detach()
        (-actor(obs).mean[:, 0].mean()).backward()  # push the first component's mean up
        optimiser.step()
        moved[scale] = (actor(obs).mean.detach() - before)[:, 0].mean().item()
    assert moved[1.0] > 0
    assert 4.0 < moved[5.0] / moved[1.0] < 6.0


def test_a_floor_below_one_lets_the_policy_put_its_mass_at_an_edge() -> None:
    # The plain Beta cannot put more than P(X < 0.05) = 1 - 0.95^b of its mass below 0.05 with alpha >= 1, and
    # its log-density at the clamped edge is -inf in the limit; with the floor at 0.1 a head whose raw outputs
    # are (-10, 10) puts over half its draws there (Beta(0.1, 11)) and their log-probabilities are finite.
    raw_a, raw_b = torch.tensor(-10.0), torch.tensor(10.0)
    plain, floored = (shape.distribution(raw_a, raw_b) for shape in (PLAIN_BETA, BetaShape(1.0, 0.1)))
    torch.manual_seed(0)
    draws = floored.sample((20_000,))
    assert float((draws < 0.05).double().mean()) > 0.5
    assert float((plain.sample((20_000,)) < 0.05).double().mean()) < 0.45
    assert torch.isfinite(floored.log_prob(BetaHead.prepare(draws))).all()
    assert float(draws.min()) >= 0.0 and float(BetaHead.prepare(draws).min()) == pytest.approx(BETA_EDGE)


def test_the_trainer_gives_the_shape_to_every_beta_actor() -> None:
    layout = Layout.of(TrainConfig().env.params)
    want = BetaShape(3.0, 0.2)
    for kind in UeActorKind:
        config = TrainConfig(mappo=MappoConfig(ue_actor=kind, beta_raw_scale=3.0, beta_min_concentration=0.2))
        ue, uav = build_groups(config, layout)
        assert isinstance(uav.actor.head, BetaHead) and uav.actor.head.shape == want
        assert (ue.actor.head.shape if isinstance(ue.actor, Actor) else ue.actor.beta) == want, kind


def test_the_hybrid_actor_draws_rho_from_the_scaled_beta() -> None:
    torch.manual_seed(0)
    k, m = 4, 2
    obs = torch.rand(8, k + 2 * m + 2 + 2)
    actors = {}
    for scale in (1.0, 2.0):
        torch.manual_seed(0)
        actors[scale] = HybridUeActor(
            k, m, obs.shape[-1], (16,), PolicyDistribution.BETA, 0.3, beta=BetaShape(scale, 1.0)
        )
    with torch.no_grad():
        for actor in actors.values():
            actor.rho_out.bias.copy_(torch.tensor([0.5, -0.5]))
    a1 = actors[1.0](obs).rho_dist.concentration1
    a2 = actors[2.0](obs).rho_dist.concentration1
    raw = torch.log(torch.expm1(a1 - 1.0))  # softplus^-1
    assert torch.allclose(a2, torch.nn.functional.softplus(2.0 * raw) + 1.0, atol=1e-5)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan, True])
@pytest.mark.parametrize("name", ["raw_scale", "min_concentration"])
def test_bad_values_are_refused_by_name(bad: float, name: str) -> None:
    with pytest.raises(ValueError, match=f"beta_{name}"):
        MappoConfig(**{f"beta_{name}": bad})
    with pytest.raises(ValueError, match=f"BetaShape.{name}"):
        BetaShape(**{"raw_scale": 1.0, "min_concentration": 1.0, name: bad})
    with pytest.raises(ValueError, match="BetaShape"):
        BetaHead(4, 2, shape=1.0)
