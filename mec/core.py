"""The batched core of the environment: B worlds of K UEs and M UAVs stepped together.

One slot follows the paper's Algorithm 1:

1. ``ue_observations()``; ``act_ues(actions)``: every UE picks a UAV and a partition.
2. ``uav_observations()`` (now showing this slot's UE decisions); ``act_uavs(actions)``: every UAV
   picks an acceleration command and a CPU share and split. That call finishes the slot:
3. the MEC outcome from the positions at the slot's start (estimated CSI from the UAV positions the
   ground knows, the realised channel from the true ones plus the drawn error),
4. the fleet flies the slot (``uavflight.Fleet``: the paper's kinematics, or the whole ruckig ->
   MAVLink -> vehicle -> telemetry -> filter chain),
5. rewards, infos, and the next slot's tasks and channel.

Episodes truncate after N slots, in every world at once. The PettingZoo environments (mec.env_aec,
mec.env_parallel) are B = 1 views of this class; the trainer drives it directly with B worlds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from mec import spaces
from mec.channel import ChannelState, draw_channel_state
from mec.episode_stats import EpisodeSummary, EpisodeTotals, SlotInfo, build_slot_info
from mec.outcome import SlotDecisions, evaluate_slot
from mec.params import SystemParams
from mec.rewards import compute_rewards
from mec.scenario import draw_positions
from mec.tasks import TaskBatch, draw_tasks
from uavflight.checks import require_int_at_least
from uavflight.fleet import Fleet, FleetConfig, FlightMode
from uavflight.tlog import TlogWriter


@dataclass(frozen=True)
class EnvConfig:
    """Everything an environment is made of: the system's parameters and the flight chain's."""

    params: SystemParams = field(default_factory=SystemParams)
    fleet: FleetConfig = field(default_factory=FleetConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.params, SystemParams):
            raise ValueError(f"EnvConfig.params must be a SystemParams, got {self.params!r}")
        if not isinstance(self.fleet, FleetConfig):
            raise ValueError(f"EnvConfig.fleet must be a FleetConfig, got {self.fleet!r}")

    @property
    def flight(self) -> FlightMode:
        return self.fleet.mode


class Phase(Enum):
    """Whose turn it is within the slot."""

    UES = "ues"
    UAVS = "uavs"
    DONE = "done"


@dataclass(frozen=True)
class StepResult:
    """What one slot returns: rewards (B, K) and (B, M), the slot's figures, and at truncation the summary."""

    ue_reward: NDArray[np.float64]
    uav_reward: NDArray[np.float64]
    truncated: bool
    info: SlotInfo
    episode: EpisodeSummary | None


class NonFiniteActionError(ValueError):
    """An action holds NaN or infinity; the message names the agent."""


def check_and_clip(actions: NDArray, shape: tuple[int, ...], who: str) -> tuple[NDArray, NDArray]:
    """Refuse non-finite actions naming the agent; clip the rest into [0, 1], counting per agent.

    actions: (B, n_agents, dim). Returns (clipped float64 copy, components clipped per agent (B, n_agents)).
    who: "ue" or "uav", used in the error message.
    """
    a = np.asarray(actions, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{who} actions must have shape {shape}, got {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        world, agent, comp = np.argwhere(bad)[0]
        raise NonFiniteActionError(
            f"{who}_{agent} (world {world}) gave a non-finite action: component {comp} = {a[world, agent, comp]}"
        )
    clipped = np.clip(a, 0.0, 1.0)
    return clipped, (clipped != a).sum(axis=-1)


class MecCore:
    """B worlds of the paper's multi-agent MDP (see the module docstring for the order of a slot)."""

    def __init__(
        self, config: EnvConfig | None = None, num_worlds: int = 1, *, recorder: TlogWriter | None = None
    ) -> None:
        self.config = config if config is not None else EnvConfig()
        self.num_worlds = num_worlds
        require_int_at_least(self, "num_worlds", 1)
        self.params = self.config.params
        self.layout = spaces.Layout.of(self.params)
        p = self.params
        self.fleet = Fleet(
            num_worlds,
            p.num_uavs,
            limits=p.flight,
            slot_s=p.scenario.slot_s,
            power=p.power,
            config=self.config.fleet,
            recorder=recorder,
        )
        self._totals = EpisodeTotals(p, num_worlds)
        self.phase = Phase.DONE
        self.slot = 0

    # -- episode ---------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Start an episode: draw UEs, UAV starts, the first tasks and channel. Same seed, same episode."""
        mec_seed, fleet_seed = np.random.SeedSequence(seed).spawn(2)
        self.rng = np.random.default_rng(mec_seed)
        b, k = self.num_worlds, self.params.num_ues
        self.ue_xy_m, uav_xy_m = draw_positions(self.rng, b, self.params)
        self.fleet.reset(uav_xy_m, seed=fleet_seed)
        self.slot = 0
        self.association = np.full((b, k), -1, dtype=np.int64)
        self.rho = np.zeros((b, k))
        self._ue_clipped = np.zeros((b, k), dtype=np.int64)
        self._totals.reset()
        self._begin_slot()

    def _begin_slot(self) -> None:
        self.tasks: TaskBatch = draw_tasks(self.rng, self.num_worlds, self.params)
        known = self.fleet.known_xy_m()
        true = self.fleet.true_xy_m()
        self.channel: ChannelState = draw_channel_state(self.params, self.ue_xy_m, known, true, self.rng)
        self.phase = Phase.UES

    # -- observations ----------------------------------------------------------------------------------
    def ue_observations(self) -> NDArray[np.float32]:
        """(B, K, ue_obs_dim)."""
        return spaces.ue_observations(self.params, self.ue_xy_m, self.fleet.known_xy_m(), self.tasks)

    def uav_observations(self) -> NDArray[np.float32]:
        """(B, M, uav_obs_dim): with this slot's UE decisions once act_ues ran, else the previous slot's."""
        blocks = spaces.ue_blocks(self.params, self.ue_xy_m, self.tasks, self.association, self.rho)
        return spaces.uav_observations(self.params, self.fleet.known_xy_m(), self.fleet.known_vel_xy_mps(), blocks)

    def state(self) -> NDArray[np.float32]:
        """(B, state_dim): the global state for the centralised critics (true UAV states)."""
        return spaces.global_state(
            self.params,
            self.ue_xy_m,
            self.tasks,
            self.association,
            self.rho,
            self.fleet.true_xy_m(),
            self.fleet.true_vel_xy_mps(),
            self.slot,
        )

    # -- actions ---------------------------------------------------------------------------------------
    def act_ues(self, actions: NDArray) -> None:
        """actions: (B, K, M + 1) in [0, 1] (clipped and counted if outside; NaN or inf raise)."""
        self._require(Phase.UES)
        b, k = self.num_worlds, self.params.num_ues
        clipped, self._ue_clipped = check_and_clip(actions, (b, k, self.layout.ue_action_dim), "ue")
        self.association, self.rho = spaces.ue_actions_to_decisions(self.params, clipped)
        self.phase = Phase.UAVS

    def act_uavs(self, actions: NDArray) -> StepResult:
        """actions: (B, M, 3 + K) in [0, 1]. Finishes the slot and returns its result."""
        self._require(Phase.UAVS)
        p = self.params
        b, m = self.num_worlds, p.num_uavs
        clipped, uav_clipped = check_and_clip(actions, (b, m, self.layout.uav_action_dim), "uav")
        accel_xy, share, split = spaces.uav_actions_to_commands(p, clipped)
        decisions = SlotDecisions(self.association, self.rho, share, split)
        # The fleet flies (in worker processes, when it has them) while the slot's MEC outcome, which
        # depends only on the positions at the slot's start, is computed here.
        self.fleet.begin_step(accel_xy)
        try:
            outcome = evaluate_slot(p, self.ue_xy_m, self.channel, self.tasks, decisions)
        finally:
            flight = self.fleet.finish_step()
        end_xy = flight.pos_xyz_m[..., :2]
        terms = compute_rewards(p, outcome, decisions, self.ue_xy_m, end_xy, flight.energy_fly_j)
        info = build_slot_info(
            p,
            outcome,
            terms,
            self.association,
            self.rho,
            flight.energy_fly_j,
            flight.tracking_error_max_m,
            np.linalg.norm(flight.pos_est_xyz_m[..., :2] - end_xy, axis=-1),
            end_xy,
            self._ue_clipped,
            uav_clipped,
        )
        self._totals.add(info)
        self.last_flight = flight
        self.slot += 1
        truncated = self.slot >= p.scenario.num_slots
        episode = self._totals.summary() if truncated else None
        if truncated:
            self.phase = Phase.DONE
        else:
            self._begin_slot()
        return StepResult(terms.ue_reward, terms.uav_reward, truncated, info, episode)

    def close(self) -> None:
        """Stop the fleet's worker processes, if it has any."""
        self.fleet.close()

    def _require(self, phase: Phase) -> None:
        if self.phase is Phase.DONE:
            raise RuntimeError("the episode is over (or not started): call reset() first")
        if self.phase is not phase:
            raise RuntimeError(f"it is the {self.phase.value}' turn, not the {phase.value}'")
