"""The MEC outcome of one slot: who transmits, SINR and rates, delays, deadline checks, energies.

Two bases side by side. The worst case (Gamma_wc over the CSI error balls, c_wc = c_hat + eps_z) is what
the robust design plans with and what its deadline constraint is judged on. The realised basis (the
drawn channel h_true, the true complexity) is what the slot actually spent.

Energy basis (the lead's decision): rewards use the REALISED energies and the WORST-CASE delay (the
robust constraint); the outcome reports both energy bases. A worst-case rate of 0 with rho > 0 is an
infinite worst-case delay (and an infinite planned transmission energy) while the realised energy
still uses the realised rate; a realised rate of exactly 0 with rho > 0 (probability 0 under the drawn
errors) gives an infinite realised delay and energy, never a NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mec.channel import (
    ChannelState,
    EstimatedCsi,
    associated_beamformers,
    associated_sinr,
    associated_sinr_pair,
    link_norms,
    rate_bps,
)
from mec.computing import meets_deadline, planned_and_realised_costs, uav_frequencies_hz
from mec.params import SystemParams
from mec.tasks import TaskBatch


@dataclass(frozen=True)
class SlotDecisions:
    """What the agents decided for one slot.

    association: (B, K) int64 in [0, M), the UAV each UE offloads to. rho: (B, K) in [0, 1], the
    partition used (share of the bits offloaded). uav_cpu_share: (B, M) in [0, 1], the share of f_u,max
    each UAV runs. uav_cpu_split: (B, M, K) >= 0, weights of the split of that CPU; only the entries of
    the UEs a UAV serves count, normalised over them, and a served UE with weight 0 gets no CPU.
    """

    association: NDArray[np.int64]
    rho: NDArray[np.float64]
    uav_cpu_share: NDArray[np.float64]
    uav_cpu_split: NDArray[np.float64]

    def __post_init__(self) -> None:
        assoc = np.asarray(self.association)
        if assoc.ndim != 2:
            raise ValueError(f"SlotDecisions.association must be (B, K), got shape {assoc.shape}")
        if not np.issubdtype(assoc.dtype, np.integer):
            raise ValueError(f"SlotDecisions.association must hold integers, got dtype {assoc.dtype}")
        b, k = assoc.shape
        share = np.asarray(self.uav_cpu_share)
        if share.ndim != 2 or share.shape[0] != b:
            raise ValueError(f"SlotDecisions.uav_cpu_share must be (B = {b}, M), got shape {share.shape}")
        m = share.shape[1]
        if assoc.size and (assoc.min() < 0 or assoc.max() >= m):
            raise ValueError(
                f"SlotDecisions.association must lie in [0, M = {m}), got values in "
                f"[{int(assoc.min())}, {int(assoc.max())}]"
            )
        for name, shape, high in (
            ("rho", (b, k), 1.0),
            ("uav_cpu_share", (b, m), 1.0),
            ("uav_cpu_split", (b, m, k), np.inf),
        ):
            value = np.asarray(getattr(self, name))
            if value.shape != shape:
                raise ValueError(f"SlotDecisions.{name} must have shape {shape}, got {value.shape}")
            inside = (value >= 0) & (value <= high) if high < np.inf else (value >= 0) & (value < np.inf)
            if not inside.all():  # NaN fails every comparison
                where = "[0, 1]" if high < np.inf else "[0, inf)"
                raise ValueError(f"SlotDecisions.{name} must be finite and lie in {where}")


@dataclass(frozen=True)
class SlotOutcome:
    """The slot's outcome. Per UE arrays are (B, K), at the UE's associated UAV; per UAV arrays (B, M).

    transmitting: rho > 0 (every UE is associated). sinr_wc, sinr_real: linear; rate_*_bps: bit/s.
    ue_freq_hz: the DVFS clock; uav_freq_hz: f^u_k,m the UAV gives k. delay_wc_s, delay_real_s: service
    delays (+inf when offloaded bits cannot be delivered or computed); deadline_met_*: delay <= t^max.
    energy_local_j, energy_offload_j, energy_uav_compute_ue_j: REALISED (true complexity, realised rate);
    energy_*_wc_j: the planned worst case. csi_rel_error: ||h_true - h_hat|| / ||h_hat|| on the
    associated link. energy_uav_compute_j, energy_uav_compute_wc_j: (B, M), each UAV's compute energy
    summed over its UEs; num_served: (B, M) int, the UEs associated with each UAV.
    """

    transmitting: NDArray[np.bool_]
    sinr_wc: NDArray[np.float64]
    sinr_real: NDArray[np.float64]
    rate_wc_bps: NDArray[np.float64]
    rate_real_bps: NDArray[np.float64]
    ue_freq_hz: NDArray[np.float64]
    uav_freq_hz: NDArray[np.float64]
    delay_wc_s: NDArray[np.float64]
    delay_real_s: NDArray[np.float64]
    deadline_met_wc: NDArray[np.bool_]
    deadline_met_real: NDArray[np.bool_]
    energy_local_j: NDArray[np.float64]
    energy_offload_j: NDArray[np.float64]
    energy_uav_compute_ue_j: NDArray[np.float64]
    energy_local_wc_j: NDArray[np.float64]
    energy_offload_wc_j: NDArray[np.float64]
    energy_uav_compute_ue_wc_j: NDArray[np.float64]
    csi_rel_error: NDArray[np.float64]
    energy_uav_compute_j: NDArray[np.float64]
    energy_uav_compute_wc_j: NDArray[np.float64]
    num_served: NDArray[np.int64]


def _at_association(per_uav: NDArray, association: NDArray) -> NDArray:
    """(B, K, M, ...) -> (B, K, ...): each UE's entry at its associated UAV (a new array)."""
    b, k, m = per_uav.shape[:3]
    # One flat index into the (B K M) rows: a take along one axis, cheaper than three index arrays.
    rows = (np.arange(b * k).reshape(b, k) * m + association).ravel()
    flat = np.asarray(per_uav).reshape(b * k * m, *per_uav.shape[3:])
    return flat.take(rows, axis=0).reshape(b, k, *per_uav.shape[3:])


def _check_shapes(
    ue_xy_m: NDArray, channel: ChannelState, tasks: TaskBatch, decisions: SlotDecisions
) -> None:
    b, k, m, _ = channel.h_hat.shape
    checks = (
        ("ue_xy_m", np.shape(ue_xy_m), (b, k, 2)),
        ("tasks.size_bits", np.shape(tasks.size_bits), (b, k)),
        ("decisions.association", np.shape(decisions.association), (b, k)),
        ("decisions.uav_cpu_share", np.shape(decisions.uav_cpu_share), (b, m)),
    )
    for name, got, want in checks:
        if got != want:
            raise ValueError(
                f"{name} has shape {got}, the channel state needs {want} (B, K, M = {b}, {k}, {m})"
            )


def worst_case_rates(
    params: SystemParams, channel: ChannelState | EstimatedCsi, association: NDArray, transmitting: NDArray
) -> NDArray[np.float64]:
    """Worst-case rate (B, K) in bit/s of each UE at its associated UAV, MMSE/MRC on the estimated CSI.

    transmitting: (B, K) bool, the UEs assumed to send. All True is the usual conservative plan: fewer
    transmitters raise every nominal SINR, and every worst-case SINR for a fixed beamformer. With MMSE
    recomputed on the smaller set the worst case is NOT monotone: MMSE maximises the nominal SINR and may
    turn w almost orthogonal to h_hat_k (|w^H h_hat_k| < eps_k), so the planned rate is not a bound.
    """
    w_own = associated_beamformers(channel.h_hat, transmitting, association, params)
    sinr = associated_sinr(w_own, channel.h_hat, association, transmitting, params, eps_abs=channel.eps_abs)
    return rate_bps(sinr, params)


def evaluate_slot(
    params: SystemParams,
    ue_xy_m: NDArray,
    channel: ChannelState,
    tasks: TaskBatch,
    decisions: SlotDecisions,
    sinr: tuple[NDArray, NDArray] | None = None,
) -> SlotOutcome:
    """The outcome of one slot of B worlds (see the module docstring for the two bases).

    ue_xy_m: (B, K, 2) metres (checked against the channel's shape). The beamformers are computed on
    channel.h_hat over the transmitting set (rho > 0) and used for both bases. sinr: the (worst-case,
    realised) SINR pair (B, K) of these decisions, mec.channel.associated_sinr_pair's, when the caller has
    it already (mec.best_response computes it once for candidates that differ in rho alone); None computes it.
    """
    _check_shapes(ue_xy_m, channel, tasks, decisions)
    m = channel.h_hat.shape[2]
    assoc = np.asarray(decisions.association)
    rho = np.asarray(decisions.rho, dtype=np.float64)
    transmitting = rho > 0.0

    if sinr is None:
        sinr_wc, sinr_real = associated_sinr_pair(channel, transmitting, assoc, params)
    else:
        sinr_wc, sinr_real = (np.asarray(s, dtype=np.float64) for s in sinr)
        if sinr_wc.shape != assoc.shape or sinr_real.shape != assoc.shape:
            raise ValueError(
                f"sinr must be two (B, K) = {assoc.shape} arrays, got {sinr_wc.shape} and {sinr_real.shape}"
            )
    rate_wc = rate_bps(sinr_wc, params)
    rate_real = rate_bps(sinr_real, params)

    f_u = uav_frequencies_hz(assoc, decisions.uav_cpu_share, decisions.uav_cpu_split, params)
    wc, real = planned_and_realised_costs(
        tasks.size_bits, rho, tasks.complexity_true_cpb, tasks.complexity_wc_cpb, rate_wc, rate_real, f_u, params
    )

    err_own = _at_association(channel.h_true, assoc)
    err_own -= _at_association(channel.h_hat, assoc)
    csi_rel_error = link_norms(err_own) / _at_association(channel.h_hat_norms, assoc)
    b = assoc.shape[0]
    served = (assoc[:, :, None] == np.arange(m)).astype(np.float64)  # (B, K, M)
    num_served = np.bincount((np.arange(b)[:, None] * m + assoc).ravel(), minlength=b * m).reshape(b, m)
    return SlotOutcome(
        transmitting=transmitting,
        sinr_wc=sinr_wc,
        sinr_real=sinr_real,
        rate_wc_bps=rate_wc,
        rate_real_bps=rate_real,
        ue_freq_hz=wc.ue_freq_hz,
        uav_freq_hz=f_u,
        delay_wc_s=wc.delay_s,
        delay_real_s=real.delay_s,
        deadline_met_wc=meets_deadline(wc.delay_s, params),
        deadline_met_real=meets_deadline(real.delay_s, params),
        energy_local_j=real.local_energy_j,
        energy_offload_j=real.transmission_energy_j,
        energy_uav_compute_ue_j=real.uav_compute_energy_j,
        energy_local_wc_j=wc.local_energy_j,
        energy_offload_wc_j=wc.transmission_energy_j,
        energy_uav_compute_ue_wc_j=wc.uav_compute_energy_j,
        csi_rel_error=csi_rel_error,
        energy_uav_compute_j=np.einsum("bk,bkm->bm", real.uav_compute_energy_j, served),
        energy_uav_compute_wc_j=np.einsum("bk,bkm->bm", wc.uav_compute_energy_j, served),
        num_served=num_served.astype(np.int64, copy=False),
    )
