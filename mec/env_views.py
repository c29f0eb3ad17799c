"""What the two PettingZoo views share: agent names, spaces, per-agent infos, the keyword arguments.

Both views are B = 1 windows on ``mec.core.MecCore``; nothing here computes the model.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import numpy as np
from gymnasium import spaces as gym_spaces

from mec.core import EnvConfig, MecCore, StepResult
from mec.episode_stats import EpisodeSummary, SlotInfo
from mec.params import SystemParams
from mec.spaces import Layout
from uavflight.fleet.config import FlightMode

#: Keyword arguments both views accept (anything else raises TypeError naming it).
VIEW_KWARGS = ("config", "flight", "num_ues", "num_uavs", "render_mode")


def build_config(
    config: EnvConfig | None,
    flight: FlightMode | str | None,
    num_ues: int | None,
    num_uavs: int | None,
) -> EnvConfig:
    """The config a view runs: ``config`` (default EnvConfig()) with the convenience overrides applied."""
    cfg = config if config is not None else EnvConfig()
    if not isinstance(cfg, EnvConfig):
        raise TypeError(f"config must be an EnvConfig, got {type(cfg).__name__}")
    if flight is not None:
        mode = flight if isinstance(flight, FlightMode) else _flight_mode(flight)
        cfg = cfg.with_flight(mode)
    scenario = cfg.params.scenario
    if num_ues is not None:
        scenario = dataclasses.replace(scenario, num_ues=num_ues)
    if num_uavs is not None:
        scenario = dataclasses.replace(scenario, num_uavs=num_uavs)
    if scenario is not cfg.params.scenario:
        cfg = dataclasses.replace(cfg, params=dataclasses.replace(cfg.params, scenario=scenario))
    return cfg


def _flight_mode(text: str) -> FlightMode:
    try:
        return FlightMode(text)
    except ValueError:
        choices = ", ".join(m.value for m in FlightMode)
        raise ValueError(f"flight = {text!r}: must be one of {choices}") from None


def check_render_mode(render_mode: str | None) -> None:
    if render_mode is not None:
        raise ValueError(f"render_mode = {render_mode!r}: this environment does not render (use None)")


def agent_names(layout: Layout) -> tuple[list[str], list[str]]:
    return [f"ue_{k}" for k in range(layout.num_ues)], [f"uav_{m}" for m in range(layout.num_uavs)]


def observation_box(dim: int, params: SystemParams) -> gym_spaces.Box:
    """Every component is a flag, a share, a size over D_max, a velocity over v_max or a position over X.

    Positions bound the rest: a UAV starts inside [0, X]^2 and cannot get further than its flight over an
    episode; half again of v_max and 100 m cover the autopilot's overshoot and the filter's error.
    """
    reach = (1.5 * params.flight.speed_max_mps * params.scenario.num_slots * params.scenario.slot_s + 100.0) / (
        params.region_size_m
    )
    reach = max(reach, 2.0)
    return gym_spaces.Box(low=-reach, high=1.0 + reach, shape=(dim,), dtype=np.float32)


def action_box(dim: int) -> gym_spaces.Box:
    return gym_spaces.Box(low=0.0, high=1.0, shape=(dim,), dtype=np.float32)


def _plain(value: Any) -> Any:
    """numpy scalars -> Python scalars so infos compare and serialise plainly."""
    if isinstance(value, np.generic):
        return value.item()
    return value


def agent_infos(info: SlotInfo, episode: EpisodeSummary | None, layout: Layout) -> dict[str, dict]:
    """Per-agent info dicts of world 0: UE keys without the "ue_" prefix, UAV keys without "uav_"."""
    world = info.world(0)
    ue_keys = [key for key in world if key.startswith("ue_")]
    uav_keys = [key for key in world if key.startswith("uav_")]
    out: dict[str, dict] = {}
    summary = episode.world(0) if episode is not None else None
    for k in range(layout.num_ues):
        out[f"ue_{k}"] = {key[3:]: _plain(world[key][k]) for key in ue_keys}
    for m in range(layout.num_uavs):
        out[f"uav_{m}"] = {key[4:]: _plain(world[key][m]) for key in uav_keys}
    if summary is not None:
        for agent_info in out.values():
            agent_info["episode"] = dict(summary)
    return out


class MecView:
    """What both PettingZoo views are made of: a B = 1 core, the agents, their spaces, the checks.

    Mixed in before AECEnv / ParallelEnv, so that its methods are the ones PettingZoo calls.
    """

    def __init__(
        self,
        *,
        config: EnvConfig | None = None,
        flight: FlightMode | str | None = None,
        num_ues: int | None = None,
        num_uavs: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        check_render_mode(render_mode)
        self.render_mode = render_mode
        self.core = MecCore(build_config(config, flight, num_ues, num_uavs), num_worlds=1)
        self.layout = self.core.layout
        self._ues, self._uavs = agent_names(self.layout)
        self.possible_agents = self._ues + self._uavs
        self.agents: list[str] = []
        self._index = {name: i for i, name in enumerate(self._ues)} | {name: i for i, name in enumerate(self._uavs)}
        self.last_result: StepResult | None = None

    @functools.cache  # noqa: B019 -- PettingZoo wants the same space object per agent
    def observation_space(self, agent: str) -> gym_spaces.Box:
        dim = self.layout.ue_obs_dim if agent.startswith("ue_") else self.layout.uav_obs_dim
        return observation_box(dim, self.core.params)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> gym_spaces.Box:
        dim = self.layout.ue_action_dim if agent.startswith("ue_") else self.layout.uav_action_dim
        return action_box(dim)

    def state(self) -> np.ndarray:
        return self.core.state()[0]

    def _checked(self, agent: str, action: Any) -> np.ndarray:
        """The action as float64, or a ValueError naming the agent (None, wrong shape, NaN or inf)."""
        if action is None:
            raise ValueError(f"{agent}: action is None but the agent is alive")
        a = np.asarray(action, dtype=np.float64)
        expected = self.action_space(agent).shape
        if a.shape != expected:
            raise ValueError(f"{agent}: action must have shape {expected}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{agent}: action holds NaN or infinity: {a}")
        return a

    def render(self) -> None:
        return None

    def close(self) -> None:
        self.core.close()
