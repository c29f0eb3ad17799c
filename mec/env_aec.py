"""uavmec_aec_v0: the paper's multi-UAV MEC MDP as a PettingZoo AEC environment, in Algorithm 1's order.

Agents
    ``ue_0 .. ue_{K-1}`` then ``uav_0 .. uav_{M-1}``, acting in that order every slot. Each agent observes
    at its own turn, so every UAV sees the association and partition its UEs chose this slot (the
    paper's order: UEs act, then UAVs observe those decisions and act). Rewards of a slot arrive when its
    last UAV has acted.

Observation spaces (float32, normalised; see ``mec.spaces`` for the exact layout)
    UE: Box(K + 2M + 1 + Z + 2): id one-hot, every UAV's known position, task size and type, own position.
    UAV: Box(M + 4 + 2(M - 1) + K (5 + Z)): id one-hot, own position and velocity, the other UAVs'
    positions, and a masked block per UE it serves (position, rho, task).

Action spaces (Box [0, 1], float32)
    UE: M + 1 (association scores, argmax picks; then the partition, mapped to rho_hat in [-eps, 1]).
        With config.partition = convex (the DRL+CVX benchmark) the partition component is ignored: the
        environment sets rho by the convex step (mec.partition.planned_partition).
    UAV: 3 + K (||a|| / a_max, heading / 2 pi, CPU share in use, K split weights).
    An action outside [0, 1] is clipped and counted in the agent's info ``actions_clipped``; a NaN or
    infinite action raises ValueError naming the agent.

Rewards
    docs/model.md: UE r_k = -E_k^omega P(t_k, t_max, t_max); UAV r_m as in ``mec.rewards``.

Episode
    Truncates after N slots (200 by default); there is no termination.

Infos
    Per agent and slot: energy terms (UE local, UE offload, UAV compute, UAV flight), delays, deadline met
    in the worst case and as realised, worst-case and realised rates, association, rho, CSI error and
    whether it exceeded the robust bound, tracking and estimation error, collision, region exit, the
    reward's factors; at truncation each agent's info also holds ``episode``, the episode summary.

Arguments (keyword only; anything else raises TypeError)
    config: mec.core.EnvConfig (default: the paper's scenario, ideal flight).
    flight: "ideal" (the paper's kinematics) or "ruckig" (the whole flight chain), overriding config.
    num_ues, num_uavs: override K and M.
    render_mode: None only.

Version history
    v0: first release.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from pettingzoo import AECEnv
from pettingzoo.utils import AgentSelector

from mec.core import StepResult
from mec.env_views import MecView, agent_infos


class MecAECEnv(MecView, AECEnv):
    """The AEC view (see the module docstring)."""

    metadata: ClassVar[dict] = {"name": "uavmec_aec_v0", "render_modes": [], "is_parallelizable": False}

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        self.core.reset(seed)
        self.agents = list(self.possible_agents)
        self.rewards = dict.fromkeys(self.agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0.0)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        self.infos: dict[str, dict] = {a: {} for a in self.agents}
        self._selector = AgentSelector(self.agents)
        self.agent_selection = self._selector.reset()
        self._ue_buffer = np.zeros((1, self.layout.num_ues, self.layout.ue_action_dim))
        self._uav_buffer = np.zeros((1, self.layout.num_uavs, self.layout.uav_action_dim))
        self.last_result: StepResult | None = None

    def observe(self, agent: str) -> np.ndarray:
        i = self._index[agent]
        if agent.startswith("ue_"):
            return self.core.ue_observations()[0, i]
        return self.core.uav_observations()[0, i]

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        a = self._checked(agent, action)
        self._cumulative_rewards[agent] = 0.0
        i = self._index[agent]
        if agent.startswith("ue_"):
            self._ue_buffer[0, i] = a
            if i == self.layout.num_ues - 1:
                self.core.act_ues(self._ue_buffer)
        else:
            self._uav_buffer[0, i] = a
        if self._selector.is_last():
            result = self.core.act_uavs(self._uav_buffer)
            self.last_result = result
            for k, name in enumerate(self._ues):
                self.rewards[name] = float(result.ue_reward[0, k])
            for m, name in enumerate(self._uavs):
                self.rewards[name] = float(result.uav_reward[0, m])
            self.infos = agent_infos(result.info, result.episode, self.layout)
            if result.truncated:
                self.truncations = dict.fromkeys(self.agents, True)
        else:
            self._clear_rewards()
        self.agent_selection = self._selector.next()
        self._accumulate_rewards()


def env(**kwargs: Any) -> MecAECEnv:
    """The AEC environment; keyword arguments as in the module docstring."""
    return MecAECEnv(**kwargs)
