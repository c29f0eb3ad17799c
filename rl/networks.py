"""Actor and critic networks of one agent group, initialised as the MAPPO reference does.

Orthogonal initialisation: hidden layers with gain sqrt(2) (tanh layers keep it for comparability with
the reference), the policy's output layer with gain 0.01 (actions start near the box's centre: Beta
alpha = beta = softplus(0) + 1, Gaussian mean 0.5), the value output with gain 1. Biases start at 0
except the Gaussian mean's, which starts at 0.5, the centre of the [0, 1] box the environment clips to.
"""

from __future__ import annotations

import math
from enum import Enum

import torch
from torch import nn
from torch.distributions import Beta, Categorical, Distribution, Normal

from rl.distributions import (
    PLAIN_BETA,
    AssociationThenPartition,
    BetaHead,
    BetaShape,
    CategoricalThenPartition,
    GaussianHead,
    PolicyDistribution,
)

#: Region-normalised UE-to-UAV offsets are ~0.1-0.7; scaled so the per-UAV branch's tanh layers see O(1).
OFFSET_SCALE = 4.0


class UeActorKind(Enum):
    """The UE group's actor: the MLP of every group, the per-UAV autoregressive one, or the hybrid one (a
    Categorical association, then rho from the chosen UAV's branch); their docstrings."""

    MLP = "mlp"
    AUTOREGRESSIVE = "autoregressive"
    HYBRID = "hybrid"


def mlp(
    in_dim: int, hidden: tuple[int, ...], *, input_norm: bool = True, activation: type[nn.Module] = nn.Tanh
) -> nn.Sequential:
    """Feature trunk: LayerNorm on the input (unless input_norm is False), then Linear + activation (tanh
    unless another is given) per width."""
    layers: list[nn.Module] = [nn.LayerNorm(in_dim)] if input_norm else []
    width = in_dim
    for h in hidden:
        linear = nn.Linear(width, h)
        nn.init.orthogonal_(linear.weight, gain=math.sqrt(2.0))
        nn.init.zeros_(linear.bias)
        layers += [linear, activation()]
        width = h
    return nn.Sequential(*layers)


def uav_branch_inputs(obs: torch.Tensor, embedding: torch.Tensor, num_ues: int, num_uavs: int) -> torch.Tensor:
    """What each UAV's branch sees (..., M, 3 + width): the UE's offset to that UAV and its distance (both
    times OFFSET_SCALE), then the trunk's embedding (..., width) of the whole UE observation (mec.spaces:
    id K, UAV positions 2M, task 1 + Z, own position 2)."""
    k, m = num_ues, num_uavs
    uav_xy = obs[..., k : k + 2 * m].unflatten(-1, (m, 2))
    offset = (uav_xy - obs[..., None, -2:]) * OFFSET_SCALE
    shared = embedding.unsqueeze(-2).expand(*embedding.shape[:-1], m, embedding.shape[-1])
    return torch.cat((offset, offset.norm(dim=-1, keepdim=True), shared), dim=-1)


class Actor(nn.Module):
    """obs (..., obs_dim) -> action distribution over [0, 1]^action_dim (one policy shared by a group)."""

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden: tuple[int, ...],
        distribution: PolicyDistribution,
        gaussian_init_std: float,
        *,
        beta: BetaShape = PLAIN_BETA,
    ) -> None:
        """beta: how the Beta head's outputs become its concentrations (rl.distributions.BetaShape); unused by a
        Gaussian."""
        super().__init__()
        self.trunk = mlp(obs_dim, hidden)
        self.distribution = distribution
        if distribution is PolicyDistribution.BETA:
            self.head: BetaHead | GaussianHead = BetaHead(hidden[-1], action_dim, beta)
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
        """Every component's mean (the MAPPO reference's name): ``--action mean`` of rl.policy_action. The
        deterministic decision (most probable UAV, median rho, the heading's mode) is rl.decision's."""
        return self.head.mode(dist)


def _check_branch_actor(num_ues: int, num_uavs: int, obs_dim: int, gaussian_init_std: float, beta: BetaShape) -> None:
    """The per-UAV-branch actors' arguments: an observation that holds the layout the branches read."""
    if not isinstance(beta, BetaShape):
        raise ValueError(f"beta = {beta!r}: must be a BetaShape")
    if obs_dim < num_ues + 2 * num_uavs + 2:
        raise ValueError(f"obs_dim = {obs_dim} cannot hold K = {num_ues} ids, 2M = {2 * num_uavs} and 2")
    if not gaussian_init_std > 0:
        raise ValueError(f"gaussian_init_std = {gaussian_init_std!r}: must be > 0")


class AutoregressiveUeActor(nn.Module):
    """UE observation -> AssociationThenPartition: a branch per UAV, shared over the UAVs, scores it and
    holds the partition the UE would use with it.

    The observation is the UE's of mec.spaces (id K, UAV positions 2M, task 1 + Z, own position 2; the
    layout is read from num_ues and num_uavs). A trunk (the MLP of the other actors) embeds all of it;
    each UAV's branch sees that embedding with the UE's offset to the UAV and its distance (scaled by
    OFFSET_SCALE), so "the nearer UAV scores higher" is one function of two coordinates applied M times
    instead of M functions of 2M + 2 inputs. A linear map of the embedding adds a term per UAV index to the
    scores (the MLP actor's head), so a preference for a UAV by its index stays as easy as there (the UAV
    policy sees its id, so UAVs may act differently). Score m's distribution (Beta alpha, beta =
    softplus + 1, or a Normal with a learned log-std per action dimension) comes from branch m, and
    rho_hat's from the branch of the UAV the scores pick. Output layers start with gain 0.01 as in Actor
    (Beta means 0.5, Gaussian means 0.5), so at initialisation it acts as the MLP actor does.
    """

    def __init__(
        self,
        num_ues: int,
        num_uavs: int,
        obs_dim: int,
        hidden: tuple[int, ...],
        distribution: PolicyDistribution,
        gaussian_init_std: float,
        *,
        beta: BetaShape = PLAIN_BETA,
    ) -> None:
        super().__init__()
        _check_branch_actor(num_ues, num_uavs, obs_dim, gaussian_init_std, beta)
        self.num_ues, self.num_uavs, self.distribution = num_ues, num_uavs, distribution
        self.beta = beta
        self.trunk = mlp(obs_dim, hidden)
        # Offset (2) and distance (1) beside the embedding; no LayerNorm: the distance's scale is the point.
        self.branch = mlp(hidden[-1] + 3, hidden, input_norm=False)
        width = hidden[-1]
        per_dim = 2 if distribution is PolicyDistribution.BETA else 1
        self.score_out = nn.Linear(width, per_dim)
        self.rho_out = nn.Linear(width, per_dim)
        self.score_by_index = nn.Linear(hidden[-1], num_uavs * per_dim)
        for out in (self.score_out, self.rho_out, self.score_by_index):
            nn.init.orthogonal_(out.weight, gain=0.01)
            nn.init.zeros_(out.bias)
        if distribution is PolicyDistribution.GAUSSIAN:  # means start at the box's centre
            nn.init.constant_(self.score_out.bias, 0.5)
            nn.init.constant_(self.rho_out.bias, 0.5)
            self.log_std = nn.Parameter(torch.full((num_uavs + 1,), math.log(gaussian_init_std)))

    def forward(self, obs: torch.Tensor) -> Distribution:
        m = self.num_uavs
        embedding = self.trunk(obs)
        features = self.branch(uav_branch_inputs(obs, embedding, self.num_ues, m))
        score = self.score_out(features) + self.score_by_index(embedding).unflatten(-1, (m, -1))
        rho = self.rho_out(features)  # (..., M, 1 or 2)
        if self.distribution is PolicyDistribution.BETA:
            return AssociationThenPartition(
                self.beta.distribution(score[..., 0], score[..., 1], validate_args=False),
                self.beta.distribution(rho[..., 0], rho[..., 1], validate_args=False),
            )
        std = self.log_std.exp()
        score_mean, rho_mean = score[..., 0], rho[..., 0]
        return AssociationThenPartition(
            Normal(score_mean, std[:m].expand_as(score_mean), validate_args=False),
            Normal(rho_mean, std[m].expand_as(rho_mean), validate_args=False),
        )

    def prepare(self, actions: torch.Tensor) -> torch.Tensor:
        if self.distribution is PolicyDistribution.BETA:
            return BetaHead.prepare(actions)
        return GaussianHead.prepare(actions)

    def mode(self, dist: Distribution) -> torch.Tensor:
        """The scores' means, then the mean rho of the UAV they pick: ``--action mean`` (rl.policy_action); the
        deterministic decision is rl.decision's."""
        return dist.mean


class HybridUeActor(nn.Module):
    """UE observation -> CategoricalThenPartition: the UAV drawn from a Categorical over the M UAVs, then
    rho_hat's x from a Beta (b-MAPPO) or a Normal (Pure-MAPPO) of the chosen UAV's branch.

    The standard PPO treatment of a discrete choice beside a continuous one: the association is a
    Categorical with exact log-probabilities and entropy, not the argmax of M continuous scores. The branches
    are the autoregressive actor's (uav_branch_inputs: one network shared over the UAVs, each UAV's branch
    seeing the trunk's embedding with the UE's offset to that UAV and its distance). Branch m gives the
    association's logit m, plus a term per UAV index, a linear map of the embedding (as
    AutoregressiveUeActor's scores: a preference by index stays easy), and the distribution of x given m
    (Beta alpha, beta = softplus + 1, or a Normal with one learned, state-independent log-std). The action is
    the UE box of every UE actor (CategoricalThenPartition). with_rho False (the convex partition, which
    sets rho itself) leaves the association alone. Output layers start with gain 0.01 and zero bias (the
    Gaussian mean's bias 0.5): a uniform association and x centred in the box, as the MLP actor starts.
    """

    def __init__(
        self,
        num_ues: int,
        num_uavs: int,
        obs_dim: int,
        hidden: tuple[int, ...],
        distribution: PolicyDistribution,
        gaussian_init_std: float,
        *,
        with_rho: bool = True,
        beta: BetaShape = PLAIN_BETA,
    ) -> None:
        super().__init__()
        _check_branch_actor(num_ues, num_uavs, obs_dim, gaussian_init_std, beta)
        self.num_ues, self.num_uavs, self.distribution, self.with_rho = num_ues, num_uavs, distribution, with_rho
        self.beta = beta
        self.trunk = mlp(obs_dim, hidden)
        # Offset (2) and distance (1) beside the embedding; no LayerNorm: the distance's scale is the point.
        self.branch = mlp(hidden[-1] + 3, hidden, input_norm=False)
        self.logit_out = nn.Linear(hidden[-1], 1)
        self.logit_by_index = nn.Linear(hidden[-1], num_uavs)
        outputs = [self.logit_out, self.logit_by_index]
        if with_rho:
            self.rho_out = nn.Linear(hidden[-1], 2 if distribution is PolicyDistribution.BETA else 1)
            outputs.append(self.rho_out)
        for out in outputs:
            nn.init.orthogonal_(out.weight, gain=0.01)
            nn.init.zeros_(out.bias)
        if with_rho and distribution is PolicyDistribution.GAUSSIAN:
            nn.init.constant_(self.rho_out.bias, 0.5)
            self.log_std = nn.Parameter(torch.full((1,), math.log(gaussian_init_std)))

    def forward(self, obs: torch.Tensor) -> CategoricalThenPartition:
        embedding = self.trunk(obs)
        return self.head(embedding, uav_branch_inputs(obs, embedding, self.num_ues, self.num_uavs))

    def head(self, embedding: torch.Tensor, branch_inputs: torch.Tensor) -> CategoricalThenPartition:
        """The distribution from the trunk's embedding (..., width) and the branches' inputs (..., M, 3 + width)."""
        features = self.branch(branch_inputs)  # (..., M, width)
        logits = self.logit_out(features).squeeze(-1) + self.logit_by_index(embedding)
        association = Categorical(logits=logits, validate_args=False)
        if not self.with_rho:
            return CategoricalThenPartition(association)
        rho = self.rho_out(features)  # (..., M, 2 or 1)
        if self.distribution is PolicyDistribution.BETA:
            x_dist: Beta | Normal = self.beta.distribution(rho[..., 0], rho[..., 1], validate_args=False)
        else:
            x_dist = Normal(rho[..., 0], self.log_std.exp().expand_as(rho[..., 0]), validate_args=False)
        return CategoricalThenPartition(association, x_dist)

    def prepare(self, actions: torch.Tensor) -> torch.Tensor:
        if self.distribution is PolicyDistribution.BETA:
            return BetaHead.prepare(actions)
        return GaussianHead.prepare(actions)

    def mode(self, dist: CategoricalThenPartition) -> torch.Tensor:
        return dist.deterministic()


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
