"""Greedy, the paper's benchmark: every slot, myopically, the least planned energy on what the agents know.

The paper: Greedy "greedily selects the UAV trajectory, the task partition, and the computation and
communication resource allocation in the n-th time slot to minimise the energy consumption, based on the
current knowledge". Made exact here (docs/model.md, decision 16). Everything below is computed from the
``SlotView`` alone, slot by slot, with nothing carried from one slot to the next; every world of a batch
is planned in one go but as it would be alone.

The planning slot (``mec.best_response.SlotProblem.planned``): the estimated CSI h_hat with its error
radii eps_abs, the UAV positions the ground knows, the task sizes, c_hat and eps_z. Delays and the
deadline are judged on the robust basis (worst-case SINR over the error balls, c_wc = c_hat + eps_z, DVFS
on c_wc); energies are planned at the estimates (the SINR of h_hat itself, the complexity c_hat). The
slot's planned weighted energy is

    E(decisions) = sum over the UEs k of [E^l_k + E^o_k + omega E^u_k]

(omega = env.params.reward.energy_weight, E_total's weight; this slot's flight energy does not depend on
the UEs' or the CPU decisions, so it is left out of E).

1. UEs (``greedy_ue_decisions``): the (UAV, rho) of every UE, by mec.best_response's sweeps
   (``sweep_ue_choices``) from the heuristic's decisions (mec.heuristic), over every UAV x a rho grid,
   each candidate slot ranked LEXICOGRAPHICALLY: first the number of UEs (all of them: a move changes the
   interference the others see) that miss the worst-case deadline, fewer is better; then E, less is
   better. So the deadline is a constraint wherever a move can meet it, and the energy decides among
   equals. Each candidate is ranked with the CPU its UAV would give it (step 2), so the UEs plan with
   the allocation they will get.
2. UAV CPU (``deadline_cpu_hz``): each UAV gives each UE it serves the least clock that meets that UE's
   worst-case deadline given its worst-case offload time, f_k = c_wc d^o_k / (t^max - t^o_k). Compute
   energy kappa c d^o f^2 rises with f, so when all of them fit in f_u,max this is the exact minimum of
   the UAV's compute energy under its UEs' worst-case deadlines. When they do not fit, the UEs are
   admitted by increasing clock need while the sum fits (which admits the most of them); the UEs not
   admitted (and the ones that cannot meet the deadline at all: t^o >= t^max, or a local part too large
   for f_k,max) share what is left in proportion to their worst-case cycles, so they finish together.
3. UAV acceleration (``accel_scores``): per UAV, from ``GreedyParams``' discrete set (zero, and
   ``headings`` directions x ``accel_fractions`` of a_max), the command that minimises
       omega E_fly(a) + sum over the UEs m serves of E^o_k predicted at q_m'(a),
   E_fly(a) the propulsion energy of the slot along the ideal motion v(t) = v + a t, t in [0, delta]
   (speed capped at v_max; trapezoidal rule on ``flight_samples`` points of uavflight.energy's P(V)),
   and q_m'(a) = q + v delta + a delta^2 / 2 where the command takes the UAV. The predictor of E^o_k =
   p rho_k d_k / R_k at q_m': this slot's h_hat of every UE to UAV m scaled by the amplitude change of the
   path gain, sqrt(beta0 d'^-beta / beta0 d^-beta) (the fading and the steering phases are kept: next
   slot's fading is not known), and R_k the rate of that channel's own SINR (the basis of the planned
   energies, not the worst case) under the MMSE beamformer recomputed on it, with this slot's
   transmitting set and associations. A UAV's rates depend only on the channels
   to it, so every UAV's candidates are scored in one batch. Candidates are ranked lexicographically:
   first a violation in metres, 0 when the command is admissible; then the energy above. So inadmissible
   commands are excluded whenever an admissible one exists, and otherwise the least violating one is
   flown. The violation sums: how far q_m' lies outside [0, X]^2; how far its stop point s_m' (where
   braking straight at ``brake_accel_frac`` a_max from the slot's end state ends, s = q' + v' ||v'|| /
   (2 a_brake), v' = v + a delta capped at v_max) lies outside the region shrunk by ``wall_margin_m``;
   and, for each other UAV j, how far short of d_min + a_max delta^2 / 2 q_m' comes to j's coasting
   position q_j + v_j delta, and s_m' to j's stop point from there (the margin: the most j's own command
   moves it off that prediction; the stop points see two UAVs closing on each other while both can still
   turn).

In IDEAL mode the kinematics charge E_fly[n] = P(||v[n]||) delta, the speed at the slot's start, which no
command of slot n changes; the predictor integrates the slot's motion instead, the energy the command
does change (what RUCKIG mode measures, and what IDEAL charges one slot later). What Greedy minimises
looks no further than the slot (only its admissibility checks look on, to where a UAV could stop): its
UAVs head for the speed of least power (docs/model.md, 9.74 m/s) and steer by their UEs' offload energy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mec.action_codec import ActionCodec, UavDecisions, UeDecisions
from mec.best_response import SlotProblem, lexicographic_best, sweep_ue_choices
from mec.channel import ChannelState, associated_sinr_pair, path_gain, rate_bps
from mec.computing import (
    DEADLINE_RTOL,
    meets_deadline,
    planned_and_realised_costs,
    split_bits,
    transmission_delay_s,
    transmission_energy_j,
)
from mec.controllers import SlotView
from mec.heuristic import heuristic_decisions
from mec.outcome import SlotDecisions
from mec.params import SystemParams
from uavflight.checks import require_in_range, require_int_at_least, require_nonnegative
from uavflight.energy import propulsion_energy_j, propulsion_power_w
from uavflight.guidance.fence import FenceParams

_FENCE = FenceParams()  # the geofence's defaults, which GreedyParams' stopping checks take over


@dataclass(frozen=True)
class GreedyParams:
    """Greedy's search grids (none of them in the paper; each default says why)."""

    # rho on {0, 0.05, ..., 1} (with the heuristic's rho* as the starting choice): mec.best_response's grid.
    # The UEs' candidates cost little beyond the M + 1 SINR evaluations each ranking needs, so the grid is
    # not what sets the speed.
    rho_points: int = 21
    # Sweeps over the UEs per slot (the search also stops when a sweep moves nobody). Measured on the default
    # scenario (one world, seed 0, IDEAL, 200 slots) with 1 / 2 / 3 / 4 sweeps: E_total 1941 / 1907 / 1931 /
    # 1926 J, worst-case deadlines met 45.8 / 47.1 / 47.3 / 47.5 %, CPU time 6.2 / 11.1 / 16.3 / 18.3 s:
    # past 2, more time for no better E_total.
    max_sweeps: int = 2
    # Directions of the acceleration command, evenly spaced from +x: 8 (every 45 degrees).
    headings: int = 8
    # Magnitudes, as fractions of a_max, each flown in every heading (the zero command is always a candidate).
    accel_fractions: tuple[float, ...] = (0.5, 1.0)
    # Samples of P(||v + a t||) over the slot for the trapezoidal rule. Measured over 300 random velocities and
    # every command: within 0.03 J of a 2001-sample integral (5 samples: 0.39 J, and another cheapest command
    # in 12 of the 300); the samples cost nothing next to the UEs' search.
    flight_samples: int = 17
    # The deceleration the admissibility checks assume a UAV can still stop at from the slot's end, as a
    # fraction of a_max, and how far inside the walls it must stop: the RUCKIG geofence's own (uavflight.
    # guidance.fence.FenceParams: a_max / 4, 10 m), so that Greedy turns before that fence has to act.
    brake_accel_frac: float = _FENCE.brake_accel_frac
    wall_margin_m: float = _FENCE.margin_m

    def __post_init__(self) -> None:
        require_in_range(self, "brake_accel_frac", 0.0, 1.0, low_open=True)
        require_nonnegative(self, ("wall_margin_m",))
        require_int_at_least(self, "rho_points", 2)
        require_int_at_least(self, "max_sweeps", 1)
        require_int_at_least(self, "headings", 1)
        require_int_at_least(self, "flight_samples", 2)
        fractions = self.accel_fractions
        if (
            not isinstance(fractions, tuple)
            or not fractions
            or any(isinstance(f, bool) or not isinstance(f, int | float) or not 0.0 < f <= 1.0 for f in fractions)
            or len(set(fractions)) != len(fractions)
        ):
            raise ValueError(
                f"GreedyParams.accel_fractions = {fractions!r}: must be a non-empty tuple of distinct numbers "
                "in (0, 1] (fractions of a_max)"
            )


# -- the CPU (step 2) ----------------------------------------------------------------------------------
def deadline_cpu_hz(
    association: NDArray,
    rho: NDArray,
    size_bits: NDArray,
    complexity_wc_cpb: NDArray,
    rate_wc_bps: NDArray,
    num_uavs: int,
    params: SystemParams,
) -> NDArray[np.float64]:
    """The clock f^u (B, K) in Hz each UE gets from its UAV under Greedy's CPU rule (module docstring, 2).

    association: (B, K) UAV indices; rho, size_bits, complexity_wc_cpb, rate_wc_bps: (B, K) (or
    broadcasting to it), the partition, the task sizes, c_wc and the worst-case rate at the associated
    UAV. A UE that offloads nothing gets 0. Per UAV the clocks sum to at most f_u,max.
    """
    assoc = np.asarray(association)
    if assoc.ndim != 2 or not np.issubdtype(assoc.dtype, np.integer):
        raise ValueError(f"association must be a (B, K) integer array, got {assoc.dtype} {assoc.shape}")
    if assoc.size and (assoc.min() < 0 or assoc.max() >= num_uavs):
        raise ValueError(f"association must lie in [0, num_uavs = {num_uavs})")
    b, k = assoc.shape
    try:
        rho, size, c_wc, rate = (
            np.broadcast_to(np.asarray(x, dtype=np.float64), (b, k))
            for x in (rho, size_bits, complexity_wc_cpb, rate_wc_bps)
        )
    except ValueError:
        raise ValueError(
            f"rho, size_bits, complexity_wc_cpb and rate_wc_bps must broadcast to association's shape {(b, k)}"
        ) from None
    f_max = params.compute.uav_cpu_max_hz
    local_bits, offload_bits = split_bits(size, rho)
    cycles = offload_bits * c_wc
    # DVFS runs the local part at the least clock that ends it at t^max, so it meets the worst-case deadline
    # exactly when its cycles fit in t^max at f_k,max (meets_deadline's slack included).
    local_ok = local_bits * c_wc <= params.deadline_s * params.compute.ue_cpu_max_hz * (1.0 + DEADLINE_RTOL)
    slack = params.deadline_s - transmission_delay_s(offload_bits, rate)
    can_meet = local_ok & (slack > 0.0)
    need = np.full((b, k), np.inf)
    np.divide(cycles, slack, out=need, where=can_meet)
    need[cycles == 0.0] = 0.0
    # Per UAV, its UEs' needs in increasing order; the longest prefix whose sum fits is admitted. Each world's
    # UEs sorted by (UAV, need), then the running sum within each UAV's run: the row's running sum less its
    # value where the run starts. A need above f_u,max is never admitted, alone or after others, so the
    # needs are capped at 2 f_u,max first (an inf would make inf - inf), which keeps the sums small enough
    # for the difference to lose nothing that matters next to f_u,max.
    capped = np.minimum(need, 2.0 * f_max)
    order = np.lexsort((capped, assoc), axis=1)
    sorted_need = np.take_along_axis(capped, order, axis=1)
    sorted_assoc = np.take_along_axis(assoc, order, axis=1)
    total = np.cumsum(sorted_need, axis=1)
    starts = np.ones((b, k), dtype=bool)
    starts[:, 1:] = sorted_assoc[:, 1:] != sorted_assoc[:, :-1]
    run_start = np.maximum.accumulate(np.where(starts, np.arange(k), 0), axis=1)
    before = np.take_along_axis(total - sorted_need, run_start, axis=1)
    fits_sorted = total - before <= f_max
    admitted = np.empty_like(fits_sorted)
    np.put_along_axis(admitted, order, fits_sorted, axis=1)
    own = np.arange(b)[:, None] * num_uavs + assoc  # each UE's (world, UAV) row of the (B M) figures
    granted = np.where(admitted, need, 0.0)
    used = np.bincount(own.ravel(), weights=granted.ravel(), minlength=b * num_uavs)
    leftover = np.maximum(f_max - used, 0.0)
    rest = ~admitted & (cycles > 0.0)
    rest_cycles = np.bincount(own.ravel(), weights=np.where(rest, cycles, 0.0).ravel(), minlength=b * num_uavs)
    fraction = np.zeros((b, k))
    np.divide(cycles, rest_cycles[own], out=fraction, where=rest)
    return np.where(rest, leftover[own] * fraction, granted)


def cpu_share_and_split(
    association: NDArray, uav_freq_hz: NDArray, num_uavs: int, params: SystemParams
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The CPU share (B, M) and split weights (B, M, K) in [0, 1] that give each UE the clock uav_freq_hz (B, K).

    share = (sum of m's clocks) / f_u,max; weight = clock / the largest clock m gives (0 for the UEs m
    does not serve): mec.computing.uav_frequencies_hz gives the clocks back.
    """
    assoc = np.asarray(association)
    f = np.asarray(uav_freq_hz, dtype=np.float64)
    if f.shape != assoc.shape or assoc.ndim != 2:
        raise ValueError(f"association and uav_freq_hz must be (B, K) alike, got {assoc.shape} and {f.shape}")
    if not ((f >= 0.0) & (f < np.inf)).all():
        raise ValueError("uav_freq_hz must be finite and >= 0")
    if assoc.size and (assoc.min() < 0 or assoc.max() >= num_uavs):
        raise ValueError(f"association must lie in [0, num_uavs = {num_uavs})")
    b = assoc.shape[0]
    own = np.arange(b)[:, None] * num_uavs + assoc
    total = np.bincount(own.ravel(), weights=f.ravel(), minlength=b * num_uavs).reshape(b, num_uavs)
    share = np.minimum(total / params.compute.uav_cpu_max_hz, 1.0)  # a sum of f_u,max may round above it
    served = assoc[:, None, :] == np.arange(num_uavs)[:, None]  # (B, M, K)
    clocks = np.where(served, f[:, None, :], 0.0)
    largest = clocks.max(axis=2, keepdims=True)
    split = np.zeros_like(clocks)
    np.divide(clocks, largest, out=split, where=largest > 0.0)
    return share, split


# -- the planning slot ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlannedSlot:
    """Greedy's plan of candidate slots (rows, each a slot of one world): the clocks, misses and energy.

    uav_freq_hz (rows, K): step 2's clocks; deadline_met_wc (rows, K); energy_j (rows,): E of the module
    docstring.
    """

    uav_freq_hz: NDArray[np.float64]
    deadline_met_wc: NDArray[np.bool_]
    energy_j: NDArray[np.float64]


class SlotPlanner:
    """The slot of B worlds as Greedy plans it (a SlotProblem.planned): rates, the CPU rule, planned costs.

    Candidate slots come world-major, n per world (mec.best_response's convention); a world is planned on
    its own whatever the batch it is in.
    """

    def __init__(self, slot: SlotProblem) -> None:
        self.slot = slot
        self.num_worlds = slot.ue_xy_m.shape[0]
        self._tasks: dict[int, tuple[NDArray, NDArray, NDArray]] = {}

    def _rows_per_world(self, rows: int) -> int:
        n, rest = divmod(rows, self.num_worlds)
        if rest or n == 0:
            raise ValueError(f"{rows} candidate rows: not n >= 1 for each of {self.num_worlds} worlds")
        return n

    def _task_rows(self, n: int) -> tuple[NDArray, NDArray, NDArray]:
        """(d, c_hat, c_wc), each (B n, K): every world's tasks repeated for its n candidates."""
        if n not in self._tasks:
            t = self.slot.tasks
            self._tasks[n] = tuple(
                np.repeat(x, n, axis=0) for x in (t.size_bits, t.complexity_hat_cpb, t.complexity_wc_cpb)
            )
        return self._tasks[n]

    def rates(
        self, world: NDArray, association: NDArray, transmitting: NDArray
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(worst-case rate, rate at h_hat), each (r, K) bit/s, of r slots: row i is a slot of world[i] with
        association[i] and transmitting[i]."""
        ch = self.slot.channel
        if np.array_equal(world, np.arange(self.num_worlds)):
            channel = ch  # the planning slot itself (its per-UAV layouts made once)
        else:
            h = ch.h_hat[world]
            channel = ChannelState(h_hat=h, h_true=h, eps_abs=ch.eps_abs[world])
        wc, nominal = associated_sinr_pair(channel, transmitting, association, self.slot.params)
        return rate_bps(wc, self.slot.params), rate_bps(nominal, self.slot.params)

    def plan(self, association: NDArray, rho: NDArray, rate_wc: NDArray, rate_nominal: NDArray) -> PlannedSlot:
        """The CPU, the worst-case deadlines and E of B n candidate slots with the given rates (B n, K)."""
        p = self.slot.params
        size, c_hat, c_wc = self._task_rows(self._rows_per_world(np.shape(rho)[0]))
        f_u = deadline_cpu_hz(association, rho, size, c_wc, rate_wc, p.num_uavs, p)
        wc, planned = planned_and_realised_costs(size, rho, c_hat, c_wc, rate_wc, rate_nominal, f_u, p)
        energy = planned.local_energy_j + planned.transmission_energy_j
        energy += p.reward.energy_weight * planned.uav_compute_energy_j
        return PlannedSlot(f_u, meets_deadline(wc.delay_s, p), energy.sum(axis=1))

    def rank(self, trial: SlotDecisions, k: int) -> NDArray[np.float64]:
        """mec.best_response.CandidateRanker keys (B n, 2): (-worst-case misses, -E) of each candidate.

        A world's candidates differ only in UE k's choice, and with k silent (rho = 0) its UAV changes
        nobody's SINR, so the rates are computed once per world and distinct (k's UAV if it transmits,
        else "silent").
        """
        m = self.slot.params.num_uavs
        association, rho = np.asarray(trial.association), np.asarray(trial.rho)
        world = np.repeat(np.arange(self.num_worlds), self._rows_per_world(rho.shape[0]))
        code = world * (m + 1) + np.where(rho[:, k] > 0.0, association[:, k], m)
        _, first, inverse = np.unique(code, return_index=True, return_inverse=True)
        rate_wc, rate_nominal = self.rates(world[first], association[first], rho[first] > 0.0)
        plan = self.plan(association, rho, rate_wc[inverse], rate_nominal[inverse])
        misses = (~plan.deadline_met_wc).sum(axis=1)
        return np.column_stack((-misses.astype(np.float64), -plan.energy_j))

    def planned(self, association: NDArray, rho: NDArray) -> PlannedSlot:
        """The plan of the slot (B, K) of these decisions, one row per world."""
        rate_wc, rate_nominal = self.rates(np.arange(self.num_worlds), association, np.asarray(rho) > 0.0)
        return self.plan(association, rho, rate_wc, rate_nominal)


def slot_planner(view: SlotView) -> SlotPlanner:
    """The planning slot of every world of the view (SlotProblem.planned; fly_j = P(||v||) delta)."""
    p = view.params
    speed = np.linalg.norm(view.uav_vel_known_mps, axis=-1)
    fly_j = propulsion_power_w(speed, p.power) * p.scenario.slot_s
    slot = SlotProblem.planned(p, view.ue_xy_m, view.uav_xy_known_m, fly_j, view.csi, view.tasks)
    return SlotPlanner(slot)


def greedy_ue_decisions(planner: SlotPlanner, greedy: GreedyParams) -> SlotDecisions:
    """Step 1 for every world: the sweeps from the heuristic's decisions, ranked by planner.rank; the CPU
    of the result is step 2's (share and split as cpu_share_and_split encodes it)."""
    s = planner.slot
    p = s.params
    # The heuristic reads only what a planner knows of the planning slot (h_hat, eps_abs; sizes and c_wc).
    start = heuristic_decisions(p, s.ue_xy_m, s.uav_xy_m, s.channel, s.tasks)
    best = sweep_ue_choices(start, np.linspace(0.0, 1.0, greedy.rho_points), greedy.max_sweeps, planner.rank)
    f_u = planner.planned(best.association, best.rho).uav_freq_hz
    share, split = cpu_share_and_split(best.association, f_u, p.num_uavs, p)
    return SlotDecisions(best.association, best.rho, share, split)


# -- the acceleration (step 3) --------------------------------------------------------------------------
def accel_candidates_mps2(greedy: GreedyParams, accel_max_mps2: float) -> NDArray[np.float64]:
    """The command set (C, 2) m/s^2: zero first, then each fraction of a_max in each heading from +x."""
    angles = 2.0 * math.pi * np.arange(greedy.headings) / greedy.headings
    unit = np.column_stack((np.cos(angles), np.sin(angles)))
    rows = [np.zeros((1, 2))] + [accel_max_mps2 * f * unit for f in greedy.accel_fractions]
    return np.concatenate(rows)


def slot_flight_energy_j(
    vel_xy_mps: NDArray, accel_xy_mps2: NDArray, params: SystemParams, samples: int
) -> NDArray[np.float64]:
    """Propulsion energy (..., C, M) J of the slot along v(t) = v + a t, t in [0, delta], the speed capped at
    v_max.

    vel_xy_mps: (..., M, 2) the velocities at the slot's start; accel_xy_mps2: (C, 2) commands, each flown
    by every UAV. The trapezoidal rule on `samples` points (uavflight.energy.propulsion_energy_j).
    """
    t = np.linspace(0.0, params.scenario.slot_s, samples)
    v = np.asarray(vel_xy_mps)[..., None, :, None, :] + np.asarray(accel_xy_mps2)[:, None, None, :] * t[:, None]
    speed = np.minimum(np.linalg.norm(v, axis=-1), params.flight.speed_max_mps)
    return propulsion_energy_j(t, speed, params.power)


def predicted_offload_energy_j(
    planner: SlotPlanner, uav_xy_next_m: NDArray, association: NDArray, rho: NDArray
) -> NDArray[np.float64]:
    """Sum over each UAV's UEs of E^o predicted with the UAVs at uav_xy_next_m (B, C, M, 2): (B, C, M) J.

    The planning slot's h_hat (and eps_abs) of every link to UAV m scaled by sqrt(path gain at the new
    distance / at the known one), the MMSE beamformers recomputed on it, this slot's association (B, K)
    and rho (B, K) (its transmitters), the rate of h_hat's SINR; E^o = p rho d / R (module docstring, 3).
    """
    s = planner.slot
    p = s.params
    nxt = np.asarray(uav_xy_next_m, dtype=np.float64)
    b, c, m = nxt.shape[:3]
    ue = np.repeat(s.ue_xy_m, c, axis=0)
    gain_now = np.repeat(path_gain(s.ue_xy_m, s.uav_xy_m, p), c, axis=0)
    scale = np.sqrt(path_gain(ue, nxt.reshape(b * c, m, 2), p) / gain_now)  # (B C, K, M)
    h = np.repeat(s.channel.h_hat, c, axis=0) * scale[..., None]
    channel = ChannelState(h_hat=h, h_true=h, eps_abs=np.repeat(s.channel.eps_abs, c, axis=0) * scale)
    assoc = np.repeat(np.asarray(association), c, axis=0)
    rho_c = np.repeat(np.asarray(rho, dtype=np.float64), c, axis=0)
    _, sinr = associated_sinr_pair(channel, rho_c > 0.0, assoc, p)
    energy = transmission_energy_j(rho_c * np.repeat(s.tasks.size_bits, c, axis=0), rate_bps(sinr, p), p)
    own = np.arange(b * c)[:, None] * m + assoc
    return np.bincount(own.ravel(), weights=energy.ravel(), minlength=b * c * m).reshape(b, c, m)


@dataclass(frozen=True)
class AccelScores:
    """Every UAV's candidates scored (step 3), for B worlds: candidates_mps2 (C, 2); next_xy_m (B, C, M, 2)
    where each command takes each UAV; violation_m, flight_j, offload_j, cost_j (B, C, M); choice (B, M)
    the index each UAV flies."""

    candidates_mps2: NDArray[np.float64]
    next_xy_m: NDArray[np.float64]
    violation_m: NDArray[np.float64]
    flight_j: NDArray[np.float64]
    offload_j: NDArray[np.float64]
    cost_j: NDArray[np.float64]
    choice: NDArray[np.int64]

    @property
    def accel_xy_mps2(self) -> NDArray[np.float64]:
        """The chosen commands (B, M, 2)."""
        return self.candidates_mps2[self.choice]


def accel_scores(
    planner: SlotPlanner, uav_vel_xy_mps: NDArray, association: NDArray, rho: NDArray, greedy: GreedyParams
) -> AccelScores:
    """Step 3 for every world: every UAV's candidates, their violations and energies, and the choices.

    uav_vel_xy_mps: (B, M, 2) the known velocities (the positions are the planner's); association, rho:
    (B, K) this slot's UE decisions.
    """
    s = planner.slot
    p = s.params
    f = p.flight
    dt = p.scenario.slot_s
    x_max, wall = p.region_size_m, greedy.wall_margin_m
    if 2.0 * wall >= x_max:
        raise ValueError(f"GreedyParams.wall_margin_m = {wall}: must be less than half the region's side ({x_max} m)")
    q = np.asarray(s.uav_xy_m, dtype=np.float64)[:, None]  # (B, 1, M, 2)
    v = np.asarray(uav_vel_xy_mps, dtype=np.float64)[:, None]
    a = accel_candidates_mps2(greedy, f.accel_max_mps2)
    nxt = q + v * dt + 0.5 * a[:, None, :] * dt * dt  # (B, C, M, 2)
    v1 = v + a[:, None, :] * dt
    speed = np.linalg.norm(v1, axis=-1, keepdims=True)
    v1 = np.where(speed > f.speed_max_mps, v1 * (f.speed_max_mps / np.maximum(speed, 1e-300)), v1)
    brake = greedy.brake_accel_frac * f.accel_max_mps2

    def stop_point(pos: NDArray, vel: NDArray) -> NDArray:
        # Where braking straight at `brake` from (pos, vel) ends: pos + vel ||vel|| / (2 brake).
        return pos + vel * (np.linalg.norm(vel, axis=-1, keepdims=True) / (2.0 * brake))

    stop = stop_point(nxt, v1)
    violation = np.linalg.norm(nxt - np.clip(nxt, 0.0, x_max), axis=-1)
    violation += np.linalg.norm(stop - np.clip(stop, wall, x_max - wall), axis=-1)
    m = p.num_uavs
    if m > 1 and f.separation_min_m > 0.0:
        margin = f.separation_min_m + 0.5 * f.accel_max_mps2 * dt * dt
        coast = q + v * dt  # (B, 1, M, 2): where the others go without a command
        for own, other in ((nxt, coast), (stop, stop_point(coast, v))):
            gap = np.linalg.norm(own[:, :, :, None, :] - other[:, :, None, :, :], axis=-1)  # (B, C, M, M) [m, j]
            short = np.maximum(margin - gap, 0.0)
            short[:, :, np.arange(m), np.arange(m)] = 0.0
            violation += short.sum(axis=3)
    flight = slot_flight_energy_j(v[:, 0], a, p, greedy.flight_samples)
    offload = predicted_offload_energy_j(planner, nxt, association, rho)
    cost = p.reward.energy_weight * flight + offload
    # Lexicographic (less violation, then less cost) per UAV, the first of the best: the zero command on a tie.
    keys = -np.stack((violation, cost), axis=-1).transpose(0, 2, 1, 3)  # (B, M, C, 2)
    choice = lexicographic_best(keys.reshape(-1, a.shape[0], 2)).reshape(violation.shape[0], m)
    return AccelScores(a, nxt, violation, flight, offload, cost, choice)


# -- the controller -------------------------------------------------------------------------------------
class GreedyController:
    """The Greedy scheme (module docstring) as a mec.controllers.Controller, from its SlotView alone.

    UEs' turn: step 1 (and step 2 inside its ranking). UAVs' turn: step 2 on the UEs' decisions as the core
    decoded them, and step 3. Every world of the view in one batch, each planned as it would be alone;
    nothing is carried from one slot to the next, and the planning slot is built once per slot and shared
    by the two turns.
    """

    def __init__(self, params: GreedyParams = GreedyParams()) -> None:
        if not isinstance(params, GreedyParams):
            raise ValueError(f"params = {params!r}: must be a GreedyParams")
        self.params = params
        self._planner: tuple[object, SlotPlanner] | None = None

    def reset(self, view: SlotView) -> None:
        self._planner = None

    def _slot_planner(self, view: SlotView) -> SlotPlanner:
        # The UAVs' view is the UEs' with the decisions added (SlotView.after_ues): the same csi object.
        if self._planner is None or self._planner[0] is not view.csi:
            self._planner = (view.csi, slot_planner(view))
        return self._planner[1]

    def ue_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray[np.float64]:
        d = greedy_ue_decisions(self._slot_planner(view), self.params)
        return ActionCodec.of(view.params).encode_ue(UeDecisions(d.association, d.rho))

    def uav_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray[np.float64]:
        if view.ue_decisions is None:
            raise ValueError("the UAVs act after the UEs: the view must hold this slot's UE decisions")
        p = view.params
        planner = self._slot_planner(view)
        assoc = np.asarray(view.ue_decisions.association, dtype=np.int64)
        rho = np.asarray(view.ue_decisions.rho, dtype=np.float64)
        share, split = cpu_share_and_split(assoc, planner.planned(assoc, rho).uav_freq_hz, p.num_uavs, p)
        accel = accel_scores(planner, view.uav_vel_known_mps, assoc, rho, self.params).accel_xy_mps2
        return ActionCodec.of(p).encode_uav(UavDecisions(accel, share, split))
