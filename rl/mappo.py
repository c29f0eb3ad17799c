"""MAPPO for one agent group: a shared actor, a centralised critic on the global state and agent id, PPO.

As the MAPPO reference implementation (Yu et al. 2022, on-policy/) does it: PPO clipping of the
probability ratio, an entropy bonus, value normalisation (ValueNorm; advantages come from de-normalised
values), clipping of the value change, Huber value loss, advantage normalisation per batch, gradient-norm
clipping, separate Adam optimisers for actor and critic. The paper's two groups (UEs, UAVs) are two
instances of ``MappoGroup``; b-MAPPO and Pure-MAPPO differ only in the actor's distribution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import torch
from torch import nn

from rl.distributions import BetaShape, PolicyDistribution
from rl.networks import Actor, Critic, UeActorKind
from rl.normalization import ValueNorm
from uavflight.checks import require_enum, require_in_range, require_int_at_least, require_positive


class CriticState(Enum):
    """What the centralised critics see of the global state: all of it (the paper's), or only what persists
    from slot to slot (mec.spaces.Layout.persistent_state_columns: positions, velocities, the slot index).
    The slot's tasks and the UEs' decisions are 240 of the default 301 columns, drawn anew every slot and
    moving only that slot's reward, and a critic fitted on them jumps by several reward units from one slot
    to the next where the return moves by one (docs/results.md "The advantages' noise")."""

    FULL = "full"
    PERSISTENT = "persistent"


class AdvantageKind(Enum):
    """The advantage an action part is credited with: GAE on the critic (the MAPPO reference's), or the
    slot's own reward less the batch's mean reward of the same agent (no critic in it). The second is
    unbiased for a decision that moves only its own slot's reward (a UE's association and rho; a UAV's CPU
    share and split, which change no later state) and free of the critic's noise."""

    GAE = "gae"
    IMMEDIATE = "immediate"


class LrSchedule(Enum):
    """The learning rate over a run: the paper's constant one, or the MAPPO reference's linear decay
    (``use_linear_lr_decay``: iteration i of n updates at learning_rate * (1 - i / n)). The decay is for the
    drift of a run's last third: without it b-MAPPO's UE reward peaks near episode 130 and falls back
    (docs/results.md, "The learning rate"). n is the run's configured iterations, so a run extended with
    ``--resume --episodes N`` goes on at the rate the schedule over N gives its next iteration."""

    CONSTANT = "constant"
    LINEAR = "linear"


def learning_rate_at(config: MappoConfig, iteration: int, iterations: int) -> float:
    """The learning rate of the update of iteration (0-based) of a run of iterations (LrSchedule)."""
    if not 0 <= iteration < iterations:
        raise ValueError(f"iteration = {iteration}: must lie in [0, {iterations})")
    if config.lr_schedule is LrSchedule.CONSTANT:
        return config.learning_rate
    return config.learning_rate * (1.0 - iteration / iterations)


@dataclass(frozen=True)
class MappoConfig:
    """PPO hyper-parameters (paper Sec. V where it gives them, else the MAPPO reference's defaults)."""

    learning_rate: float = 5e-4  # paper Sec. V
    gamma: float = 0.98  # paper Sec. V
    gae_lambda: float = 0.95  # MAPPO reference
    # The UE group's own GAE lambda; None: gae_lambda. A UE's decision moves only its own slot's reward, so
    # every later TD error in its advantage is noise to it; a small lambda leaves them out (docs/results.md,
    # "What did not work": the immediate advantages below replaced it).
    ue_gae_lambda: float | None = None
    clip_ratio: float = 0.2  # MAPPO reference
    value_clip: float = 0.2  # MAPPO reference (on normalised values)
    entropy_coef: float = 0.01  # MAPPO reference
    value_coef: float = 1.0  # MAPPO reference
    huber_delta: float = 10.0  # MAPPO reference
    max_grad_norm: float = 10.0  # MAPPO reference
    epochs: int = 5
    minibatches: int = 2
    ue_hidden: tuple[int, ...] = (64, 64)
    uav_hidden: tuple[int, ...] = (128, 128)
    critic_hidden: tuple[int, ...] = (128, 128)
    gaussian_init_std: float = 0.3
    reward_clip: float = 5.0  # paper Sec. V: rewards forced into [-5, 5]
    # The defaults below are the configuration that trained best over 3 seeds of 300 RUCKIG episodes
    # (docs/results.md, "The learners against the baselines"); the paper's form is one --set each away:
    # mappo.ue_actor=mlp mappo.ue_advantage=gae mappo.uav_cpu_advantage=gae mappo.beta_min_concentration=1
    # mappo.lr_schedule=constant.
    # The UE actor: the hybrid one (a Categorical association, then rho from the chosen UAV's branch:
    # rl.networks.HybridUeActor), the MLP (the paper's form: independent dimensions, argmax over M scores) or
    # the per-UAV branches with rho drawn after the association (rl.networks.AutoregressiveUeActor).
    ue_actor: UeActorKind = UeActorKind.HYBRID
    # What the critics see (CriticState), the UE group's advantage and that of the UAV's CPU components (the
    # share and the split; the acceleration keeps GAE, with a probability ratio and clipping of its own).
    critic_state: CriticState = CriticState.FULL
    ue_advantage: AdvantageKind = AdvantageKind.IMMEDIATE
    uav_cpu_advantage: AdvantageKind = AdvantageKind.IMMEDIATE
    # How the Beta heads' outputs become concentrations (rl.distributions.BetaShape): alpha, beta =
    # softplus(beta_raw_scale * raw) + beta_min_concentration; 1 and 1 are the plain softplus + 1 of the paper's
    # form, below 1 the policy can put its mass at an edge of the box. Unused by Pure-MAPPO.
    beta_raw_scale: float = 1.0
    beta_min_concentration: float = 0.1
    lr_schedule: LrSchedule = LrSchedule.LINEAR

    @property
    def beta_shape(self) -> BetaShape:
        """The Beta heads' BetaShape."""
        return BetaShape(self.beta_raw_scale, self.beta_min_concentration)

    @property
    def ue_lambda(self) -> float:
        """The GAE lambda of the UE group."""
        return self.gae_lambda if self.ue_gae_lambda is None else self.ue_gae_lambda

    def __post_init__(self) -> None:
        require_positive(
            self,
            (
                "learning_rate",
                "clip_ratio",
                "value_clip",
                "huber_delta",
                "max_grad_norm",
                "gaussian_init_std",
                "reward_clip",
                "beta_raw_scale",
                "beta_min_concentration",
            ),
        )
        for name in ("beta_raw_scale", "beta_min_concentration"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"MappoConfig.{name} = {getattr(self, name)!r}: must be finite")
        require_enum(self, "ue_actor", UeActorKind)
        require_enum(self, "critic_state", CriticState)
        require_enum(self, "ue_advantage", AdvantageKind)
        require_enum(self, "uav_cpu_advantage", AdvantageKind)
        require_enum(self, "lr_schedule", LrSchedule)
        require_in_range(self, "gamma", 0.0, 1.0)
        require_in_range(self, "gae_lambda", 0.0, 1.0)
        if self.ue_gae_lambda is not None:
            require_in_range(self, "ue_gae_lambda", 0.0, 1.0)
        require_in_range(self, "entropy_coef", 0.0, 1.0)
        require_in_range(self, "value_coef", 0.0, 100.0)
        require_int_at_least(self, "epochs", 1)
        require_int_at_least(self, "minibatches", 1)
        for name in ("ue_hidden", "uav_hidden", "critic_hidden"):
            widths = getattr(self, name)
            if not widths or any(isinstance(w, bool) or not isinstance(w, int) or w < 1 for w in widths):
                raise ValueError(f"MappoConfig.{name} = {widths!r}: must be a non-empty tuple of widths >= 1")


@dataclass
class GroupBatch:
    """One group's rollout for the update: the actor's samples flattened over (time, world, agent), the
    critic's over (time, world) with a value per agent.

    obs (N, obs_dim), actions (N, action_dim), logp (N,), advantages (N,) with N = T B n;
    state (S, state_dim), values_norm (S, n) the critic's normalised values at rollout, returns (S, n)
    with S = T B. advantages_split (N,): where given, the advantage of the action components from the
    group's ``split_at`` on (the UAV's CPU components), ``advantages`` then being that of those before it.
    """

    obs: torch.Tensor
    actions: torch.Tensor
    logp: torch.Tensor
    advantages: torch.Tensor
    state: torch.Tensor
    values_norm: torch.Tensor
    returns: torch.Tensor
    advantages_split: torch.Tensor | None = None


@dataclass(frozen=True)
class UpdateStats:
    policy_loss: float
    value_loss: float
    entropy: float
    approx_kl: float
    clip_fraction: float
    grad_norm_actor: float
    grad_norm_critic: float


def _normalized(adv: torch.Tensor) -> torch.Tensor:
    return (adv - adv.mean()) / (adv.std() + 1e-8)


def _clipped_surrogate(ratio: torch.Tensor, adv: torch.Tensor, clip: float) -> torch.Tensor:
    return torch.min(ratio * adv, ratio.clamp(1.0 - clip, 1.0 + clip) * adv)


def _huber(x: torch.Tensor, delta: float) -> torch.Tensor:
    a = x.abs()
    return torch.where(a <= delta, 0.5 * x**2, delta * (a - 0.5 * delta))


class MappoGroup(nn.Module):
    """Actor, critic, value normaliser and optimisers of one homogeneous agent group."""

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        state_dim: int,
        num_agents: int,
        hidden: tuple[int, ...],
        distribution: PolicyDistribution,
        config: MappoConfig,
        actor: nn.Module | None = None,
        critic_columns: list[int] | None = None,
        split_at: int | None = None,
    ) -> None:
        """actor: a prebuilt actor (the UE group's AutoregressiveUeActor or HybridUeActor); default
        Actor(obs_dim, ...). critic_columns: the state's columns the critic sees (default all). split_at: the
        first action component of the part that is credited with GroupBatch.advantages_split (an Actor's
        independent components only)."""
        super().__init__()
        self.config = config
        self.num_agents = num_agents
        if actor is None:
            actor = Actor(obs_dim, action_dim, hidden, distribution, config.gaussian_init_std, beta=config.beta_shape)
        elif split_at is not None:
            raise ValueError("split_at needs the Actor's independent components, not a prebuilt actor")
        if split_at is not None and not 0 < split_at < action_dim:
            raise ValueError(f"split_at = {split_at}: must lie inside the action's {action_dim} components")
        self.actor = actor
        self.split_at = split_at
        self._critic_columns = None if critic_columns is None else torch.as_tensor(critic_columns, dtype=torch.long)
        critic_in = state_dim if critic_columns is None else len(critic_columns)
        self.critic = Critic(critic_in, num_agents, config.critic_hidden)
        self.value_norm = ValueNorm()
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.learning_rate, eps=1e-5)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=config.learning_rate, eps=1e-5)

    def set_learning_rate(self, learning_rate: float) -> None:
        """The rate of both optimisers' next steps (LrSchedule); Adam's moments are kept."""
        for opt in (self.actor_opt, self.critic_opt):
            for param_group in opt.param_groups:
                param_group["lr"] = learning_rate

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """obs (..., obs_dim) -> (actions (..., action_dim), log-probabilities (...)): a sample, or with
        deterministic the actor's ``mode`` (every component's mean: ``--action mean``; rl.rollout.PolicyController
        plays the three actions of rl.policy_action)."""
        dist = self.actor(obs)
        actions = self.actor.mode(dist) if deterministic else dist.sample()
        return actions, dist.log_prob(self.actor.prepare(actions))

    @torch.no_grad()
    def values(self, state: torch.Tensor) -> torch.Tensor:
        """Normalised values (..., n_agents) of global states (..., state_dim)."""
        return self._value(state)

    def _value(self, state: torch.Tensor) -> torch.Tensor:
        if self._critic_columns is not None:
            state = state.index_select(-1, self._critic_columns)
        return self.critic(state)

    def _part_logps(self, dist: torch.distributions.Distribution, actions: torch.Tensor) -> torch.Tensor:
        """(N, 2): the log-probabilities of the components before split_at and of those from it on."""
        per_component = dist.base_dist.log_prob(self.actor.prepare(actions))
        before, after = per_component[..., : self.split_at], per_component[..., self.split_at :]
        return torch.stack((before.sum(-1), after.sum(-1)), -1)

    def update(self, batch: GroupBatch, generator: torch.Generator | None = None) -> UpdateStats:
        """PPO epochs over the batch in random minibatches; returns the means over all of them.

        Each minibatch takes the same share of the actor's samples and of the critic's states.
        """
        cfg = self.config
        n = batch.obs.shape[0]
        s = batch.state.shape[0]
        if (batch.advantages_split is None) != (self.split_at is None):
            raise ValueError("a group with split_at needs GroupBatch.advantages_split, and only such a group")
        adv = _normalized(batch.advantages)
        split: tuple[torch.Tensor, torch.Tensor] | None = None
        if batch.advantages_split is not None:
            # Each part's own ratio against the rollout's policy, which the actor still is before the first step.
            with torch.no_grad():
                old_parts = self._part_logps(self.actor(batch.obs), batch.actions)
            split = (_normalized(batch.advantages_split), old_parts)
        sums = dict.fromkeys(UpdateStats.__dataclass_fields__, 0.0)
        count = 0
        for _ in range(cfg.epochs):
            actor_order = torch.randperm(n, generator=generator).chunk(cfg.minibatches)
            critic_order = torch.randperm(s, generator=generator).chunk(cfg.minibatches)
            for actor_idx, critic_idx in zip(actor_order, critic_order, strict=True):
                stats = self._minibatch_step(batch, adv, actor_idx, critic_idx, split)
                for key, value in stats.items():
                    sums[key] += value
                count += 1
        return UpdateStats(**{key: value / count for key, value in sums.items()})

    def _minibatch_step(
        self,
        batch: GroupBatch,
        adv: torch.Tensor,
        idx: torch.Tensor,
        state_idx: torch.Tensor,
        split: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> dict[str, float]:
        cfg = self.config
        dist = self.actor(batch.obs[idx])
        logp = dist.log_prob(self.actor.prepare(batch.actions[idx]))
        log_ratio = logp - batch.logp[idx]
        ratio = log_ratio.exp()
        if split is None:
            surrogate = _clipped_surrogate(ratio, adv[idx], cfg.clip_ratio)
        else:
            # The policy factorises over its components, so each part's gradient is its own log-probability's
            # times its own advantage: two PPO terms, each with its ratio and its clipping.
            adv_split, old_parts = split
            part_ratio = (self._part_logps(dist, batch.actions[idx]) - old_parts[idx]).exp()
            surrogate = _clipped_surrogate(part_ratio[:, 0], adv[idx], cfg.clip_ratio) + _clipped_surrogate(
                part_ratio[:, 1], adv_split[idx], cfg.clip_ratio
            )
        entropy = dist.entropy().mean()
        policy_loss = -surrogate.mean() - cfg.entropy_coef * entropy

        self.actor_opt.zero_grad()
        policy_loss.backward()
        grad_actor = nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.max_grad_norm)
        self.actor_opt.step()

        returns = batch.returns[state_idx]
        self.value_norm.update(returns)
        target = self.value_norm.normalize(returns)
        old = batch.values_norm[state_idx]
        new = self._value(batch.state[state_idx])
        clipped = old + (new - old).clamp(-cfg.value_clip, cfg.value_clip)
        value_loss = torch.max(_huber(target - new, cfg.huber_delta), _huber(target - clipped, cfg.huber_delta)).mean()

        self.critic_opt.zero_grad()
        (cfg.value_coef * value_loss).backward()
        grad_critic = nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.max_grad_norm)
        self.critic_opt.step()

        with torch.no_grad():
            approx_kl = ((ratio - 1.0) - log_ratio).mean()
            clip_fraction = ((ratio - 1.0).abs() > cfg.clip_ratio).float().mean()
        return {
            "policy_loss": policy_loss.item(),
            "value_loss": value_loss.item(),
            "entropy": entropy.item(),
            "approx_kl": float(approx_kl),
            "clip_fraction": float(clip_fraction),
            "grad_norm_actor": float(grad_actor),
            "grad_norm_critic": float(grad_critic),
        }
