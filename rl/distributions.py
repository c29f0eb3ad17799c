"""Policy heads over the [0, 1]^n action boxes: Beta (b-MAPPO) and Gaussian (Pure-MAPPO).

Beta: per action dimension alpha, beta = softplus(.) + 1, so both exceed 1 and the density is unimodal
and vanishes at the box's edges; samples lie in (0, 1) and need no clipping. A stored action may still
round to exactly 0 or 1 in float32, where the Beta's log-density is -inf, so actions are clamped
``BETA_EDGE`` inside the support before log-probabilities are taken, at rollout and update time alike.

Gaussian: a state-dependent mean and a learned, state-independent log standard deviation. Its samples
are not bounded; the environment clips them into the box (and counts it), which is the boundary effect
the paper's Beta policy removes. Log-probabilities are of the unclipped sample.

Deterministic actions are the Beta mean alpha / (alpha + beta) and the Gaussian mean.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import ClassVar

import torch
from torch import nn
from torch.distributions import Beta, Distribution, Independent, Normal

#: How far inside (0, 1) stored Beta actions are clamped before their log-probability is taken.
BETA_EDGE = 1e-6


class PolicyDistribution(Enum):
    """The action distribution of an actor."""

    BETA = "beta"
    GAUSSIAN = "gaussian"


class BetaHead(nn.Module):
    """Linear layer -> (alpha, beta) = softplus + 1 per action dimension."""

    def __init__(self, hidden_dim: int, action_dim: int) -> None:
        super().__init__()
        self.linear = nn.Linear(hidden_dim, 2 * action_dim)
        self.action_dim = action_dim

    def forward(self, features: torch.Tensor) -> Distribution:
        raw = self.linear(features)
        alpha = nn.functional.softplus(raw[..., : self.action_dim]) + 1.0
        beta = nn.functional.softplus(raw[..., self.action_dim :]) + 1.0
        return Independent(Beta(alpha, beta), 1)

    @staticmethod
    def prepare(actions: torch.Tensor) -> torch.Tensor:
        """Actions as the log-probability sees them: clamped inside the support."""
        return actions.clamp(BETA_EDGE, 1.0 - BETA_EDGE)

    @staticmethod
    def mode(dist: Distribution) -> torch.Tensor:
        return dist.mean


class GaussianHead(nn.Module):
    """Linear layer -> mean; a learned log-std per action dimension (state-independent)."""

    def __init__(self, hidden_dim: int, action_dim: int, init_std: float) -> None:
        super().__init__()
        if not init_std > 0:
            raise ValueError(f"init_std = {init_std!r}: must be > 0")
        self.linear = nn.Linear(hidden_dim, action_dim)
        self.log_std = nn.Parameter(torch.full((action_dim,), math.log(init_std)))

    def forward(self, features: torch.Tensor) -> Distribution:
        mean = self.linear(features)
        return Independent(Normal(mean, self.log_std.exp().expand_as(mean)), 1)

    @staticmethod
    def prepare(actions: torch.Tensor) -> torch.Tensor:
        return actions

    @staticmethod
    def mode(dist: Distribution) -> torch.Tensor:
        return dist.mean


_NO_SHAPE = torch.Size()


class AssociationThenPartition(Distribution):
    """The UE action (M association scores, then rho_hat) with rho_hat drawn after the association.

    The scores are independent per UAV (Beta or Normal, as the head's distribution); the UAV they pick is
    their argmax, taken after clamping to [0, 1] exactly as the environment clips and picks (ties go to
    the lower index in both). rho_hat is then drawn from the distribution of THAT UAV's branch: rho_dist
    holds one per UAV (batch (..., M)) and the action's argmax selects it. So the partition can depend on
    the UAV the sampled scores chose (its distance, say), which independent action dimensions cannot.

    log_prob(a) = sum_m log p_m(a_m) + log q_{argmax a}(a_M): exact, since the argmax is a function of the
    stored scores. entropy() = sum_m H(p_m) + mean_m H(q_m): the scores' entropy is exact; the partition's
    is its average over the UAVs (the exact term would weigh them by the argmax's probabilities, which
    have no closed form), a regulariser like the other heads' entropy bonus.
    """

    arg_constraints: ClassVar[dict] = {}
    has_rsample = False

    def __init__(self, score_dist: Beta | Normal, rho_dist: Beta | Normal) -> None:
        if score_dist.batch_shape != rho_dist.batch_shape:
            raise ValueError(
                f"score and rho distributions must have one batch shape (..., M): "
                f"{tuple(score_dist.batch_shape)} != {tuple(rho_dist.batch_shape)}"
            )
        self.score_dist, self.rho_dist = score_dist, rho_dist
        m = score_dist.batch_shape[-1]
        super().__init__(score_dist.batch_shape[:-1], torch.Size((m + 1,)), validate_args=False)

    def chosen(self, scores: torch.Tensor) -> torch.Tensor:
        """The UAV index (...,) that scores (..., M) pick in the environment."""
        return scores.clamp(0.0, 1.0).argmax(dim=-1)

    def rho_at(self, index: torch.Tensor) -> Beta | Normal:
        """The partition's distribution of the UAV branch `index` (...,)."""
        d = self.rho_dist

        def pick(t: torch.Tensor) -> torch.Tensor:
            return t.gather(-1, index.unsqueeze(-1)).squeeze(-1)

        if isinstance(d, Beta):
            return Beta(pick(d.concentration1), pick(d.concentration0), validate_args=False)
        return Normal(pick(d.loc), pick(d.scale), validate_args=False)

    def sample(self, sample_shape: torch.Size = _NO_SHAPE) -> torch.Tensor:
        with torch.no_grad():
            scores = self.score_dist.sample(sample_shape)
            # A draw from every branch, then the chosen one's: independent of the scores, so distributed
            # as a draw from the chosen branch alone, without gathering parameters first.
            rho = self.rho_dist.sample(sample_shape).gather(-1, self.chosen(scores).unsqueeze(-1))
            return torch.cat((scores, rho), dim=-1)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        scores, rho = value[..., :-1], value[..., -1]
        return self.score_dist.log_prob(scores).sum(-1) + self.rho_at(self.chosen(scores)).log_prob(rho)

    def entropy(self) -> torch.Tensor:
        return self.score_dist.entropy().sum(-1) + self.rho_dist.entropy().mean(-1)

    @property
    def mean(self) -> torch.Tensor:
        """The deterministic action: the scores' means, then the mean rho of the UAV they pick."""
        scores = self.score_dist.mean
        return torch.cat((scores, self.rho_at(self.chosen(scores)).mean.unsqueeze(-1)), dim=-1)
