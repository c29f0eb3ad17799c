"""MADDPG (Lowe et al. 2017), the paper's off-policy benchmark, for the two agent groups (UEs, UAVs).

``python -m rl.train --algo maddpg``. Everything of a run (folder, metrics.csv, TensorBoard, checkpoints,
``--resume``, the final evaluation) is rl.trainer's, as for MAPPO; this module is the learner: acting with
exploration noise, the replay buffer (rl.replay), and the off-policy updates. What was chosen, and why:

Actors. One deterministic actor per group, shared by the group's agents as the MAPPO actors are (the agent's
one-hot id is in its observation): the MAPPO actor's trunk (LayerNorm, then hidden layers, ReLU here: see
Cadence), then a linear layer and a sigmoid, so its actions lie in the same [0, 1] boxes as the other
learners'; the output layer starts with gain 0.01, so every action starts at the box's centre 0.5 as the
Beta and Gaussian actors' means do.

Critics. One centralised critic per group, Q(s, a_1 .. a_n) with one output per agent (Q_k, for agent k's
own reward, as the MAPPO critic gives a value per agent): s is the global state at the group's decision point
(rl.rollout's: the UEs' before they act, the UAVs' after the UEs did), a_1 .. a_n are the group's own agents'
actions. Why the own group's only: the UAVs act after the UEs and observe their decisions, so at the UEs'
decision point the UAVs' actions are not yet taken (they are a function of the UE decisions, not an input
beside them); the UEs' decisions are already in the state the UAV critic sees (association, rho). So each
critic is centralised over everything decided up to its decision point. The state enters through a
LayerNorm, the actions as they are (already in [0, 1]); the first layer is linear in the joint action, so
the actor's Q_k(s, a_1 .. mu(o_k) .. a_n) for every k is that layer's output plus agent k's own change,
computed for all agents at once (JointCritic.own_action_values) instead of K copies of the whole input.
The critic's output is Q / value_scale with value_scale = reward_clip / (1 - gamma) (250), the bound of |Q|
for clipped rewards: the UE's Q is about -150, which an output layer trained at lr 5e-4 would need
thousands of steps to reach; scaled, every target lies in [-1, 1].

Updates (per gradient step, both groups on one sampled batch of world-slots): the TD target
y_k = r_k + gamma (1 - done) Q'_k(s', mu'(o'_1) .. mu'(o'_n)) from the target actor and critic, the
critic's loss the mean squared error to it (on Q / value_scale); then the actor's loss
-mean_k Q_k(s, a_1 .. mu(o_k) .. a_n), agent k's own action from the actor and the others' from the buffer
(as MADDPG does), plus action_reg times the mean squared pre-sigmoid output (the MADDPG reference code's
regulariser on the policy's pre-activation, which keeps the sigmoid out of saturation; weighed against Q in
reward units as there: against Q / value_scale it would be 250 times stronger and hold the actions at the
box's centre); gradient norms
clipped at max_grad_norm (MAPPO's); then the soft (Polyak) update target <- tau online + (1 - tau) target,
tau = 0.01 (the MADDPG reference's). done is the episode's last slot: the slot index n / N is in the state,
so the end of an episode is a terminal (rl.gae), and nothing is bootstrapped past it. Rewards are clipped to
[-reward_clip, reward_clip] for learning (paper Sec. V), as the MAPPO runs do.

Cadence. One iteration is one episode in each of the n_envs worlds (as MAPPO's), all its transitions
stored, then ceil(n_envs N / env_steps_per_update) gradient steps of batch_size world-slots: 50 steps of 128
at the defaults (4 x 200 world-slots / 16; each world-slot holds all K UE and M UAV agents' transitions, so a
step's UE actor sees 128 K = 2,560 of them). Updating at the iteration's end rather than inside it changes
little (300 episodes, the policy moves between episodes either way), keeps the checkpoints at the same
boundaries as MAPPO's, and lets the environment step without the updates' threads. The replay ratio, 128 / 16
= 8 samples per stored world-slot, is set by speed: the run must not take more than twice b-MAPPO's time per
env step (rl.bench's train.maddpg.* beside train.ideal.*). Measured on the 2-core development machine, one
iteration with its updates: 256 / 16 (50 steps of 256) ran 1.7 times slower than b-MAPPO per env step, 128 / 16
about 1.2 times, 256 / 32 (25 steps) about 1.1 times; 128 / 16 keeps the more frequent steps. The networks'
hidden layers are ReLU, as the MADDPG reference code's; tanh (the MAPPO networks') made a gradient step 28 %
slower here (43 against 34 ms for both groups at batch 256).

Buffer. The last buffer_episodes = 20 episodes (4,000 world-slots at the defaults, 5 iterations: 80,000 UE and
20,000 UAV agent-transitions, 7 % of the paper's budget), float32, next observations not stored twice
(rl.replay). A recent buffer suits the multi-agent case, where the other group's policy changes what a
transition means, and keeps the checkpoint small enough to write after every iteration: it holds the buffer,
so that ``--resume`` continues exactly, 10.8 kB a world-slot: a 45 MB checkpoint.pt for the default scenario,
0.18-0.33 s to write atomically on the 2-core development machine while others ran (40 episodes: 90 MB,
0.27-0.40 s on the idle machine; in two 100-episode IDEAL runs, seed 0, 20 and 40 episodes ended alike:
UE reward -3.33 / -3.25 over the last 8 episodes, -3.14 / -3.15 evaluated). checkpoint_best.pt holds the
networks only (1.6 MB): it is for evaluation and export, and resume reads checkpoint.pt.

Warm-up and noise. The first warmup_episodes = 8 episodes (2 iterations) act uniformly at random over the
boxes, to fill the buffer with varied actions; updates begin once they are stored. Afterwards the actions are
the actor's plus Gaussian noise N(0, sigma^2) per component, clipped to the box; sigma falls linearly from
noise_start = 0.3 to noise_end = 0.05 over the first noise_decay_episodes = 200 episodes, counted in episodes
done (not in the run's budget, so that a run extended with a larger --episodes continues as the longer run
would: rl.checkpoint). Every random number (noise, warm-up actions, batches) is torch's global RNG, which
the checkpoint saves.

Metrics. The loss columns of rl.trainer (rl.mappo.UpdateStats, per group), means over the iteration's
gradient steps: policy_loss = -mean Q_k of the actor's own actions (reward units, without the regulariser),
value_loss = the mean squared TD error (reward units squared), grad_norm_actor and grad_norm_critic the norms
before clipping (of the losses on the scaled values). entropy, approx_kl and clip_fraction are NaN: a
deterministic actor has no entropy and no probability ratio (NaN rather than 0, which would read as a
collapsed policy). All of them are NaN in the warm-up iterations, which make no update. Of the timing shares,
inference_share is the actors' forward passes and the noise, update_share the gradient steps and the
buffer's writes.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from mec.core import MecCore
from mec.spaces import Layout
from rl.learner import IterationStats
from rl.mappo import UpdateStats
from rl.networks import mlp
from rl.replay import ReplayBuffer
from uavflight.checks import require_in_range, require_int_at_least, require_nonnegative, require_positive

if TYPE_CHECKING:
    from rl.config import TrainConfig

#: The hidden layers' activation of every MADDPG network: ReLU, as the MADDPG reference code's.
ACTIVATION: type[nn.Module] = nn.ReLU


@dataclass(frozen=True)
class MaddpgConfig:
    """MADDPG's hyper-parameters (paper Sec. V where it gives them; the module docstring says why the rest)."""

    learning_rate: float = 5e-4  # paper Sec. V (actors and critics)
    gamma: float = 0.98  # paper Sec. V
    reward_clip: float = 5.0  # paper Sec. V: rewards forced into [-5, 5]
    tau: float = 0.01  # MADDPG reference code
    batch_size: int = 128
    env_steps_per_update: int = 16  # world-slots collected per gradient step
    buffer_episodes: int = 20
    warmup_episodes: int = 8
    noise_start: float = 0.3
    noise_end: float = 0.05
    noise_decay_episodes: int = 200
    action_reg: float = 1e-3  # MADDPG reference code
    max_grad_norm: float = 10.0  # as MappoConfig
    ue_hidden: tuple[int, ...] = (64, 64)  # as MappoConfig
    uav_hidden: tuple[int, ...] = (128, 128)
    critic_hidden: tuple[int, ...] = (128, 128)

    def __post_init__(self) -> None:
        require_positive(self, ("learning_rate", "reward_clip", "max_grad_norm"))
        require_in_range(self, "gamma", 0.0, 1.0, high_open=True)
        require_in_range(self, "tau", 0.0, 1.0, low_open=True)
        require_in_range(self, "noise_start", 0.0, 1.0)
        require_in_range(self, "noise_end", 0.0, 1.0)
        require_nonnegative(self, ("action_reg",))
        for name in ("batch_size", "env_steps_per_update", "buffer_episodes"):
            require_int_at_least(self, name, 1)
        for name in ("warmup_episodes", "noise_decay_episodes"):
            require_int_at_least(self, name, 0)
        for name in ("ue_hidden", "uav_hidden", "critic_hidden"):
            widths = getattr(self, name)
            if not widths or any(isinstance(w, bool) or not isinstance(w, int) or w < 1 for w in widths):
                raise ValueError(f"MaddpgConfig.{name} = {widths!r}: must be a non-empty tuple of widths >= 1")

    @property
    def value_scale(self) -> float:
        """The bound of |Q| for rewards in [-reward_clip, reward_clip]: the critics' output unit."""
        return self.reward_clip / (1.0 - self.gamma)

    def noise_std(self, episodes_done: int) -> float:
        """The exploration noise's standard deviation after episodes_done episodes (linear decay, then flat)."""
        if episodes_done < 0:
            raise ValueError(f"episodes_done = {episodes_done}: must be >= 0")
        done = 1.0 if self.noise_decay_episodes == 0 else min(episodes_done / self.noise_decay_episodes, 1.0)
        return (1.0 - done) * self.noise_start + done * self.noise_end  # exactly noise_end once decayed


class DeterministicActor(nn.Module):
    """obs (..., obs_dim) -> action (..., action_dim) in [0, 1]: an MLP trunk, a linear layer, a sigmoid."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.trunk = mlp(obs_dim, hidden, activation=ACTIVATION)
        self.head = nn.Linear(hidden[-1], action_dim)
        nn.init.orthogonal_(self.head.weight, gain=0.01)
        nn.init.zeros_(self.head.bias)

    def logits(self, obs: torch.Tensor) -> torch.Tensor:
        """The pre-sigmoid output (the regulariser's argument)."""
        return self.head(self.trunk(obs))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(obs))


class JointCritic(nn.Module):
    """(state (N, state_dim), actions (N, n, a)) -> Q_k / value_scale for every agent k, (N, n).

    The first layer is a linear map of [LayerNorm(state), the flattened joint action] (ACTIVATION after it), then
    the MLP of the other critics, then one output row per agent.
    """

    def __init__(self, state_dim: int, num_agents: int, action_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.state_dim, self.num_agents, self.action_dim = state_dim, num_agents, action_dim
        self.norm = nn.LayerNorm(state_dim)
        self.first = nn.Linear(state_dim + num_agents * action_dim, hidden[0])
        nn.init.orthogonal_(self.first.weight, gain=math.sqrt(2.0))
        nn.init.zeros_(self.first.bias)
        self.activation = ACTIVATION()
        self.trunk = mlp(hidden[0], hidden[1:], input_norm=False, activation=ACTIVATION)
        self.out = nn.Linear(hidden[-1], num_agents)
        # A small output layer, as DDPG's (Lillicrap et al. 2016, final layers within +-3e-3): Q starts near 0
        # instead of at +-value_scale, whose TD errors would first swamp the critic's gradients.
        nn.init.orthogonal_(self.out.weight, gain=0.01)
        nn.init.zeros_(self.out.bias)

    def _first(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.first(torch.cat((self.norm(state), actions.flatten(-2)), dim=-1))

    def forward(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.out(self.trunk(self.activation(self._first(state, actions))))

    def own_action_values(self, state: torch.Tensor, actions: torch.Tensor, own: torch.Tensor) -> torch.Tensor:
        """(N, n): Q_k / value_scale with agent k's action replaced by own[:, k] and the others' kept from
        actions, for every k at once; the gradient reaches own[:, k] through Q_k alone.

        forward(state, actions with row k replaced)[:, k] for each k, up to rounding: the first layer is
        linear in the actions, so its output for agent k's replacement is the joint output plus
        W_k (own_k - actions_k).
        """
        base = self._first(state, actions)  # (N, H)
        w = self.first.weight[:, self.state_dim :].unflatten(1, (self.num_agents, self.action_dim))  # (H, n, a)
        change = torch.einsum("bka,hka->bkh", own - actions, w)  # (N, n, H)
        features = self.trunk(self.activation(base.unsqueeze(-2) + change))  # (N, n, H')
        return (features * self.out.weight).sum(-1) + self.out.bias


def soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """target <- tau online + (1 - tau) target, parameter by parameter (Polyak averaging)."""
    with torch.no_grad():
        for t, o in zip(target.parameters(), online.parameters(), strict=True):
            t.lerp_(o, tau)


class MaddpgGroup(nn.Module):
    """Actor, critic, their target copies and optimisers of one agent group; noise_std is the exploration
    noise acting now (set by the learner each iteration, saved with the group)."""

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        state_dim: int,
        num_agents: int,
        hidden: tuple[int, ...],
        config: MaddpgConfig,
    ) -> None:
        super().__init__()
        self.config = config
        self.num_agents, self.action_dim = num_agents, action_dim
        self.actor = DeterministicActor(obs_dim, action_dim, hidden)
        self.critic = JointCritic(state_dim, num_agents, action_dim, config.critic_hidden)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.register_buffer("noise_std", torch.tensor(config.noise_start))
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.learning_rate, eps=1e-5)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=config.learning_rate, eps=1e-5)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """obs (..., obs_dim) -> (actions, the actor's own actions), both (..., action_dim) in [0, 1]: with
        deterministic the actor's, else those plus N(0, noise_std^2) noise, clipped to the box. (MAPPO's
        act gives log-probabilities second; rl.rollout.PolicyController reads the actions alone.)"""
        mean = self.actor(obs)
        if deterministic:
            return mean, mean
        return (mean + torch.randn_like(mean) * self.noise_std).clamp_(0.0, 1.0), mean

    def update(
        self,
        now: dict[str, torch.Tensor],
        nxt: dict[str, torch.Tensor],
        done: torch.Tensor,
    ) -> dict[str, float]:
        """One gradient step of critic then actor, then the soft update of both targets.

        now, nxt: the group's "state" (N, s), "obs" (N, n, d), "actions" (N, n, a), "rewards" (N, n; clipped)
        at the sampled slots and their successors; done (N,).
        """
        cfg = self.config
        scale = cfg.value_scale
        with torch.no_grad():
            q_next = self.critic_target(nxt["state"], self.actor_target(nxt["obs"]))
            target = now["rewards"] / scale + cfg.gamma * (1.0 - done).unsqueeze(-1) * q_next
        q = self.critic(now["state"], now["actions"])
        value_loss = nn.functional.mse_loss(q, target)
        self.critic_opt.zero_grad()
        value_loss.backward()
        grad_critic = nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.max_grad_norm)
        self.critic_opt.step()

        self.critic.requires_grad_(False)  # the actor's loss moves the actor only
        try:
            logits = self.actor.logits(now["obs"])
            q_own = self.critic.own_action_values(now["state"], now["actions"], torch.sigmoid(logits))
            q_mean = q_own.mean()
            reported = float(q_mean.detach())
            # The regulariser weighs against Q in reward units, as in the reference (q_mean is Q / scale).
            actor_loss = -q_mean + cfg.action_reg / scale * logits.pow(2).mean()
            self.actor_opt.zero_grad()
            actor_loss.backward()
        finally:
            self.critic.requires_grad_(True)
        grad_actor = nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.max_grad_norm)
        self.actor_opt.step()

        soft_update(self.critic_target, self.critic, cfg.tau)
        soft_update(self.actor_target, self.actor, cfg.tau)
        return {
            "policy_loss": -reported * scale,
            "value_loss": float(value_loss.detach()) * scale**2,
            "grad_norm_actor": float(grad_actor),
            "grad_norm_critic": float(grad_critic),
        }

    def optimizer_state(self) -> dict[str, Any]:
        return {"actor": self.actor_opt.state_dict(), "critic": self.critic_opt.state_dict()}

    def load_optimizer_state(self, state: dict[str, Any]) -> None:
        self.actor_opt.load_state_dict(state["actor"])
        self.critic_opt.load_state_dict(state["critic"])


def build_maddpg_groups(config: TrainConfig, layout: Layout) -> tuple[MaddpgGroup, MaddpgGroup]:
    """The UE and UAV groups of a MADDPG run (their sizes from the layout alone)."""
    cfg = config.maddpg
    ue = MaddpgGroup(layout.ue_obs_dim, layout.ue_action_dim, layout.state_dim, layout.num_ues, cfg.ue_hidden, cfg)
    uav = MaddpgGroup(layout.uav_obs_dim, layout.uav_action_dim, layout.state_dim, layout.num_uavs, cfg.uav_hidden, cfg)
    return ue, uav


#: The loss columns a deterministic actor has no value for (module docstring).
UNDEFINED_STATS = ("entropy", "approx_kl", "clip_fraction")


def _group_stats(steps: list[dict[str, float]]) -> UpdateStats:
    """The means over an iteration's gradient steps as UpdateStats (NaN throughout when none ran)."""
    defined = [key for key in UpdateStats.__dataclass_fields__ if key not in UNDEFINED_STATS]
    means = {key: float(np.mean([s[key] for s in steps])) if steps else math.nan for key in defined}
    return UpdateStats(**means, **dict.fromkeys(UNDEFINED_STATS, math.nan))


class MaddpgLearner:
    """The rl.learner.Learner of MADDPG (module docstring): both groups, the replay buffer, the schedule."""

    def __init__(self, config: TrainConfig, layout: Layout) -> None:
        self.config = config
        self.ue, self.uav = build_maddpg_groups(config, layout)
        k, m = layout.num_ues, layout.num_uavs
        fields: dict[str, tuple[int, ...]] = {}
        for name, n, obs_dim, action_dim in (
            ("ue", k, layout.ue_obs_dim, layout.ue_action_dim),
            ("uav", m, layout.uav_obs_dim, layout.uav_action_dim),
        ):
            fields[f"{name}_state"] = (layout.state_dim,)
            fields[f"{name}_obs"] = (n, obs_dim)
            fields[f"{name}_actions"] = (n, action_dim)
            fields[f"{name}_rewards"] = (n,)
        self.buffer = ReplayBuffer(config.maddpg.buffer_episodes, config.env.params.scenario.num_slots, fields)

    @property
    def updates_per_iteration(self) -> int:
        """Gradient steps after each iteration: one per env_steps_per_update world-slots, rounded up."""
        slots = self.config.n_envs * self.config.env.params.scenario.num_slots
        return -(-slots // self.config.maddpg.env_steps_per_update)

    def explores_uniformly(self, iteration: int) -> bool:
        """Whether iteration `iteration` acts uniformly at random (its episodes begin inside the warm-up)."""
        return iteration * self.config.n_envs < self.config.maddpg.warmup_episodes

    def learns_after(self, iteration: int) -> bool:
        """Whether iteration `iteration` ends with updates (the warm-up's episodes are stored by then)."""
        return (iteration + 1) * self.config.n_envs >= self.config.maddpg.warmup_episodes

    def iteration(self, core: MecCore, iteration: int, seed: int) -> IterationStats:
        cfg = self.config.maddpg
        sigma = cfg.noise_std(iteration * self.config.n_envs)
        self.ue.noise_std.fill_(sigma)
        self.uav.noise_std.fill_(sigma)
        uniform = self.explores_uniformly(iteration)
        env_s = inference_s = store_s = 0.0
        t0 = time.perf_counter()
        core.reset(seed)
        env_s += time.perf_counter() - t0
        self.buffer.begin(core.num_worlds)
        steps = 0
        while True:
            t0 = time.perf_counter()
            ue_obs = torch.from_numpy(core.ue_observations())
            ue_state = torch.from_numpy(core.state())
            t1 = time.perf_counter()
            ue_actions = self._explore(self.ue, ue_obs, uniform)
            t2 = time.perf_counter()
            core.act_ues(ue_actions.numpy())
            uav_obs = torch.from_numpy(core.uav_observations())
            uav_state = torch.from_numpy(core.state())
            t3 = time.perf_counter()
            uav_actions = self._explore(self.uav, uav_obs, uniform)
            t4 = time.perf_counter()
            result = core.act_uavs(uav_actions.numpy())
            t5 = time.perf_counter()
            clip = cfg.reward_clip
            self.buffer.store(
                steps,
                ue_state=ue_state,
                ue_obs=ue_obs,
                ue_actions=ue_actions,
                ue_rewards=torch.from_numpy(np.clip(result.ue_reward, -clip, clip).astype(np.float32)),
                uav_state=uav_state,
                uav_obs=uav_obs,
                uav_actions=uav_actions,
                uav_rewards=torch.from_numpy(np.clip(result.uav_reward, -clip, clip).astype(np.float32)),
            )
            t6 = time.perf_counter()
            env_s += (t1 - t0) + (t3 - t2) + (t5 - t4)
            inference_s += (t2 - t1) + (t4 - t3)
            store_s += t6 - t5
            steps += 1
            if result.truncated:
                break
        self.buffer.end()
        assert result.episode is not None
        t0 = time.perf_counter()
        ue_steps: list[dict[str, float]] = []
        uav_steps: list[dict[str, float]] = []
        if self.learns_after(iteration):
            torch.set_num_threads(self.config.update_threads)
            try:
                for _ in range(self.updates_per_iteration):
                    batch = self.buffer.sample(cfg.batch_size)
                    for name, group, out in (("ue", self.ue, ue_steps), ("uav", self.uav, uav_steps)):
                        now = {f: batch.now[f"{name}_{f}"] for f in ("state", "obs", "actions", "rewards")}
                        nxt = {f: batch.next[f"{name}_{f}"] for f in ("state", "obs")}
                        out.append(group.update(now, nxt, batch.done))
            finally:
                torch.set_num_threads(self.config.rollout_threads)
        update_s = store_s + time.perf_counter() - t0
        losses = {}
        for name, group_steps in (("ue", ue_steps), ("uav", uav_steps)):
            losses.update({f"{name}_{k}": v for k, v in _group_stats(group_steps).__dict__.items()})
        return IterationStats(result.episode, steps, env_s, inference_s, update_s, losses)

    def _explore(self, group: MaddpgGroup, obs: torch.Tensor, uniform: bool) -> torch.Tensor:
        if uniform:
            return torch.rand((*obs.shape[:-1], group.action_dim))
        actions, _ = group.act(obs)
        return actions

    # -- checkpoints -----------------------------------------------------------------------------------
    def payload(self, resumable: bool) -> dict[str, Any]:
        out: dict[str, Any] = {"ue": self.ue.state_dict(), "uav": self.uav.state_dict()}
        if resumable:
            out["ue_opt"] = self.ue.optimizer_state()
            out["uav_opt"] = self.uav.optimizer_state()
            out["replay"] = self.buffer.state_dict()
        return out

    def load_payload(self, payload: dict[str, Any]) -> None:
        self.ue.load_state_dict(payload["ue"])
        self.uav.load_state_dict(payload["uav"])
        self.ue.load_optimizer_state(payload["ue_opt"])
        self.uav.load_optimizer_state(payload["uav_opt"])
        self.buffer.load_state_dict(payload["replay"])
