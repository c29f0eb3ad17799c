"""What the paper's rewards prefer, by brute force: every agent's best response in each slot.

    python -m mec.best_response [--seed S] [--slots N] [--objective own|team] [--penalty hinge|ceiling]
                                [--placement start|centroids] [--ues K] [--uavs M] [--config FILE]
                                [--set PATH=VALUE] [--json]

(the scenario flags, --config and --set are those of mec.cli; they reach env.params, and --penalty is
--set env.params.reward.penalty_shape)

The question it answers: does a policy that maximised the rewards of docs/model.md meet more deadlines than
the heuristic of mec.heuristic? Training on those rewards heads for their best responses, so these show
where a perfect learner of them would land. The world is mec.inspect's (same seed, same draws, the UAVs
hovering, flight energy P(0) * slot), with the UAVs at their drawn starts (``Placement.START``, where the
heuristic baseline hovers) or moved first to the centroids of the UEs nearest to them by Lloyd's
iteration (``Placement.CENTROIDS``, where the UAV reward's centroid term pulls them). Each agent here knows
everything of the slot, the realised channels and the other agents' decisions included, which no policy
does. Per slot, starting from the heuristic's decisions:

  heuristic    mec.heuristic (nearest UAV, full CPU split equally, the convex partition).
  ue_best      every UE in turn picks the (UAV, rho) maximising its reward (``Objective.OWN``: its own
               UE reward, what MAPPO's per-agent advantages follow; ``Objective.TEAM``: the mean UE
               reward) over every UAV x a grid of rho, the others fixed and the whole slot recomputed
               (interference, beamformers, the UAVs' shared bills); sweeps until no UE changes or
               ``max_sweeps`` (best-response sweeps can cycle: the cap ends those). The UAVs keep the
               heuristic's full CPU.
  ue_uav_best  from ue_best, every UAV picks the CPU share on a grid that maximises its UAV reward
               (exact per UAV: its reward depends on its own share only), then the UEs sweep again.

Each row reports, over every UE-slot (or UAV-slot): deadline met in the worst case and as realised, the
mean UE and UAV rewards, the weighted energy E_total of the episode (J) and its UE and UAV parts, the share
of UEs offloading, the mean rho, the share associated with their nearest UAV, the mean CPU share.

``run_best_response_in_worlds`` plays the same rows in the worlds of an evaluation (those a MecCore plays
after reset(seed)), which rl.score's reference R_ceiling needs. A candidate's SINRs are computed once per
distinct (association, transmitters): a UE's 1 + M x 21 candidates share M + 1 of them, which made the search
some three times faster than scoring each candidate whole (the same numbers, tested).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from mec.channel import (
    ChannelState,
    EstimatedCsi,
    associated_sinr_pair,
    channel_state_from_draws,
    draw_channel_state,
)
from mec.cli import (
    add_config_arguments,
    add_scenario_arguments,
    apply_scenario_arguments,
    apply_set_arguments,
    load_config,
    run_cli,
)
from mec.core import draw_slot
from mec.heuristic import heuristic_decisions, nearest_uav, served_centroids
from mec.outcome import SlotDecisions, SlotOutcome, evaluate_slot
from mec.params import PenaltyShape, SystemParams
from mec.rewards import RewardTerms, compute_rewards
from mec.scenario import draw_positions
from mec.streams import mec_generators
from mec.tasks import KnownTasks, TaskBatch, draw_tasks
from uavflight.checks import require_enum, require_int_at_least
from uavflight.energy import propulsion_power_w
from uavflight.streams import world_seeds

ROWS = ("heuristic", "ue_best", "ue_uav_best")

T = TypeVar("T")


class Objective(Enum):
    """What a UE's best response maximises."""

    OWN = "own"  # its own UE reward (each agent's return, as MAPPO's advantages are computed)
    TEAM = "team"  # the mean UE reward of its world


class Placement(Enum):
    """Where the UAVs hover while the slots are played."""

    START = "start"  # their drawn starts (mec.inspect's world, and the heuristic baseline's)
    CENTROIDS = "centroids"  # Lloyd's iteration on the UE positions from the starts (lloyd_placement)


@dataclass(frozen=True)
class BestResponseConfig:
    """The search: grids, sweeps, objective, and where the UAVs are."""

    objective: Objective = Objective.OWN
    placement: Placement = Placement.START
    rho_points: int = 21  # rho in {0, 0.05, ..., 1}
    share_points: int = 11  # CPU share in {0, 0.1, ..., 1}
    max_sweeps: int = 4

    def __post_init__(self) -> None:
        require_enum(self, "objective", Objective)
        require_enum(self, "placement", Placement)
        require_int_at_least(self, "rho_points", 2)
        require_int_at_least(self, "share_points", 2)
        require_int_at_least(self, "max_sweeps", 1)


@dataclass(frozen=True)
class SlotProblem:
    """One slot of B worlds (arrays with a leading axis of B; fly_j (B, M) the slot's flight energy).

    score(decisions) evaluates n candidate decisions per world (leading axis B n, world-major: rows
    b n .. b n + n - 1 are world b's) on n copies of each world at once; this module's study has B = 1.
    The slot is either the realised one (this module's study: the drawn channel and complexities) or
    the one a planner can know (``planned``).
    """

    params: SystemParams
    ue_xy_m: NDArray
    uav_xy_m: NDArray
    fly_j: NDArray
    channel: ChannelState
    tasks: TaskBatch

    @classmethod
    def planned(
        cls,
        params: SystemParams,
        ue_xy_m: NDArray,
        uav_xy_m: NDArray,
        fly_j: NDArray,
        csi: EstimatedCsi,
        tasks: KnownTasks,
    ) -> SlotProblem:
        """The slot as a planner knows it (B worlds): its own estimates stand in for what it cannot know.

        The channel's realised part is the estimate itself (h_true = h_hat: the centre of the error ball,
        the mean of the drawn error) and the true complexity is c_hat (the centre of [c_hat - eps_z,
        c_hat + eps_z]); the worst case is the real one (Gamma_wc over the error balls of eps_abs, c_wc).
        So score()'s worst-case delays are the robust plan's and its "realised" energies are the planned
        energies at the estimates. uav_xy_m: the UAV positions the ground knows (h_hat's).
        """
        channel = ChannelState(h_hat=csi.h_hat, h_true=csi.h_hat, eps_abs=csi.eps_abs)
        known = TaskBatch(
            size_bits=tasks.size_bits,
            type_idx=tasks.type_idx,
            complexity_hat_cpb=tasks.complexity_hat_cpb,
            complexity_true_cpb=tasks.complexity_hat_cpb,
            complexity_error_cpb=tasks.complexity_error_cpb,
        )
        return cls(params, ue_xy_m, uav_xy_m, fly_j, channel, known)

    def score(self, decisions: SlotDecisions) -> tuple[SlotOutcome, RewardTerms]:
        """The outcome and rewards of each of the B n candidates in decisions (n per world, world-major)."""
        worlds = self.ue_xy_m.shape[0]
        n, rest = divmod(decisions.rho.shape[0], worlds)
        if rest or n == 0:
            raise ValueError(
                f"decisions have {decisions.rho.shape[0]} rows: not n >= 1 candidates for each of {worlds} worlds"
            )
        ue, uav, fly = (np.repeat(x, n, axis=0) for x in (self.ue_xy_m, self.uav_xy_m, self.fly_j))
        channel, tasks = (_repeat_worlds(x, n) for x in (self.channel, self.tasks))
        outcome = evaluate_slot(self.params, ue, channel, tasks, decisions, sinr=self._sinr(decisions, n))
        return outcome, compute_rewards(self.params, outcome, decisions, ue, uav, fly)

    def _sinr(self, decisions: SlotDecisions, n: int) -> tuple[NDArray, NDArray]:
        """The (worst-case, realised) SINR pair (B n, K) of the candidates: the SINRs depend on the world, the
        association and who transmits (rho > 0), not on rho itself, so they are computed once for each distinct
        (world, association, transmitters) and shared (a UE's candidates differ in its own choice alone: at most
        M + 1 distinct of the 1 + M x rho grid; the share candidates of uav_best_shares, none). The numbers are
        associated_sinr_pair's on every row: each row's are computed as they would be alone."""
        assoc = np.asarray(decisions.association)
        transmitting = np.asarray(decisions.rho) > 0.0
        world = np.repeat(np.arange(self.ue_xy_m.shape[0]), n)
        key = np.ascontiguousarray(np.column_stack((world, assoc, transmitting)), dtype=np.int64)
        # Each row as one opaque value (its bytes): np.unique sorts those ten times faster than rows (axis=0).
        rows_as_bytes = key.view(np.dtype((np.void, key.itemsize * key.shape[1]))).reshape(-1)
        _, first, inverse = np.unique(rows_as_bytes, return_index=True, return_inverse=True)
        ch = self.channel
        rows = world[first]
        distinct = ChannelState(h_hat=ch.h_hat[rows], h_true=ch.h_true[rows], eps_abs=ch.eps_abs[rows])
        wc, real = associated_sinr_pair(distinct, transmitting[first], assoc[first], self.params)
        inverse = inverse.reshape(-1)
        return wc[inverse], real[inverse]


def _repeat_worlds(obj: T, n: int) -> T:
    """A copy of a dataclass of arrays (leading axis B) with each world repeated n times, world-major."""
    values = {}
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        values[f.name] = np.repeat(v, n, axis=0) if isinstance(v, np.ndarray) else v
    return type(obj)(**values)


#: How sweep_ue_choices ranks UE k's candidates: rank(trial, k) -> keys (B n, L) for the B n candidate slots
#: of trial (SlotDecisions with a leading axis B n, world-major: rows b n .. b n + n - 1 are world b's n
#: candidates, which differ from one another only in UE k's association and rho; the first of them is its
#: current choice). Keys are compared lexicographically, column 0 first; larger is better.
CandidateRanker = Callable[[SlotDecisions, int], NDArray]


def lexicographic_best(keys: NDArray) -> NDArray[np.int64]:
    """For each of the W rows of keys (W, n, L): the first of its n candidates whose keys are lexicographically
    the largest (column 0 first). With L = 1 it is np.argmax over the candidates. NaN is refused: it has no
    place in an order."""
    keys = np.asarray(keys, dtype=np.float64)
    if keys.ndim != 3 or 0 in keys.shape:
        raise ValueError(f"keys must be (W, n, L) with W, n, L >= 1, got shape {keys.shape}")
    if np.isnan(keys).any():
        raise ValueError("keys hold NaN: candidates cannot be ranked")
    alive = np.ones(keys.shape[:2], dtype=bool)
    for j in range(keys.shape[2]):
        column = np.where(alive, keys[:, :, j], -np.inf)
        alive &= column == column.max(axis=1, keepdims=True)  # never empty: the maximum is an alive value
    return np.argmax(alive, axis=1)


def lexicographically_greater(a: NDArray, b: NDArray) -> NDArray[np.bool_]:
    """Per row, whether key row a is strictly greater than b in the lexicographic order: (W,) from (W, L) each."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or a.shape != b.shape:
        raise ValueError(f"a and b must be (W, L) alike, got {a.shape} and {b.shape}")
    greater = np.zeros(a.shape[0], dtype=bool)
    decided = np.zeros(a.shape[0], dtype=bool)
    for j in range(a.shape[1]):
        greater |= ~decided & (a[:, j] > b[:, j])
        decided |= a[:, j] != b[:, j]
    return greater


def sweep_ue_choices(
    start: SlotDecisions, rho_grid: NDArray, max_sweeps: int, rank: CandidateRanker
) -> SlotDecisions:
    """Best-response sweeps over the UEs of B worlds (leading axis B), each UE against the others' choices.

    UE after UE, in index order, the candidates are its current choice first, then every UAV x rho_grid
    (UAV-major); rank scores them all, in every world, in one call, and in each world the UE moves only to
    a strictly better one (the first of the best: its current choice, else the lowest UAV and rho). So no
    move lowers what rank ranks, and a sweep that moves nobody in any world, or max_sweeps sweeps (best
    responses can cycle), ends the search. A world is searched as it would be alone: one whose sweep
    moved nobody stays where it is. The CPU share and split stay those of start; what rank does with
    them is its own.
    """
    b, m = start.uav_cpu_share.shape
    grid = np.asarray(rho_grid, dtype=np.float64)
    cand_uav = np.tile(np.concatenate(([0], np.repeat(np.arange(m), grid.size))), (b, 1))  # (B, n)
    cand_rho = np.tile(np.concatenate(([0.0], np.tile(grid, m))), (b, 1))
    n = cand_uav.shape[1]
    worlds = np.arange(b)
    association, rho = start.association.copy(), start.rho.copy()
    shares, splits = (np.repeat(x, n, axis=0) for x in (start.uav_cpu_share, start.uav_cpu_split))
    for _ in range(max_sweeps):
        changed = False
        for k in range(rho.shape[1]):
            cand_uav[:, 0], cand_rho[:, 0] = association[:, k], rho[:, k]
            trial_association, trial_rho = np.repeat(association, n, axis=0), np.repeat(rho, n, axis=0)
            trial_association[:, k] = cand_uav.ravel()
            trial_rho[:, k] = cand_rho.ravel()
            keys = np.asarray(rank(SlotDecisions(trial_association, trial_rho, shares, splits), k))
            if keys.ndim != 2 or keys.shape[0] != b * n:
                raise ValueError(f"rank must return keys of shape ({b * n}, L), got {keys.shape}")
            keys = keys.reshape(b, n, keys.shape[1])
            best = lexicographic_best(keys)
            move = lexicographically_greater(keys[worlds, best], keys[:, 0])
            if move.any():
                association[move, k] = cand_uav[move, best[move]]
                rho[move, k] = cand_rho[move, best[move]]
                changed = True
        if not changed:
            break
    return SlotDecisions(association, rho, start.uav_cpu_share, start.uav_cpu_split)


def ue_best_responses(slot: SlotProblem, start: SlotDecisions, config: BestResponseConfig) -> SlotDecisions:
    """Sweeps of every UE's best (UAV, rho) against the others (module docstring); CPU as in start.

    sweep_ue_choices over the rho grid of config, each candidate ranked by its UE reward
    (Objective.OWN) or the mean UE reward (Objective.TEAM) of slot.score: with TEAM no move lowers the
    mean UE reward, with OWN no move lowers the mover's own.
    """

    def rank(trial: SlotDecisions, k: int) -> NDArray:
        _, terms = slot.score(trial)
        score = terms.ue_reward[:, k] if config.objective is Objective.OWN else terms.ue_reward.mean(axis=1)
        return score[:, None]

    return sweep_ue_choices(start, np.linspace(0.0, 1.0, config.rho_points), config.max_sweeps, rank)


def uav_best_shares(slot: SlotProblem, decisions: SlotDecisions, config: BestResponseConfig) -> SlotDecisions:
    """Every UAV's CPU share on the grid that maximises its UAV reward, the UEs' decisions fixed.

    Exact per UAV at once: UAV m's reward depends on its own share only (its compute energy and its UEs'
    delays), so one batch that gives every UAV share s scores every UAV's choice of s; every world of the
    slot in the same batch (world-major candidates), each chosen as it would be alone.
    """
    grid = np.linspace(0.0, 1.0, config.share_points)
    n, m = grid.size, slot.params.num_uavs
    b = np.shape(decisions.association)[0]
    association, rho, split = (
        np.repeat(x, n, axis=0) for x in (decisions.association, decisions.rho, decisions.uav_cpu_split)
    )
    shares = np.tile(np.repeat(grid[:, None], m, axis=1), (b, 1))  # (B n, M): world b's candidate i at grid[i]
    _, terms = slot.score(SlotDecisions(association, rho, shares, split))
    share = grid[np.argmax(terms.uav_reward.reshape(b, n, m), axis=1)]  # (B, M)
    return SlotDecisions(decisions.association, decisions.rho, share, decisions.uav_cpu_split)


def lloyd_placement(ue_xy_m: NDArray, uav_xy_m: NDArray, max_iterations: int = 100) -> NDArray[np.float64]:
    """UAV positions (B, M, 2) after Lloyd's iteration from uav_xy_m: each UAV moves to the centroid of the
    UEs nearest to it (horizontally), until no UE changes UAV; a UAV nearest to no UE stays where it is."""
    uav = np.array(uav_xy_m, dtype=np.float64)
    previous = None
    for _ in range(max_iterations):
        nearest = nearest_uav(ue_xy_m, uav)
        if previous is not None and np.array_equal(nearest, previous):
            break
        centroid, counts = served_centroids(ue_xy_m, nearest, uav.shape[1])
        has = counts > 0
        uav[has] = centroid[has]
        previous = nearest
    return uav


def _row_figures(outcome: SlotOutcome, terms: RewardTerms, decisions: SlotDecisions, nearest: NDArray) -> dict:
    """One slot's per-agent figures of a row, (B, K) or (B, M) each."""
    return {
        "deadline_met_wc": outcome.deadline_met_wc,
        "deadline_met_real": outcome.deadline_met_real,
        "ue_reward": terms.ue_reward,
        "uav_reward": terms.uav_reward,
        "offloading": decisions.rho > 0,
        "rho": decisions.rho,
        "nearest": decisions.association == nearest,
        "cpu_share": np.asarray(decisions.uav_cpu_share, dtype=np.float64),
    }


def _check_config(config: BestResponseConfig | None) -> BestResponseConfig:
    config = BestResponseConfig() if config is None else config
    if not isinstance(config, BestResponseConfig):
        raise ValueError(f"config = {config!r}: must be a BestResponseConfig")
    return config


def _placed(ue_xy_m: NDArray, uav_xy_m: NDArray, config: BestResponseConfig) -> NDArray:
    """Where the UAVs hover (config.placement) from their drawn starts."""
    return lloyd_placement(ue_xy_m, uav_xy_m) if config.placement is Placement.CENTROIDS else uav_xy_m


def play_slots(
    params: SystemParams,
    ue_xy_m: NDArray,
    uav_xy_m: NDArray,
    slots: Iterable[tuple[TaskBatch, ChannelState]],
    config: BestResponseConfig,
    on_slot: Callable[[], None] | None = None,
) -> list[dict[str, dict[str, float]]]:
    """The three rows of the module docstring in B worlds, the UEs at ue_xy_m (B, K, 2) and the UAVs hovering
    at uav_xy_m (B, M, 2) (flight energy P(0) * slot), over the slots given (each its tasks and channels for
    the B worlds, drawn as the caller draws them); every world searched as it would be alone. on_slot, if
    given, is called after every slot (a progress count).

    Returns, per world, {row: {deadline_met_wc, deadline_met_real, ue_reward, uav_reward, weighted_energy_j,
    ue_energy_j, uav_energy_j, offloading_share, rho_mean, nearest_share, cpu_share_mean}} for row in ROWS:
    the shares and the rewards are means over the world's UE-slots (UAV-slots for uav_reward and
    cpu_share_mean); weighted_energy_j is E_total of its episode, ue_energy_j its E_l + E_o, uav_energy_j its
    E_u + E_fly (mec.episode_stats' names).
    """
    b = np.shape(ue_xy_m)[0]
    fly_j = np.full((b, params.num_uavs), float(propulsion_power_w(0.0, params.power)) * params.scenario.slot_s)
    nearest = nearest_uav(ue_xy_m, uav_xy_m)
    omega = params.reward.energy_weight
    parts: dict[str, list[dict]] = {row: [] for row in ROWS}
    energy, ue_energy, uav_energy = ({row: np.zeros(b) for row in ROWS} for _ in range(3))
    for tasks, channel in slots:
        slot = SlotProblem(params, ue_xy_m, uav_xy_m, fly_j, channel, tasks)
        heuristic = heuristic_decisions(params, ue_xy_m, uav_xy_m, channel, tasks)
        ue_best = ue_best_responses(slot, heuristic, config)
        both = ue_best_responses(slot, uav_best_shares(slot, ue_best, config), config)
        for row, decisions in zip(ROWS, (heuristic, ue_best, both), strict=True):
            outcome, terms = slot.score(decisions)
            parts[row].append(_row_figures(outcome, terms, decisions, nearest))
            ue_j = outcome.energy_local_j.sum(axis=1) + outcome.energy_offload_j.sum(axis=1)
            uav_j = outcome.energy_uav_compute_j.sum(axis=1) + fly_j.sum(axis=1)
            energy[row] += ue_j + omega * uav_j
            ue_energy[row] += ue_j
            uav_energy[row] += uav_j
        if on_slot is not None:
            on_slot()
    if not parts[ROWS[0]]:
        raise ValueError("slots: no slot to play")
    joined = {row: {key: np.concatenate([p[key] for p in parts[row]], axis=1) for key in parts[row][0]} for row in ROWS}
    return [
        {
            row: {
                "deadline_met_wc": float(joined[row]["deadline_met_wc"][w].mean()),
                "deadline_met_real": float(joined[row]["deadline_met_real"][w].mean()),
                "ue_reward": float(joined[row]["ue_reward"][w].mean()),
                "uav_reward": float(joined[row]["uav_reward"][w].mean()),
                "weighted_energy_j": float(energy[row][w]),
                "ue_energy_j": float(ue_energy[row][w]),
                "uav_energy_j": float(uav_energy[row][w]),
                "offloading_share": float(joined[row]["offloading"][w].mean()),
                "rho_mean": float(joined[row]["rho"][w].mean()),
                "nearest_share": float(joined[row]["nearest"][w].mean()),
                "cpu_share_mean": float(joined[row]["cpu_share"][w].mean()),
            }
            for row in ROWS
        }
        for w in range(b)
    ]


def run_best_response(params: SystemParams, seed: int, config: BestResponseConfig | None = None) -> dict[str, Any]:
    """params.scenario.num_slots slots of one world (mec.inspect's): the three rows of the module docstring.

    Returns {row: {deadline_met_wc, deadline_met_real, ue_reward, uav_reward, weighted_energy_j,
    ue_energy_j, uav_energy_j, offloading_share, rho_mean, nearest_share, cpu_share_mean}} for row in ROWS
    (play_slots). Same inputs, same numbers.
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
    config = _check_config(config)
    rng = np.random.default_rng(seed)
    ue_xy_m, uav_xy_m = draw_positions(rng, 1, params)
    uav_xy_m = _placed(ue_xy_m, uav_xy_m, config)

    def slots() -> Iterator[tuple[TaskBatch, ChannelState]]:
        for _ in range(params.scenario.num_slots):
            tasks = draw_tasks(rng, 1, params)  # the tasks first, then the channel: mec.inspect's order
            yield tasks, draw_channel_state(params, ue_xy_m, uav_xy_m, uav_xy_m, rng)

    return play_slots(params, ue_xy_m, uav_xy_m, slots(), config)[0]


def run_best_response_in_worlds(
    params: SystemParams,
    seed: int | Sequence[np.random.SeedSequence],
    num_worlds: int,
    config: BestResponseConfig | None = None,
    on_slot: Callable[[], None] | None = None,
) -> list[dict[str, dict[str, float]]]:
    """The three rows in the very worlds that ``mec.core.MecCore(..., num_worlds).reset(seed)`` plays: each
    world's UE positions, UAV starts, tasks (sizes, types, true complexities) and channel randoms (fading,
    CSI errors), slot after slot, drawn from the world's own streams exactly as the core draws them
    (mec.streams, mec.core.draw_slot). What differs is where the UAVs are: hovering at their starts or at
    their UEs' centroids (config.placement), known exactly (the estimated CSI is the truth's), instead of
    flown by a policy. seed: a run's seed, or one SeedSequence per world (so that world i of a batch is
    played alone from world_seeds(seed, B)[i:i + 1], with the same numbers). One {row: figures} per world
    (play_slots, which calls on_slot after every slot); rl.score's reference is the ue_uav_best row at the
    centroids of an evaluation's worlds. About 40-60 s per world-episode of the default scenario (200 slots)
    on the 2-core development machine while another job ran, whatever the batch.
    """
    config = _check_config(config)
    worlds = world_seeds(seed, num_worlds)
    rngs = mec_generators(worlds)
    ue_xy_m, uav_xy_m = draw_positions(rngs, len(worlds), params)
    uav_xy_m = _placed(ue_xy_m, uav_xy_m, config)

    def slots() -> Iterator[tuple[TaskBatch, ChannelState]]:
        for _ in range(params.scenario.num_slots):
            draws = draw_slot(rngs, len(worlds), params)
            yield draws.tasks, channel_state_from_draws(params, ue_xy_m, uav_xy_m, uav_xy_m, draws.channel)

    return play_slots(params, ue_xy_m, uav_xy_m, slots(), config, on_slot)


def _format(figures: dict[str, Any], params: SystemParams, seed: int, config: BestResponseConfig) -> str:
    k, m, n = params.num_ues, params.num_uavs, params.scenario.num_slots
    lines = [
        f"mec.best_response: seed {seed}, K = {k}, M = {m} hovering, N = {n} slots, "
        f"objective {config.objective.value}, penalty {params.reward.penalty_shape.value}, "
        f"UAVs at {config.placement.value}",
        f"{'':<20}" + "".join(f"{row:>13}" for row in ROWS),
    ]
    for key in figures[ROWS[0]]:
        lines.append(f"{key:<20}" + "".join(f"{figures[row][key]:>13.4g}" for row in ROWS))
    return "\n".join(lines)


#: Where --set and --config reach in this CLI (mec.cli): the system parameters only; the UAVs hover.
CONFIG_ROOT = "env.params"


def build_parser() -> argparse.ArgumentParser:
    defaults = SystemParams()
    parser = argparse.ArgumentParser(prog="python -m mec.best_response", description=__doc__.split("\n")[0])
    add_scenario_arguments(parser)
    add_config_arguments(parser, root=CONFIG_ROOT)
    parser.add_argument(
        "--objective",
        choices=[o.value for o in Objective],
        default=BestResponseConfig().objective.value,
        help="own: each UE its own reward; team: the mean UE reward (default %(default)s)",
    )
    parser.add_argument(
        "--penalty",
        choices=[p.value for p in PenaltyShape],
        help="how P(r, p, q) reads the paper's bracket (mec.params.PenaltyShape; default "
        f"{defaults.reward.penalty_shape.value}, or --config's); --set env.params.reward.penalty_shape says the same",
    )
    parser.add_argument(
        "--placement",
        choices=[p.value for p in Placement],
        default=BestResponseConfig().placement.value,
        help="start: the UAVs hover at their drawn starts; centroids: at their UEs' centroids (default %(default)s)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    return parser


def params_from_args(args: argparse.Namespace) -> SystemParams:
    """The system parameters the arguments describe (ValueError naming the flag or file that does not fit)."""
    params = load_config(args, SystemParams, SystemParams(), root=CONFIG_ROOT)
    params = apply_scenario_arguments(params, args, root=CONFIG_ROOT)
    if args.penalty is not None:
        params = dataclasses.replace(
            params, reward=dataclasses.replace(params.reward, penalty_shape=PenaltyShape(args.penalty))
        )
    return apply_set_arguments(params, args, root=CONFIG_ROOT)


def _run(args: argparse.Namespace) -> int:
    params = params_from_args(args)
    config = BestResponseConfig(objective=Objective(args.objective), placement=Placement(args.placement))
    figures = run_best_response(params, args.seed, config)  # a ValueError when, e.g., the region holds fewer UAVs
    if args.json:
        print(json.dumps(figures, allow_nan=False))
    else:
        print(_format(figures, params, args.seed, config))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, _run)


if __name__ == "__main__":
    sys.exit(main())
