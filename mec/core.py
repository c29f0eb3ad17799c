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

With many worlds a worker thread prepares each slot while the one before it runs (its randoms, its
channels, the decision-free parts of its observations; see MecCore), which changes no number.
"""

from __future__ import annotations

import ctypes
import dataclasses
import os
import platform
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from enum import Enum
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from mec import spaces
from mec.action_codec import ActionCodec
from mec.channel import ChannelDraws, ChannelState, channel_state_from_draws
from mec.episode_stats import EpisodeSummary, EpisodeTotals, SlotInfo, build_slot_info
from mec.outcome import SlotDecisions, evaluate_slot
from mec.params import SystemParams
from mec.partition import PartitionRule, planned_partition
from mec.rewards import compute_rewards
from mec.scenario import draw_positions
from mec.streams import WorldRngs, fill_normal, fill_uniform, fleet_seeds, mec_generators
from mec.tasks import TaskBatch, tasks_from_uniforms
from uavflight.checks import require_enum, require_int_at_least
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.fleet.fleet import Fleet
from uavflight.mavlink.tlog import TlogWriter
from uavflight.streams import world_seeds

T = TypeVar("T")


@dataclass(frozen=True)
class EnvConfig:
    """Everything an environment is made of: the system's parameters and the flight chain's."""

    params: SystemParams = field(default_factory=SystemParams)
    fleet: FleetConfig = field(default_factory=FleetConfig)
    # Who sets rho: the UEs' actions (the paper's agents), or the convex step (the DRL+CVX benchmark).
    partition: PartitionRule = PartitionRule.LEARNED

    def __post_init__(self) -> None:
        if not isinstance(self.params, SystemParams):
            raise ValueError(f"EnvConfig.params must be a SystemParams, got {self.params!r}")
        if not isinstance(self.fleet, FleetConfig):
            raise ValueError(f"EnvConfig.fleet must be a FleetConfig, got {self.fleet!r}")
        require_enum(self, "partition", PartitionRule)

    @property
    def flight(self) -> FlightMode:
        return self.fleet.mode

    def with_flight(self, mode: FlightMode) -> EnvConfig:
        """This environment flown in another flight mode (everything else the same)."""
        return dataclasses.replace(self, fleet=dataclasses.replace(self.fleet, mode=mode))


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


#: Standard normals per slot (2 B K M A) from which a worker thread prepares the slot ahead while this
#: one runs (see MecCore). numpy releases the GIL while it fills arrays and runs its large loops, so the
#: two threads use two cores; below this size the hand-overs and the threads' contention cost what the
#: overlap saves (measured on the 2-core development machine: even at B = 24 worlds of 20 UEs and 5
#: UAVs, 6 % faster at B = 32, twice as fast at B = 256).
WORKER_THREAD_MIN_NORMALS = 16384


#: glibc's mallopt parameters (malloc.h) and the values set by _keep_freed_memory: allocations up to
#: 32 MiB (glibc's largest mmap threshold) come from the heap, which keeps up to 256 MiB of free memory.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD_BYTES, _TRIM_THRESHOLD_BYTES = 32 << 20, 256 << 20
_malloc_tuned = False


def _keep_freed_memory() -> None:
    """Ask glibc's malloc to keep freed memory for reuse instead of handing it back to the kernel.

    A slot of 256 worlds allocates and frees some 30 MB in arrays of a megabyte or so. Under glibc's
    adaptive defaults much of it goes back to the kernel at each free and returns as page faults at the
    next slot: about 1,500 faults a slot, 15 % of a step's time on the 2-core development machine.
    Fixed thresholds keep it in the heap (the process holds its peak, some 100 MB). Done once per
    process, on glibc only, and not where MALLOC_TRIM_THRESHOLD_, MALLOC_MMAP_THRESHOLD_ or
    GLIBC_TUNABLES already choose.
    """
    global _malloc_tuned
    if _malloc_tuned:
        return
    _malloc_tuned = True
    chosen = ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_", "GLIBC_TUNABLES")
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc" or any(v in os.environ for v in chosen):
        return
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    # The mmap threshold first: setting either turns glibc's adaptation off, so both are set.
    mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES)
    mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES)


@dataclass(frozen=True)
class SlotDraws:
    """Everything random in one slot: its tasks and its channels' randoms (draw_slot)."""

    tasks: TaskBatch
    channel: ChannelDraws


def draw_slot(rng: WorldRngs, num_worlds: int, params: SystemParams) -> SlotDraws:
    """One slot's randoms for num_worlds worlds (rng: each world's own generator, or one for all).

    Two draws a world: its 2 K M A 2 normals (the fading's, then the CSI errors' directions: mec.channel.
    ChannelDraws) and its 3 K + K M uniforms (the tasks', mec.tasks.tasks_from_uniforms, then the errors'
    radii). The worker thread draws slot after slot while the core runs; each draw hands the GIL over and
    back, and four draws a world (tasks and the three channel arrays apart) cost 7 % at B = 256.
    """
    b, k, m = num_worlds, params.num_ues, params.num_uavs
    normals = fill_normal(rng, np.empty((b, 2, k, m, params.channel.num_antennas, 2)))
    uniforms = fill_uniform(rng, np.empty((b, 3 * k + k * m)))
    tasks = tasks_from_uniforms(params, uniforms[:, : 3 * k].reshape(b, 3, k))
    return SlotDraws(tasks, ChannelDraws(normals[:, 0], normals[:, 1], uniforms[:, 3 * k :].reshape(b, k, m)))


@dataclass(frozen=True)
class UavStates:
    """The UAV states of a slot's start, (B, M, 2) each: what the ground knows, and the truth."""

    known_xy_m: NDArray[np.float64]
    known_vel_xy_mps: NDArray[np.float64]
    true_xy_m: NDArray[np.float64]
    true_vel_xy_mps: NDArray[np.float64]


@dataclass(frozen=True)
class SlotStart:
    """What a slot's start fixes before anyone acts: its channels and the decision-free observations.

    ue_obs (B, K, ue_obs_dim) is the UEs' observation whole; state_base (B, state_dim) and uav_obs_base
    (B, M, uav_obs_dim) with ue_block_rows (B K, 5 + Z) wait for the decisions (spaces.with_decisions,
    spaces.with_ue_blocks). None of them is handed out: the core returns copies.
    """

    channel: ChannelState
    ue_obs: NDArray[np.float32]
    state_base: NDArray[np.float32]
    uav_obs_base: NDArray[np.float32]
    ue_block_rows: NDArray[np.float32]


def prepare_slot(
    params: SystemParams,
    slot: int,
    observations: spaces.EpisodeObservations,
    ue_xy_m: NDArray,
    uavs: UavStates,
    draws: SlotDraws,
) -> SlotStart:
    """The slot's channels from its randoms and the UAV positions, and its observations' fixed parts
    (observations: the episode's builder, for the UEs at ue_xy_m)."""
    channel = channel_state_from_draws(params, ue_xy_m, uavs.known_xy_m, uavs.true_xy_m, draws.channel)
    # The per-UAV layouts the slot's evaluation reads, made now (in the worker thread, for the core).
    channel.h_hat_by_uav  # noqa: B018
    channel.eps_by_uav  # noqa: B018
    return SlotStart(
        channel=channel,
        ue_obs=observations.ue_observations(uavs.known_xy_m, draws.tasks),
        state_base=observations.state_base(draws.tasks, uavs.true_xy_m, uavs.true_vel_xy_mps, slot),
        uav_obs_base=observations.uav_observation_base(uavs.known_xy_m, uavs.known_vel_xy_mps),
        ue_block_rows=observations.ue_block_rows(draws.tasks),
    )


class _Done(Generic[T]):
    """A value computed on the spot, read like a Future's (the core without a worker thread)."""

    __slots__ = ("value",)

    def __init__(self, value: T) -> None:
        self.value = value

    def result(self) -> T:
        return self.value


def _prepare_after(
    params: SystemParams,
    slot: int,
    observations: spaces.EpisodeObservations,
    ue_xy_m: NDArray,
    uavs: UavStates,
    draws: Future[SlotDraws] | _Done[SlotDraws],
) -> SlotStart:
    # Runs after the job that draws `draws` (one worker, first in first out), so this never waits.
    return prepare_slot(params, slot, observations, ue_xy_m, uavs, draws.result())


def _estimate_error_m(pos_est_xyz_m: NDArray, end_xy_m: NDArray) -> NDArray[np.float64]:
    """(B, M) horizontal distance of the estimate from the truth (np.linalg.norm's numbers, fewer calls)."""
    dx = pos_est_xyz_m[..., 0] - end_xy_m[..., 0]
    dy = pos_est_xyz_m[..., 1] - end_xy_m[..., 1]
    return np.sqrt(dx * dx + dy * dy)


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
    if not np.isfinite(a).all():
        world, agent, comp = np.argwhere(~np.isfinite(a))[0]
        raise NonFiniteActionError(
            f"{who}_{agent} (world {world}) gave a non-finite action: component {comp} = {a[world, agent, comp]}"
        )
    clipped = np.clip(a, 0.0, 1.0)
    return clipped, (clipped != a).sum(axis=-1)


class MecCore:
    """B worlds of the paper's multi-agent MDP (see the module docstring for the order of a slot).

    With enough worlds (WORKER_THREAD_MIN_NORMALS) a worker thread works a slot ahead: while slot n
    runs it draws slot n + 1's tasks and channel randoms (nothing but the streams decide them), and once
    slot n is flown it builds slot n + 1's channels and the decision-free parts of its observations
    while slot n's outcome is evaluated here. One worker takes every draw in the streams' order and
    nothing else draws from self.rngs (each world's own generator) within an episode, so the numbers are
    those of doing it all in line (as the core does below that size).
    """

    def __init__(
        self, config: EnvConfig | None = None, num_worlds: int = 1, *, recorder: TlogWriter | None = None
    ) -> None:
        self.config = config if config is not None else EnvConfig()
        self.num_worlds = num_worlds
        require_int_at_least(self, "num_worlds", 1)
        self.params = self.config.params
        self.layout = spaces.Layout.of(self.params)
        self.codec = ActionCodec.of(self.params)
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
        normals = 2 * num_worlds * p.num_ues * p.num_uavs * p.channel.num_antennas
        self._pool = None
        if normals >= WORKER_THREAD_MIN_NORMALS:
            self._pool = ThreadPoolExecutor(1, "mec-core")
            _keep_freed_memory()
        self._draws: Future[SlotDraws] | _Done[SlotDraws] | None = None  # the next slot's, drawn ahead
        self._start: Future[SlotStart] | _Done[SlotStart] | None = None  # this slot's
        # A flight in this process (IDEAL, or the RUCKIG chain without worker processes) overlaps with nothing:
        # finishing it at once lets the worker thread prepare the next slot while this slot's outcome is
        # evaluated. Worker processes fly while it is evaluated instead.
        self._flight_done_at_begin = self.fleet.flies_in_process

    # -- episode ---------------------------------------------------------------------------------------
    def reset(self, seed: int | Sequence[np.random.SeedSequence] | None = None) -> None:
        """Start an episode: draw UEs, UAV starts, the first tasks and channel. Same seed, same episode.

        seed: the run's seed, world i of the batch drawing from world_seed_sequences(seed, B)[i] (its own
        streams, the same whatever B: uavflight.streams, mec.streams), None for fresh entropy; or one
        SeedSequence per world, so that world_seed_sequences(seed, 8)[3:4] replays world 3 of a batch of 8
        alone (B = 1).
        """
        self._settle()
        b, k = self.num_worlds, self.params.num_ues
        worlds = world_seeds(seed, b)
        self.rngs = mec_generators(worlds)
        self.ue_xy_m, uav_xy_m = draw_positions(self.rngs, b, self.params)
        self._observations = spaces.EpisodeObservations(self.params, self.ue_xy_m)
        self.fleet.reset(uav_xy_m, seed=fleet_seeds(worlds))
        self.slot = 0
        self.association = np.full((b, k), -1, dtype=np.int64)
        self.rho = np.zeros((b, k))
        self._ue_clipped = np.zeros((b, k), dtype=np.int64)
        self._totals.reset()
        self._draws = self._run(draw_slot, self.rngs, b, self.params)
        self._prepare(0, self._draws)
        self._begin_slot()

    @property
    def channel(self) -> ChannelState:
        """This slot's channels (estimated, realised, the error radii); waits for the worker's build."""
        if self._start is None:
            raise RuntimeError("no episode yet: call reset() first")
        return self._start.result().channel

    def _run(self, fn: Callable[..., T], *args: object) -> Future[T] | _Done[T]:
        """fn(*args) in the worker thread (in order with the earlier jobs), or now without one."""
        if self._pool is None:
            return _Done(fn(*args))
        return self._pool.submit(fn, *args)

    def _prepare(self, slot: int, draws: Future[SlotDraws] | _Done[SlotDraws]) -> None:
        """Start preparing slot `slot`, which begins at the fleet's current state, from its randoms."""
        f = self.fleet
        uavs = UavStates(f.known_xy_m(), f.known_vel_xy_mps(), f.true_xy_m(), f.true_vel_xy_mps())
        self._start = self._run(_prepare_after, self.params, slot, self._observations, self.ue_xy_m, uavs, draws)

    def _begin_slot(self) -> None:
        """Slot self.slot: its tasks now; the next slot's randoms are drawn ahead while it runs."""
        assert self._draws is not None
        self.tasks: TaskBatch = self._draws.result().tasks
        more = self.slot + 1 < self.params.scenario.num_slots
        self._draws = self._run(draw_slot, self.rngs, self.num_worlds, self.params) if more else None
        self.phase = Phase.UES

    def _settle(self) -> None:
        """Wait for the worker's jobs (their results, or errors, belong to the episode being left)."""
        wait([j for j in (self._draws, self._start) if isinstance(j, Future)])

    # -- observations ----------------------------------------------------------------------------------
    def ue_observations(self) -> NDArray[np.float32]:
        """(B, K, ue_obs_dim)."""
        if self.phase is Phase.DONE:
            return spaces.ue_observations(self.params, self.ue_xy_m, self.fleet.known_xy_m(), self.tasks)
        return self._slot_start().ue_obs.copy()

    def uav_observations(self) -> NDArray[np.float32]:
        """(B, M, uav_obs_dim): with this slot's UE decisions once act_ues ran, else the previous slot's."""
        p = self.params
        if self.phase is Phase.DONE:
            blocks = spaces.ue_blocks(p, self.ue_xy_m, self.tasks, self.association, self.rho)
            return spaces.uav_observations(p, self.fleet.known_xy_m(), self.fleet.known_vel_xy_mps(), blocks)
        start = self._slot_start()
        return spaces.with_ue_blocks(p, start.uav_obs_base, start.ue_block_rows, self.association, self.rho)

    def state(self) -> NDArray[np.float32]:
        """(B, state_dim): the global state for the centralised critics (true UAV states)."""
        if self.phase is Phase.DONE:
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
        return spaces.with_decisions(self.params, self._slot_start().state_base, self.association, self.rho)

    def _slot_start(self) -> SlotStart:
        assert self._start is not None
        return self._start.result()

    # -- actions ---------------------------------------------------------------------------------------
    def act_ues(self, actions: NDArray) -> None:
        """actions: (B, K, M + 1) in [0, 1] (clipped and counted if outside; NaN or inf raise).

        With the convex partition (EnvConfig.partition) the rho component is ignored: the UAVs observe the
        convex step's rho with every UAV at its full CPU split equally (the heuristic's plan), and the slot
        is played with the convex step's rho on the CPU the UAVs then give (act_uavs).
        """
        self._require(Phase.UES)
        b, k = self.num_worlds, self.params.num_ues
        clipped, self._ue_clipped = check_and_clip(actions, (b, k, self.layout.ue_action_dim), "ue")
        decisions = self.codec.decode_ue(clipped)
        self.association, self.rho = decisions.association, decisions.rho
        if self.config.partition is PartitionRule.CONVEX:
            m = self.params.num_uavs
            self.rho = self._convex_rho(np.ones((b, m)), np.ones((b, m, k)))
        self.phase = Phase.UAVS

    def _convex_rho(self, cpu_share: NDArray, cpu_split: NDArray) -> NDArray[np.float64]:
        """The convex step's rho for this slot's association and the given CPU (mec.partition)."""
        return planned_partition(self.params, self.channel, self.tasks, self.association, cpu_share, cpu_split)

    def act_uavs(self, actions: NDArray) -> StepResult:
        """actions: (B, M, 3 + K) in [0, 1]. Finishes the slot and returns its result."""
        self._require(Phase.UAVS)
        p = self.params
        b, m = self.num_worlds, p.num_uavs
        clipped, uav_clipped = check_and_clip(actions, (b, m, self.layout.uav_action_dim), "uav")
        commands = self.codec.decode_uav(clipped)
        accel_xy = commands.accel_xy_mps2
        if self.config.partition is PartitionRule.CONVEX:
            self.rho = self._convex_rho(commands.cpu_share, commands.cpu_split)
        decisions = SlotDecisions(self.association, self.rho, commands.cpu_share, commands.cpu_split)
        channel = self.channel
        next_draws = self._draws  # None in the episode's last slot
        # The fleet flies (in worker processes, when it has them) while the slot's MEC outcome, which
        # depends only on the positions at the slot's start, is computed here.
        self.fleet.begin_step(accel_xy)
        flight = None
        try:
            if self._flight_done_at_begin:
                flight = self.fleet.finish_step()
                if next_draws is not None:
                    self._prepare(self.slot + 1, next_draws)
            outcome = evaluate_slot(p, self.ue_xy_m, channel, self.tasks, decisions)
        finally:
            if flight is None:
                flight = self.fleet.finish_step()
        if next_draws is not None and not self._flight_done_at_begin:
            self._prepare(self.slot + 1, next_draws)
        end_xy = flight.pos_xyz_m[..., :2]
        # P_o and P_c score where the commands as given would have led: the geofence and the separation
        # guard change the flight, not what the agents are judged on (docs/model.md decisions 6 and 18).
        terms = compute_rewards(
            p,
            outcome,
            decisions,
            self.ue_xy_m,
            end_xy,
            flight.energy_fly_j,
            intended_xy_m=flight.intended_xy_m,
            collision_xy_m=flight.unguarded_xy_m,
        )
        info = build_slot_info(
            p,
            outcome,
            terms,
            self.association,
            self.rho,
            flight.energy_fly_j,
            flight.tracking_error_max_m,
            _estimate_error_m(flight.pos_est_xyz_m, end_xy),
            end_xy,
            self._ue_clipped,
            uav_clipped,
            flight.fenced,
            flight.deconflicted,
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
        """Stop the fleet's worker processes, if it has any, and the core's worker thread."""
        self._settle()
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        self.fleet.close()

    def _require(self, phase: Phase) -> None:
        if self.phase is Phase.DONE:
            raise RuntimeError("the episode is over (or not started): call reset() first")
        if self.phase is not phase:
            raise RuntimeError(f"it is the {self.phase.value}' turn, not the {phase.value}'")
