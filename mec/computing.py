"""Delays and energies of docs/model.md "Tasks and computing", batched: every array is (B, K), one entry per UE.

A task of d bits splits into d^o = rho d offloaded and d^l = (1 - rho) d local bits.
    local:   t^l = d^l c / f_k,     E^l = kappa d^l c f_k^2,  f_k = min(f_k,max, d^l c_wc / t^max) (DVFS)
    uplink:  t^o = d^o / R,         E^o = p t^o
    UAV:     t^u = c d^o / f^u,     E^u = kappa c d^o (f^u)^2
    service: t = max(t^o + t^u, t^l)
DVFS picks the slowest frequency that meets the deadline for the worst-case complexity c_wc (the UE
plans with what it knows), and the same frequency then runs the true complexity.

Nothing to do costs nothing: 0 bits give a delay and an energy of 0 whatever the rate or frequency.
Bits that cannot move (R = 0) or be computed (f = 0) give an infinite delay; dividing is guarded, so
no NaN and no division warning comes out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mec.params import SystemParams

#: Relative slack of the deadline check. DVFS runs the local part in exactly t^max, and the partition
#: puts rho on the ends of its feasible interval, so a delay "equal" to the deadline is the common case
#: and must not fail on the last bit of rounding.
DEADLINE_RTOL = 1e-9


def _nonnegative(name: str, x: NDArray) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=np.float64)
    if not (a >= 0).all():  # NaN fails the comparison too
        raise ValueError(f"{name} must be >= 0 and not NaN")
    return a


def _ratio(num: NDArray[np.float64], den: NDArray[np.float64]) -> NDArray[np.float64]:
    """num / den for num, den >= 0, with 0 / anything = 0 and positive / 0 = +inf, without a warning."""
    if num.shape != den.shape:
        num, den = np.broadcast_arrays(num, den)
    out = np.full(num.shape, np.inf)
    # A positive amount over a subnormal speed overflows to +inf, which is the answer (as over 0).
    with np.errstate(over="ignore"):
        np.divide(num, den, out=out, where=den > 0)
    np.copyto(out, 0.0, where=num == 0)
    return out


def work_time_s(amount: NDArray, speed: NDArray) -> NDArray[np.float64]:
    """amount / speed with 0 / anything = 0 and positive / 0 = +inf (bits over bit/s, cycles over Hz)."""
    return _ratio(_nonnegative("amount", amount), _nonnegative("speed", speed))


def split_bits(size_bits: NDArray, rho: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(local_bits, offload_bits) = ((1 - rho) d, rho d) for sizes d >= 0 and partitions rho in [0, 1]."""
    d = _nonnegative("size_bits", size_bits)
    r = np.asarray(rho, dtype=np.float64)
    if not ((r >= 0) & (r <= 1)).all():  # NaN fails both
        raise ValueError("rho must lie in [0, 1]")
    offload = r * d
    return d - offload, offload


def dvfs_frequency_hz(
    local_bits: NDArray, complexity_wc_cpb: NDArray, params: SystemParams
) -> NDArray[np.float64]:
    """f_k = min(f_k,max, d^l c_wc / t^max): the slowest UE clock that meets the worst-case deadline (Hz)."""
    cycles = _nonnegative("local_bits", local_bits) * _nonnegative("complexity_wc_cpb", complexity_wc_cpb)
    return np.minimum(params.compute.ue_cpu_max_hz, cycles / params.deadline_s)


def local_delay_s(local_bits: NDArray, complexity_cpb: NDArray, ue_freq_hz: NDArray) -> NDArray[np.float64]:
    """t^l = d^l c / f_k in seconds."""
    return work_time_s(
        _nonnegative("local_bits", local_bits) * _nonnegative("complexity_cpb", complexity_cpb), ue_freq_hz
    )


def local_energy_j(
    local_bits: NDArray, complexity_cpb: NDArray, ue_freq_hz: NDArray, params: SystemParams
) -> NDArray[np.float64]:
    """E^l = kappa d^l c f_k^2 in joules."""
    cycles = _nonnegative("local_bits", local_bits) * _nonnegative("complexity_cpb", complexity_cpb)
    f = _nonnegative("ue_freq_hz", ue_freq_hz)
    return params.compute.switched_capacitance * cycles * f * f


def transmission_delay_s(offload_bits: NDArray, rate_bps: NDArray) -> NDArray[np.float64]:
    """t^o = d^o / R in seconds (+inf for bits over a zero rate)."""
    return work_time_s(offload_bits, rate_bps)


def transmission_energy_j(
    offload_bits: NDArray, rate_bps: NDArray, params: SystemParams
) -> NDArray[np.float64]:
    """E^o = p t^o in joules (+inf for bits over a zero rate: the limit of p d^o / R as R -> 0)."""
    return params.channel.ue_tx_power_w * transmission_delay_s(offload_bits, rate_bps)


def uav_compute_delay_s(
    offload_bits: NDArray, complexity_cpb: NDArray, uav_freq_hz: NDArray
) -> NDArray[np.float64]:
    """t^u = c d^o / f^u in seconds (+inf for bits given no CPU)."""
    cycles = _nonnegative("offload_bits", offload_bits) * _nonnegative("complexity_cpb", complexity_cpb)
    return work_time_s(cycles, uav_freq_hz)


def uav_compute_energy_j(
    offload_bits: NDArray, complexity_cpb: NDArray, uav_freq_hz: NDArray, params: SystemParams
) -> NDArray[np.float64]:
    """E^u of one UE's task: kappa c d^o (f^u)^2 in joules (0 when the UAV gives it no CPU)."""
    cycles = _nonnegative("offload_bits", offload_bits) * _nonnegative("complexity_cpb", complexity_cpb)
    f = _nonnegative("uav_freq_hz", uav_freq_hz)
    return params.compute.switched_capacitance * cycles * f * f


def service_delay_s(transmission_s: NDArray, uav_compute_s: NDArray, local_s: NDArray) -> NDArray[np.float64]:
    """t = max(t^o + t^u, t^l): the offloaded and the local part run in parallel."""
    return np.maximum(np.asarray(transmission_s) + np.asarray(uav_compute_s), np.asarray(local_s))


def meets_deadline(delay_s: NDArray, params: SystemParams) -> NDArray[np.bool_]:
    """delay <= t^max, with the relative slack DEADLINE_RTOL for rounding."""
    return np.asarray(delay_s) <= params.deadline_s * (1.0 + DEADLINE_RTOL)


def uav_frequencies_hz(
    association: NDArray, uav_cpu_share: NDArray, uav_cpu_split: NDArray, params: SystemParams
) -> NDArray[np.float64]:
    """f^u_k,m given to each UE k by its UAV m = association[k]: (B, K) Hz.

    uav_cpu_share: (B, M), the share of f_u,max UAV m uses. uav_cpu_split: (B, M, K) weights >= 0; only
    the weights of the UEs UAV m serves count, normalised over them. A UAV whose served UEs all have
    weight 0 gives none of them CPU.
    """
    assoc = np.asarray(association)
    share = np.asarray(uav_cpu_share, dtype=np.float64)
    split = np.asarray(uav_cpu_split, dtype=np.float64)
    if assoc.ndim != 2 or not np.issubdtype(assoc.dtype, np.integer):
        raise ValueError(f"association must be a (B, K) integer array, got {assoc.dtype} {assoc.shape}")
    b, k = assoc.shape
    if share.ndim != 2 or share.shape[0] != b:
        raise ValueError(f"uav_cpu_share must be (B = {b}, M), got shape {share.shape}")
    m = share.shape[1]
    if split.shape != (b, m, k):
        raise ValueError(f"uav_cpu_split must be (B, M, K) = {(b, m, k)}, got shape {split.shape}")
    if assoc.size and (assoc.min() < 0 or assoc.max() >= m):
        raise ValueError(f"association must lie in [0, {m})")
    own_uav = np.arange(b)[:, None] * m + assoc  # each UE's (world, UAV) row of the (B M) figures
    weight_own = split.reshape(b * m * k).take(own_uav * k + np.arange(k))  # (B, K): k's weight at its UAV
    served = assoc[:, :, None] == np.arange(m)  # (B, K, M)
    total = np.einsum("bkm,bk->bm", served, weight_own)  # (B, M), sum of the served UEs' weights
    total_own = total.reshape(b * m).take(own_uav)
    share_own = share.reshape(b * m).take(own_uav)
    fraction = np.zeros((b, k))
    np.divide(weight_own, total_own, out=fraction, where=total_own > 0)
    return params.compute.uav_cpu_max_hz * share_own * fraction


@dataclass(frozen=True)
class ServiceCost:
    """Delays (s) and energies (J) of each UE's task on one basis (worst case or realised), all (B, K)."""

    ue_freq_hz: NDArray[np.float64]
    local_delay_s: NDArray[np.float64]
    transmission_delay_s: NDArray[np.float64]
    uav_compute_delay_s: NDArray[np.float64]
    delay_s: NDArray[np.float64]
    local_energy_j: NDArray[np.float64]
    transmission_energy_j: NDArray[np.float64]
    uav_compute_energy_j: NDArray[np.float64]


def service_cost(
    size_bits: NDArray,
    rho: NDArray,
    complexity_cpb: NDArray,
    complexity_wc_cpb: NDArray,
    rate_bps: NDArray,
    uav_freq_hz: NDArray,
    params: SystemParams,
) -> ServiceCost:
    """Every delay and energy of the tasks (B, K) for a given complexity and rate.

    complexity_cpb and rate_bps say which basis: (c_wc, R_wc) gives the robust plan, (c_true, R_real)
    what is really spent. complexity_wc_cpb sets the DVFS clock in both, as the UE sets it before it runs.
    """
    local_bits, offload_bits = split_bits(size_bits, rho)
    c = _nonnegative("complexity_cpb", complexity_cpb)
    c_wc = _nonnegative("complexity_wc_cpb", complexity_wc_cpb)
    rate = _nonnegative("rate_bps", rate_bps)
    f_u = _nonnegative("uav_freq_hz", uav_freq_hz)
    f_k = np.minimum(params.compute.ue_cpu_max_hz, local_bits * c_wc / params.deadline_s)
    return _cost(local_bits, offload_bits, c, f_k, rate, f_u, params)


def planned_and_realised_costs(
    size_bits: NDArray,
    rho: NDArray,
    complexity_true_cpb: NDArray,
    complexity_wc_cpb: NDArray,
    rate_wc_bps: NDArray,
    rate_real_bps: NDArray,
    uav_freq_hz: NDArray,
    params: SystemParams,
) -> tuple[ServiceCost, ServiceCost]:
    """(service_cost on the worst-case basis (c_wc, R_wc), service_cost on the realised one (c_true,
    R_real)): the same numbers as the two calls, with the checks, the split and the DVFS clock shared."""
    local_bits, offload_bits = split_bits(size_bits, rho)
    c_true = _nonnegative("complexity_true_cpb", complexity_true_cpb)
    c_wc = _nonnegative("complexity_wc_cpb", complexity_wc_cpb)
    rate_wc = _nonnegative("rate_wc_bps", rate_wc_bps)
    rate_real = _nonnegative("rate_real_bps", rate_real_bps)
    f_u = _nonnegative("uav_freq_hz", uav_freq_hz)
    f_k = np.minimum(params.compute.ue_cpu_max_hz, local_bits * c_wc / params.deadline_s)
    planned = _cost(local_bits, offload_bits, c_wc, f_k, rate_wc, f_u, params)
    return planned, _cost(local_bits, offload_bits, c_true, f_k, rate_real, f_u, params)


def _cost(
    local_bits: NDArray,
    offload_bits: NDArray,
    c: NDArray,
    f_k: NDArray,
    rate: NDArray,
    f_u: NDArray,
    params: SystemParams,
) -> ServiceCost:
    # The arithmetic of the functions above, inlined on checked inputs (this runs twice every slot).
    kappa = params.compute.switched_capacitance
    local_cycles = local_bits * c
    uav_cycles = offload_bits * c
    t_l = _ratio(local_cycles, f_k)
    t_o = _ratio(offload_bits, rate)
    t_u = _ratio(uav_cycles, f_u)
    return ServiceCost(
        ue_freq_hz=f_k,
        local_delay_s=t_l,
        transmission_delay_s=t_o,
        uav_compute_delay_s=t_u,
        delay_s=np.maximum(t_o + t_u, t_l),
        local_energy_j=kappa * local_cycles * f_k * f_k,
        transmission_energy_j=params.channel.ue_tx_power_w * t_o,
        uav_compute_energy_j=kappa * uav_cycles * f_u * f_u,
    )
