"""Driving the batched core for one training episode of B worlds with the learning policies, recording
what PPO needs; and the policies as a controller, for evaluation through mec.episode.run_episode.

The order is the paper's (Algorithm 1): the UE policy acts on the UEs' observations, then the UAV policy
acts on the UAVs' observations, which show this slot's UE decisions. Each group's critic values the
global state at its own decision point.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from mec.controllers import SlotView
from mec.core import MecCore
from mec.episode_stats import EpisodeSummary
from mec.partition import PartitionRule
from rl.decision import uav_decision, ue_decision
from rl.maddpg import MaddpgGroup
from rl.mappo import MappoGroup
from rl.policy_action import DEFAULT_ACTION, PolicyAction


@dataclass
class GroupTrace:
    """One group's rollout, (T, B, n, ...) tensors, float32."""

    obs: list[torch.Tensor] = field(default_factory=list)
    state: list[torch.Tensor] = field(default_factory=list)
    actions: list[torch.Tensor] = field(default_factory=list)
    logp: list[torch.Tensor] = field(default_factory=list)
    values_norm: list[torch.Tensor] = field(default_factory=list)
    rewards: list[torch.Tensor] = field(default_factory=list)

    def stacked(self, name: str) -> torch.Tensor:
        return torch.stack(getattr(self, name))


@dataclass
class RolloutTimes:
    """Where a rollout's wall time went (seconds)."""

    env_s: float = 0.0
    inference_s: float = 0.0


@dataclass
class Rollout:
    ue: GroupTrace
    uav: GroupTrace
    episode: EpisodeSummary
    times: RolloutTimes
    steps: int


def env_ue_actions(actions: torch.Tensor, partition: PartitionRule) -> NDArray[np.float32]:
    """The UE group's actions (..., M + 1), or (..., M) with the convex partition, whose UE actor learns no
    rho, as the core's (..., M + 1) UE actions: the ignored rho component filled with 0."""
    out = actions.numpy()
    if partition is PartitionRule.CONVEX:
        out = np.concatenate((out, np.zeros((*out.shape[:-1], 1), dtype=out.dtype)), axis=-1)
    return out


class PolicyController:
    """The two learning groups as a mec.controllers.Controller, acting as `action` says (rl.policy_action: a
    draw of the policy, the deterministic decision of rl.decision, or every component's mean) on their
    observations alone; the view gives the decision the number of UAVs and is otherwise left unread.
    partition: the environment's (EnvConfig.partition); with the convex one the UE group acts on the
    association only.

    seed: with PolicyAction.SAMPLE, the seed of the controller's own sampling stream, restarted at every
    reset, so that an evaluation draws the same actions whenever it is run and leaves torch's global RNG as
    it found it; None draws from torch's global RNG. MADDPG's groups (rl.maddpg.MaddpgGroup) have
    deterministic actors: SAMPLE adds the exploration noise they were trained with last, DECISION and MEAN
    are the actors' own actions."""

    def __init__(
        self,
        ue: MappoGroup | MaddpgGroup,
        uav: MappoGroup | MaddpgGroup,
        action: PolicyAction = DEFAULT_ACTION,
        partition: PartitionRule = PartitionRule.LEARNED,
        seed: int | None = None,
    ) -> None:
        if not isinstance(action, PolicyAction):
            names = ", ".join(a.value for a in PolicyAction)
            raise ValueError(f"action = {action!r}: must be a PolicyAction ({names})")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            raise ValueError(f"seed = {seed!r}: must be a whole number >= 0, or None")
        self.ue, self.uav, self.action, self.partition, self.seed = ue, uav, action, partition, seed
        self._rng_state: torch.Tensor | None = None
        self._restart_stream()

    def _restart_stream(self) -> None:
        if self.seed is not None:
            self._rng_state = torch.Generator().manual_seed(self.seed).get_state()

    def reset(self, view: SlotView) -> None:
        self._restart_stream()

    def _act(
        self, group: MappoGroup | MaddpgGroup, observations: NDArray[np.float32], decide: Callable[[Any], torch.Tensor]
    ) -> torch.Tensor:
        obs = torch.from_numpy(observations)
        if self.action is PolicyAction.SAMPLE:
            if self._rng_state is None:
                return group.act(obs)[0]
            with torch.random.fork_rng(devices=[]):
                torch.set_rng_state(self._rng_state)
                actions = group.act(obs)[0]
                self._rng_state = torch.get_rng_state()
            return actions
        if self.action is PolicyAction.MEAN or isinstance(group, MaddpgGroup):
            return group.act(obs, deterministic=True)[0]
        with torch.no_grad():
            return decide(group.actor(obs))

    def ue_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray[np.float32]:
        actions = self._act(self.ue, observations, lambda dist: ue_decision(dist, view.params.num_uavs))
        return env_ue_actions(actions, self.partition)

    def uav_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray[np.float32]:
        return self._act(self.uav, observations, uav_decision).numpy()


def collect_rollout(core: MecCore, ue: MappoGroup, uav: MappoGroup, seed: int, reward_clip: float) -> Rollout:
    """One training episode in every world, sampling both policies and recording their traces.

    Rewards are clipped to [-reward_clip, reward_clip] for learning (paper Sec. V); the episode summary
    keeps the unclipped figures.
    """
    times = RolloutTimes()
    t0 = time.perf_counter()
    core.reset(seed)
    times.env_s += time.perf_counter() - t0
    ue_trace, uav_trace = GroupTrace(), GroupTrace()
    steps = 0
    while True:
        t0 = time.perf_counter()
        ue_obs = torch.from_numpy(core.ue_observations())
        ue_state = torch.from_numpy(core.state())
        t1 = time.perf_counter()
        ue_actions, ue_logp = ue.act(ue_obs)
        ue_values = ue.values(ue_state)
        t2 = time.perf_counter()
        core.act_ues(env_ue_actions(ue_actions, core.config.partition))
        uav_obs = torch.from_numpy(core.uav_observations())
        uav_state = torch.from_numpy(core.state())
        t3 = time.perf_counter()
        uav_actions, uav_logp = uav.act(uav_obs)
        uav_values = uav.values(uav_state)
        t4 = time.perf_counter()
        result = core.act_uavs(uav_actions.numpy())
        t5 = time.perf_counter()
        times.env_s += (t1 - t0) + (t3 - t2) + (t5 - t4)
        times.inference_s += (t2 - t1) + (t4 - t3)
        for trace, obs, state, actions, logp, values, rewards in (
            (ue_trace, ue_obs, ue_state, ue_actions, ue_logp, ue_values, result.ue_reward),
            (uav_trace, uav_obs, uav_state, uav_actions, uav_logp, uav_values, result.uav_reward),
        ):
            trace.obs.append(obs)
            trace.state.append(state)
            trace.actions.append(actions)
            trace.logp.append(logp)
            trace.values_norm.append(values)
            clipped = np.clip(rewards, -reward_clip, reward_clip).astype(np.float32)
            trace.rewards.append(torch.from_numpy(clipped))
        steps += 1
        if result.truncated:
            assert result.episode is not None
            return Rollout(ue_trace, uav_trace, result.episode, times, steps)
