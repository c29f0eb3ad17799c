"""Observation, action and global-state layouts of the two agent groups, and their batched builders.

Every observation is float32 and normalised: positions by the region side X (so the region is [0, 1]^2;
a UAV outside it reads below 0 or above 1), velocities by v_max, task sizes by D_max. Actions are boxes
[0, 1]^n, the natural support of the Beta policy; the maps below turn them into the model's variables.

UE k (MODEL.md "Agents"): its id (one-hot, K), every UAV's position (2M, the positions the ground
knows: the filter's estimate in flight-coupled modes), its task size (1) and type (one-hot, Z), its own
position (2). Action (M + 1): M association scores (argmax picks the UAV), then rho_hat mapped onto
[-epsilon, 1], rho = max(rho_hat, 0).

UAV m: its id (one-hot, M), its position (2) and velocity (2; added to the paper's list: acceleration
control is not Markov without it), the other UAVs' positions (2(M - 1), by increasing index), and for
each UE k a block of 5 + Z: served-by-m flag, u_k (2), rho_k, d_k, type one-hot; the block is all zeros
for a UE that m does not serve (fixed size, masked). Action (3 + K): ||a|| / a_max, heading / 2 pi,
the share of f_u,max in use, then K split weights (only those of the UEs m serves count).

Global state (for the centralised critics): every UE's position, task size and type, association
(one-hot) and rho; every UAV's position and velocity; and the slot index n / N, without which the value
of a truncated episode is not a function of the state.
"""

from __future__ import annotations

from dataclasses import dataclass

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
    b, k = tasks.size_bits.shape
    m = uav_xy_known_m.shape[1]
    x = params.region_size_m
    z = params.tasks.num_types
    ids = np.broadcast_to(np.eye(k, dtype=np.float32), (b, k, k))
    uavs = np.broadcast_to((uav_xy_known_m / x).reshape(b, 1, 2 * m), (b, k, 2 * m))
    size = (tasks.size_bits / params.tasks.size_max_bits)[..., None]
    types = np.eye(z, dtype=np.float32)[tasks.type_idx]
    return np.concatenate((ids, uavs, size, types, ue_xy_m / x), axis=-1, dtype=np.float32)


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
    x = params.region_size_m
    per_ue = np.concatenate(
        (
            np.ones((b, k, 1)),
            ue_xy_m / x,
            rho[..., None],
            (tasks.size_bits / params.tasks.size_max_bits)[..., None],
            np.eye(z)[tasks.type_idx],
        ),
        axis=-1,
    )  # (B, K, 5 + Z)
    served = association[:, None, :] == np.arange(m)[None, :, None]  # (B, M, K)
    return (served[..., None] * per_ue[:, None]).astype(np.float32)


def uav_observations(
    params: SystemParams,
    uav_xy_known_m: NDArray,
    uav_vel_known_mps: NDArray,
    blocks: NDArray,
) -> NDArray[np.float32]:
    """(B, M, uav_obs_dim) from the known UAV states and ue_blocks' output."""
    b, m, _ = uav_xy_known_m.shape
    x = params.region_size_m
    ids = np.broadcast_to(np.eye(m, dtype=np.float32), (b, m, m))
    own = uav_xy_known_m / x
    vel = uav_vel_known_mps / params.flight.speed_max_mps
    # Others by increasing index: drop the diagonal of the (M, M) pair grid.
    others_idx = np.array([[j for j in range(m) if j != i] for i in range(m)], dtype=np.int64).reshape(m, m - 1)
    others = own[:, others_idx].reshape(b, m, 2 * (m - 1))
    return np.concatenate((ids, own, vel, others, blocks.reshape(b, m, -1)), axis=-1, dtype=np.float32)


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
    b = tasks.size_bits.shape[0]
    m = params.num_uavs
    x = params.region_size_m
    assoc = (association[..., None] == np.arange(m)).astype(np.float32)
    parts = (
        (ue_xy_m / x).reshape(b, -1),
        tasks.size_bits / params.tasks.size_max_bits,
        np.eye(params.tasks.num_types)[tasks.type_idx].reshape(b, -1),
        assoc.reshape(b, -1),
        rho,
        (uav_xy_m / x).reshape(b, -1),
        (uav_vel_mps / params.flight.speed_max_mps).reshape(b, -1),
        np.full((b, 1), slot / params.scenario.num_slots),
    )
    return np.concatenate(parts, axis=-1, dtype=np.float32)


def ue_actions_to_decisions(params: SystemParams, actions: NDArray) -> tuple[NDArray[np.int64], NDArray]:
    """(B, K, M + 1) in [0, 1] -> association (B, K) int64 and rho (B, K) in [0, 1]."""
    m = params.num_uavs
    association = np.argmax(actions[..., :m], axis=-1).astype(np.int64)
    eps = params.agent.rho_hat_margin
    rho_hat = -eps + (1.0 + eps) * actions[..., m]
    return association, np.maximum(rho_hat, 0.0)


def uav_actions_to_commands(params: SystemParams, actions: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """(B, M, 3 + K) in [0, 1] -> acceleration command (B, M, 2) m/s^2, CPU share (B, M), split (B, M, K).

    The heading is measured from +x (east) towards +y (north).
    """
    accel = params.flight.accel_max_mps2 * actions[..., 0]
    heading = 2.0 * np.pi * actions[..., 1]
    accel_xy = np.stack((accel * np.cos(heading), accel * np.sin(heading)), axis=-1)
    return accel_xy, actions[..., 2].copy(), actions[..., 3:].copy()
