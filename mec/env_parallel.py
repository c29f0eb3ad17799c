"""uavmec_parallel_v0: the paper's multi-UAV MEC MDP as a PettingZoo ParallelEnv (all agents act at once).

Agents, spaces, rewards, episode and infos are those of ``mec.env_aec`` (read its docstring); the one
difference is the order within a slot. Here every agent acts at once, so a UAV cannot see this slot's
UE decisions: its observation shows the association and partition its UEs chose in the PREVIOUS slot
(none in an episode's first slot: every UE block is zero), with the current slot's tasks. The AEC view
keeps the paper's order (UEs first, then UAVs observing them); use it, or the batched core, where that
matters.

Arguments (keyword only; anything else raises TypeError)
    config: mec.core.EnvConfig (default: the paper's scenario, ideal flight).
    flight: "ideal" or "ruckig", overriding config.
    num_ues, num_uavs: override K and M.
    render_mode: None only.

Version history
    v0: first release.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from pettingzoo import ParallelEnv

from mec.env_views import MecView, agent_infos


class MecParallelEnv(MecView, ParallelEnv):
    """The parallel view (see the module docstring)."""

    metadata: ClassVar[dict] = {"name": "uavmec_parallel_v0", "render_modes": []}

    def _observations(self) -> dict[str, np.ndarray]:
        ue = self.core.ue_observations()[0]
        uav = self.core.uav_observations()[0]
        obs = {name: ue[k] for k, name in enumerate(self._ues)}
        obs.update({name: uav[m] for m, name in enumerate(self._uavs)})
        return obs

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.core.reset(seed)
        self.agents = list(self.possible_agents)
        self.last_result = None
        return self._observations(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("the episode is over: call reset() first")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.possible_agents]
        if missing or unknown:
            raise ValueError(f"actions: missing agents {missing}, unknown agents {unknown}")
        ue = np.stack([self._checked(name, actions[name]) for name in self._ues])[None]
        uav = np.stack([self._checked(name, actions[name]) for name in self._uavs])[None]
        self.core.act_ues(ue)
        result = self.core.act_uavs(uav)
        self.last_result = result
        rewards = {name: float(result.ue_reward[0, k]) for k, name in enumerate(self._ues)}
        rewards.update({name: float(result.uav_reward[0, m]) for m, name in enumerate(self._uavs)})
        infos = agent_infos(result.info, result.episode, self.layout)
        observations = self._observations()
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, result.truncated)
        if result.truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos


def parallel_env(**kwargs: Any) -> MecParallelEnv:
    """The parallel environment; keyword arguments as in the module docstring."""
    return MecParallelEnv(**kwargs)
