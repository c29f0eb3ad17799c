"""Actor and critic networks of one agent group, initialised as the MAPPO reference does.

Orthogonal initialisation: hidden layers with gain sqrt(2) (tanh layers keep it for comparability with
the reference), the policy's output layer with gain 0.01 (actions start near the box's centre: Beta
alpha = beta = softplus(0) + 1, Gaussian mean 0.5), the value output with gain 1. Biases start at 0
except the Gaussian mean's, which starts at 0.5, the centre of the [0, 1] box the environment clips to.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.distributions import Distribution

from rl.distributions import BetaHead, GaussianHead, PolicyDistribution


def mlp(in_dim: int, hidden: tuple[int, ...]) -> nn.Sequential:
    """Feature trunk: LayerNorm on the input, then Linear + tanh per hidden width."""
    layers: list[nn.Module] = [nn.LayerNorm(in_dim)]
    width = in_dim
    for h in hidden:
        linear = nn.Linear(width, h)
        nn.init.orthogonal_(linear.weight, gain=math.sqrt(2.0))
        nn.init.zeros_(linear.bias)
        layers += [linear, nn.Tanh()]
        width = h
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """obs (..., obs_dim) -> action distribution over [0, 1]^action_dim (one policy shared by a group)."""

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden: tuple[int, ...],
        distribution: PolicyDistribution,
        gaussian_init_std: float,
    ) -> None:
        super().__init__()
        self.trunk = mlp(obs_dim, hidden)
        self.distribution = distribution
        if distribution is PolicyDistribution.BETA:
            self.head: BetaHead | GaussianHead = BetaHead(hidden[-1], action_dim)
        else:
            self.head = GaussianHead(hidden[-1], action_dim, gaussian_init_std)
        nn.init.orthogonal_(self.head.linear.weight, gain=0.01)
        nn.init.zeros_(self.head.linear.bias)
        if distribution is PolicyDistribution.GAUSSIAN:
            nn.init.constant_(self.head.linear.bias, 0.5)

    def forward(self, obs: torch.Tensor) -> Distribution:
        return self.head(self.trunk(obs))

    def prepare(self, actions: torch.Tensor) -> torch.Tensor:
        return self.head.prepare(actions)

    def mode(self, dist: Distribution) -> torch.Tensor:
        return self.head.mode(dist)


class Critic(nn.Module):
    """Global state (..., state_dim) -> normalised value of every agent of the group (..., n_agents).

    The agent's id enters as the choice of output row: V(s, i) = w_i . h(s) + b_i, which is a one-hot id
    fed to the last linear layer. One forward pass per state serves all the group's agents, so the
    critic costs per slot what one agent's would, not K times that.
    """

    def __init__(self, state_dim: int, num_agents: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.trunk = mlp(state_dim, hidden)
        self.out = nn.Linear(hidden[-1], num_agents)
        nn.init.orthogonal_(self.out.weight, gain=1.0)
        nn.init.zeros_(self.out.bias)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.out(self.trunk(state))
