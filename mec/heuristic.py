"""The simple heuristic: nearest UAV, equal CPU shares, the convex partition on conservative rates.

Used as a baseline, by the mission exporter, and by ``python -m mec.inspect`` to show the regime the
parameters give. Its geometry helpers (nearest_uav, served_centroids) serve the centroid pilot of the
mission exporter and mec.best_response's placement too.
    association: each UE picks the UAV nearest to it horizontally, by the ESTIMATED UAV positions
                 (what a UE can know); ties go to the lower index.
    CPU:         every UAV runs all of f_u,max, split equally among the UEs associated with it.
    partition:   rho* of mec.partition.optimal_partition, with the worst-case rate computed as if every
                 UE transmitted. That is conservative for the nominal SINR and for a fixed beamformer; with
                 MMSE recomputed on the UEs that do transmit, a worst-case SINR can rarely fall (see
                 mec.outcome.worst_case_rates). With the defaults no task fits the deadline locally, so
                 every UE with a positive worst-case rate offloads (rho* > 0).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mec.channel import ChannelState, EstimatedCsi
from mec.outcome import SlotDecisions
from mec.params import SystemParams
from mec.partition import planned_partition
from mec.tasks import KnownTasks, TaskBatch


def nearest_uav(ue_xy_m: NDArray, uav_xy_m: NDArray) -> NDArray[np.int64]:
    """Index of the horizontally nearest UAV per UE: (B, K) int64 from (B, K, 2) and (B, M, 2) metres."""
    ue = np.asarray(ue_xy_m, dtype=np.float64)
    uav = np.asarray(uav_xy_m, dtype=np.float64)
    if ue.ndim != 3 or uav.ndim != 3 or ue.shape[2] != 2 or uav.shape[2] != 2 or ue.shape[0] != uav.shape[0]:
        raise ValueError(f"ue_xy_m (B, K, 2) and uav_xy_m (B, M, 2) do not fit: {ue.shape}, {uav.shape}")
    diff = ue[:, :, None, :] - uav[:, None, :, :]
    return np.argmin(np.einsum("bkmc,bkmc->bkm", diff, diff), axis=2).astype(np.int64)


def served_centroids(
    ue_xy_m: NDArray, association: NDArray, num_uavs: int
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Centroid of the UEs each UAV serves, and how many it serves.

    ue_xy_m: (B, K, 2) metres; association: (B, K) int, the UAV index of each UE (-1: none).
    Returns centroid_xy_m (B, M, 2), NaN where a UAV serves nobody, and counts (B, M) int64.
    """
    ue = np.asarray(ue_xy_m, dtype=np.float64)
    assoc = np.asarray(association)
    if ue.ndim != 3 or ue.shape[2] != 2 or assoc.shape != ue.shape[:2]:
        raise ValueError(f"ue_xy_m (B, K, 2) and association (B, K) do not fit: {ue.shape}, {assoc.shape}")
    one_hot = (assoc[..., None] == np.arange(num_uavs)).astype(np.float64)  # (B, K, M)
    counts = one_hot.sum(axis=1)
    sums = np.einsum("bkm,bkc->bmc", one_hot, ue)
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = sums / counts[..., None]
    return centroid, counts.astype(np.int64)


def heuristic_decisions(
    params: SystemParams,
    ue_xy_m: NDArray,
    uav_xy_est_m: NDArray,
    channel: ChannelState | EstimatedCsi,
    tasks: TaskBatch | KnownTasks,
) -> SlotDecisions:
    """The heuristic's decisions for one slot of B worlds (see the module docstring).

    ue_xy_m: (B, K, 2); uav_xy_est_m: (B, M, 2) estimated UAV positions, metres. Of the channel and the
    tasks it reads only what a planner knows (h_hat, eps_abs; sizes and worst-case complexities).
    """
    association = nearest_uav(ue_xy_m, uav_xy_est_m)
    b, k = association.shape
    m = np.shape(uav_xy_est_m)[1]
    share = np.ones((b, m))
    split = np.ones((b, m, k))
    rho = planned_partition(params, channel, tasks, association, share, split)
    return SlotDecisions(association=association, rho=rho, uav_cpu_share=share, uav_cpu_split=split)
