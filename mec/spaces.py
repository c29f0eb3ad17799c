"""Observation, action and global-state layouts of the two agent groups, and their batched builders.

Every observation is float32 and normalised: positions by the region side X (so the region is [0, 1]^2;
a UAV outside it reads below 0 or above 1), velocities by v_max, task sizes by D_max. Actions are boxes
[0, 1]^n, the natural support of the Beta policy; mec.action_codec maps them to the model's variables
and back.

UE k (docs/model.md "Agents"): its id (one-hot, K), every UAV's position (2M, the positions the ground
knows: the filter's estimate in flight-coupled modes), its task size (1) and type (one-hot, Z), its own
position (2). Its action has M + 1 components (mec.action_codec: M association scores, then rho).

UAV m: its id (one-hot, M), its position (2) and velocity (2; added to the paper's list: acceleration
control is not Markov without it), the other UAVs' positions (2(M - 1), by increasing index), and for
each UE k a block of 5 + Z: served-by-m flag, u_k (2), rho_k, d_k, type one-hot; the block is all zeros
for a UE that m does not serve (fixed size, masked). Its action has 3 + K components (mec.action_codec:
the acceleration's magnitude and heading, the CPU share, then K split weights).

Global state (for the centralised critics): every UE's position, task size and type, association
(one-hot) and rho; every UAV's position and velocity; and the slot index n / N, without which the value
of a truncated episode is not a function of the state.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from mec.params import SystemParams
from mec.tasks import TaskBatch


@dataclass(frozen=True)
class Layout:
    """Sizes of every vector, derived once from the parameters."""

    num_ues: int
    num_uavs: int
    num_types: int

    @classmethod
    def of(cls, params: SystemParams) -> Layout:
        return cls(params.num_ues, params.num_uavs, params.tasks.num_types)

    @property
    def ue_obs_dim(self) -> int:
        return self.num_ues + 2 * self.num_uavs + 1 + self.num_types + 2

    @property
    def ue_block_dim(self) -> int:
        return 5 + self.num_types

    @property
    def uav_obs_dim(self) -> int:
        return self.num_uavs + 2 + 2 + 2 * (self.num_uavs - 1) + self.num_ues * self.ue_block_dim

    @property
    def state_dim(self) -> int:
        k, m, z = self.num_ues, self.num_uavs, self.num_types
        return k * (2 + 1 + z + m + 1) + 4 * m + 1

    def persistent_state_columns(self) -> list[int]:
        """The global state's columns that persist from slot to slot: the UE positions, the UAVs' positions and
        velocities and the slot index, without the slot's tasks and the UEs' decisions (which are drawn anew
        every slot and move only that slot's rewards)."""
        k, m, z = self.num_ues, self.num_uavs, self.num_types
        uav_at = k * (4 + z + m)
        return [*range(2 * k), *range(uav_at, self.state_dim)]

    #: Where the UAV action's CPU components (the share of f_u,max in use, then the K split weights) begin.
    UAV_CPU_FROM: ClassVar[int] = 2

    @property
    def ue_action_dim(self) -> int:
        return self.num_uavs + 1

    @property
    def uav_action_dim(self) -> int:
        return 3 + self.num_ues


def ue_observations(
    params: SystemParams, ue_xy_m: NDArray, uav_xy_known_m: NDArray, tasks: TaskBatch
) -> NDArray[np.float32]:
    """(B, K, ue_obs_dim). uav_xy_known_m: the UAV positions the UEs are told (estimated in flight modes)."""
    return EpisodeObservations(params, ue_xy_m).ue_observations(uav_xy_known_m, tasks)


class EpisodeObservations:
    """The observations of one episode's worlds, built fast: what an episode never changes (the ids, the
    UE positions) is laid out once here, and each call writes the slot's parts over a copy of it.

    ue_xy_m: (B, K, 2) metres. Each part is rounded from float64 to float32 once, as a concatenation of
    the parts would, so the arrays are those of the layouts in the module docstring.
    """

    def __init__(self, params: SystemParams, ue_xy_m: NDArray) -> None:
        self.params = params
        b, k, _ = np.shape(ue_xy_m)
        m, z = params.num_uavs, params.tasks.num_types
        self._b, self._k, self._m, self._z = b, k, m, z
        ue_scaled = np.asarray(ue_xy_m) / params.region_size_m
        lay = Layout(k, m, z)
        self._ue = np.zeros((b, k, lay.ue_obs_dim), dtype=np.float32)
        self._ue[..., :k] = _identity(k)
        self._ue[..., -2:] = ue_scaled
        self._state = np.zeros((b, lay.state_dim), dtype=np.float32)
        self._state[:, : 2 * k] = ue_scaled.reshape(b, 2 * k)
        self._uav = np.zeros((b, m, lay.uav_obs_dim), dtype=np.float32)
        self._uav[..., :m] = _identity(m)
        self._rows = np.zeros((b * k, 5 + z), dtype=np.float32)
        self._rows[:, 0] = 1.0
        self._rows[:, 1:3] = ue_scaled.reshape(b * k, 2)

    def ue_observations(self, uav_xy_known_m: NDArray, tasks: TaskBatch) -> NDArray[np.float32]:
        """(B, K, ue_obs_dim): ue_observations of this episode's UEs."""
        b, k, m, z = self._b, self._k, self._m, self._z
        p = self.params
        out = self._ue.copy()
        out[..., k : k + 2 * m] = (uav_xy_known_m / p.region_size_m).reshape(b, 1, 2 * m)
        out[..., k + 2 * m] = tasks.size_bits / p.tasks.size_max_bits
        out[..., k + 2 * m + 1 : k + 2 * m + 1 + z] = _identity(z).take(tasks.type_idx, axis=0)
        return out

    def state_base(self, tasks: TaskBatch, uav_xy_m: NDArray, uav_vel_mps: NDArray, slot: int) -> NDArray[np.float32]:
        """(B, state_dim): global_state_base of this episode's UEs."""
        b, k, m, z = self._b, self._k, self._m, self._z
        p = self.params
        out = self._state.copy()
        out[:, 2 * k : 3 * k] = tasks.size_bits / p.tasks.size_max_bits
        out[:, 3 * k : k * (3 + z)] = _identity(z).take(tasks.type_idx, axis=0).reshape(b, -1)
        uav_at = k * (4 + z + m)
        out[:, uav_at : uav_at + 2 * m] = (uav_xy_m / p.region_size_m).reshape(b, -1)
        out[:, uav_at + 2 * m : uav_at + 4 * m] = (uav_vel_mps / p.flight.speed_max_mps).reshape(b, -1)
        out[:, -1] = slot / p.scenario.num_slots
        return out

    def uav_observation_base(self, uav_xy_known_m: NDArray, uav_vel_known_mps: NDArray) -> NDArray[np.float32]:
        """(B, M, uav_obs_dim): uav_observation_base (every UE block zero)."""
        b, m = self._b, self._m
        p = self.params
        own = uav_xy_known_m / p.region_size_m
        out = self._uav.copy()
        out[..., m : m + 2] = own
        out[..., m + 2 : m + 4] = uav_vel_known_mps / p.flight.speed_max_mps
        # Others by increasing index: drop the diagonal of the (M, M) pair grid.
        out[..., m + 4 : 3 * m + 2] = own[:, _others_index(m)].reshape(b, m, 2 * (m - 1))
        return out

    def ue_block_rows(self, tasks: TaskBatch) -> NDArray[np.float32]:
        """(B K, 5 + Z): ue_block_rows of this episode's UEs (the rho column 0)."""
        b, k, z = self._b, self._k, self._z
        rows = self._rows.copy()
        rows[:, 4] = tasks.size_bits.reshape(b * k) / self.params.tasks.size_max_bits
        rows[:, 5:] = _identity(z).take(tasks.type_idx.reshape(b * k), axis=0)
        return rows


def ue_blocks(
    params: SystemParams,
    ue_xy_m: NDArray,
    tasks: TaskBatch,
    association: NDArray,
    rho: NDArray,
) -> NDArray[np.float32]:
    """(B, M, K, 5 + Z): each UAV's view of each UE, zero where the UAV does not serve it.

    association: (B, K) int, -1 for "no decision yet" (the first slot of a parallel env).
    """
    b, k = tasks.size_bits.shape
    m = params.num_uavs
    z = params.tasks.num_types
    blocks = np.zeros((b, m, k, 5 + z), dtype=np.float32)
    _scatter_blocks(blocks.reshape(b * m, k, 5 + z), ue_block_rows(params, ue_xy_m, tasks), association, rho)
    return blocks


def ue_block_rows(params: SystemParams, ue_xy_m: NDArray, tasks: TaskBatch) -> NDArray[np.float32]:
    """(B K, 5 + Z): every UE's block as its UAV sees it, with the rho column (3) left 0 for the decision."""
    return EpisodeObservations(params, ue_xy_m).ue_block_rows(tasks)


def _scatter_blocks(out: NDArray, rows: NDArray, association: NDArray, rho: NDArray) -> None:
    """Write each UE's block (ue_block_rows' row, rho set) into out[b M + m_k, k] of the view out
    ((B M), K, 5 + Z), zero already. rows is written to (its rho column)."""
    b, k = association.shape
    m = out.shape[0] // b
    rows[:, 3] = rho.reshape(b * k)
    # Each UE's (world, UAV) row and its own column; a UE without a decision (-1) is nobody's.
    own_uav = (np.arange(b)[:, None] * m + association).ravel()
    ues = np.tile(np.arange(k), b)
    decided = (association >= 0).ravel()
    if decided.all():
        out[own_uav, ues] = rows
    else:
        out[own_uav[decided], ues[decided]] = rows[decided]


def uav_observations(
    params: SystemParams,
    uav_xy_known_m: NDArray,
    uav_vel_known_mps: NDArray,
    blocks: NDArray,
) -> NDArray[np.float32]:
    """(B, M, uav_obs_dim) from the known UAV states and ue_blocks' output."""
    b, m, _ = uav_xy_known_m.shape
    out = uav_observation_base(params, uav_xy_known_m, uav_vel_known_mps)
    out[..., 3 * m + 2 :] = blocks.reshape(b, m, -1)
    return out


def uav_observation_base(
    params: SystemParams, uav_xy_known_m: NDArray, uav_vel_known_mps: NDArray
) -> NDArray[np.float32]:
    """(B, M, uav_obs_dim): uav_observations with every UE block zero (what with_ue_blocks fills in)."""
    b = np.shape(uav_xy_known_m)[0]
    no_ues = np.zeros((b, params.num_ues, 2))  # the UAVs' part holds nothing of the UEs
    return EpisodeObservations(params, no_ues).uav_observation_base(uav_xy_known_m, uav_vel_known_mps)


def with_ue_blocks(
    params: SystemParams, base: NDArray, rows: NDArray, association: NDArray, rho: NDArray
) -> NDArray[np.float32]:
    """A copy of uav_observation_base's base (B, M, uav_obs_dim) with the UE blocks written in, from
    ue_block_rows' rows (B K, 5 + Z), not written to: the same array as uav_observations(params, ...,
    ue_blocks(params, ue_xy_m, tasks, association, rho))."""
    b, m, _ = base.shape
    k = params.num_ues
    out = base.copy()
    # (B M, K, 5 + Z): merging B with M and splitting the blocks keeps this a view of out.
    blocks = out[..., 3 * m + 2 :].reshape(b * m, k, 5 + params.tasks.num_types)
    _scatter_blocks(blocks, rows.copy(), association, rho)
    return out


@functools.cache
def _identity(n: int) -> NDArray[np.float32]:
    """The (n, n) float32 identity (one-hot rows), made once and never written to."""
    eye = np.eye(n, dtype=np.float32)
    eye.flags.writeable = False
    return eye


@functools.cache
def _others_index(m: int) -> NDArray[np.int64]:
    """(M, M - 1): row i lists every UAV but i, by increasing index."""
    index = np.array([[j for j in range(m) if j != i] for i in range(m)], dtype=np.int64).reshape(m, m - 1)
    index.flags.writeable = False
    return index


def global_state(
    params: SystemParams,
    ue_xy_m: NDArray,
    tasks: TaskBatch,
    association: NDArray,
    rho: NDArray,
    uav_xy_m: NDArray,
    uav_vel_mps: NDArray,
    slot: int,
) -> NDArray[np.float32]:
    """(B, state_dim). association -1 (no decision yet) encodes as an all-zero one-hot."""
    out = global_state_base(params, ue_xy_m, tasks, uav_xy_m, uav_vel_mps, slot)
    _write_decisions(params, out, association, rho)
    return out


def global_state_base(
    params: SystemParams, ue_xy_m: NDArray, tasks: TaskBatch, uav_xy_m: NDArray, uav_vel_mps: NDArray, slot: int
) -> NDArray[np.float32]:
    """(B, state_dim): global_state with the decision columns (association one-hot, rho) zero."""
    return EpisodeObservations(params, ue_xy_m).state_base(tasks, uav_xy_m, uav_vel_mps, slot)


def with_decisions(params: SystemParams, base: NDArray, association: NDArray, rho: NDArray) -> NDArray[np.float32]:
    """A copy of global_state_base's base (B, state_dim) with the association one-hot and rho written in."""
    out = base.copy()
    _write_decisions(params, out, association, rho)
    return out


def _write_decisions(params: SystemParams, state: NDArray, association: NDArray, rho: NDArray) -> None:
    b, k = association.shape
    m, z = params.num_uavs, params.tasks.num_types
    if (association >= 0).all():
        state[:, k * (3 + z) : k * (3 + z + m)] = _identity(m).take(association, axis=0).reshape(b, k * m)
    else:  # -1 (no decision yet) is the all-zero row
        one_hot = state[:, k * (3 + z) : k * (3 + z + m)].reshape(b, k, m)
        np.equal(association[..., None], np.arange(m), out=one_hot, casting="unsafe")
    state[:, k * (3 + z + m) : k * (4 + z + m)] = rho
