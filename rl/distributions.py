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
