"""The convex step of the DRL+CVX benchmark: each UE's best partition rho for a given rate and UAV CPU.

Per UE, with the worst-case complexity c (= c_wc), worst-case rate R, UAV clock f_u, deadline T and UE
clock limit f_max, the planned weighted energy over rho in [0, 1] is

    E(rho) = E_l + E_o + omega E_u = A (1 - rho)^3 + G rho,
    A = kappa c^3 d^3 / T^2            (DVFS: f_k = (1 - rho) d c / T on the feasible set),
    G = p d / R + omega kappa c d f_u^2,

convex (E'' = 6 A (1 - rho) >= 0), with its stationary point at rho_s = 1 - sqrt(G / (3 A)). The worst-case
deadline gives an interval of rho:
    offloaded part:  rho d a <= T, a = 1/R + c/f_u (seconds per offloaded bit)  ->  rho <= T / (d a)
    local part:      (1 - rho) d c / f_max <= T                                 ->  rho >= 1 - T f_max / (d c)
so rho* = clip(rho_s, lo, hi) when lo <= hi. Otherwise no rho meets the deadline and rho* is the one with
the least worst-case delay max(T, rho d a, (1 - rho) d c / f_max): where the rising offload line meets
the falling local one, rho_x = (c / f_max) / (a + c / f_max). With R = 0 or f_u = 0, a = inf: nothing can
be offloaded and rho* = 0.
"""

from __future__ import annotations

from enum import Enum

import numpy as np
from numpy.typing import NDArray

from mec.channel import ChannelState, EstimatedCsi
from mec.computing import uav_frequencies_hz
from mec.outcome import worst_case_rates
from mec.params import SystemParams
from mec.tasks import KnownTasks, TaskBatch


class PartitionRule(Enum):
    """Who sets each UE's partition rho in the environment.

    LEARNED: the UE agents' rho (their action, docs/model.md). CONVEX: the DRL+CVX benchmark's convex step,
    ``planned_partition`` every slot on the association the UEs chose and the CPU the UAVs gave; the UE
    action's rho component is then ignored.
    """

    LEARNED = "learned"
    CONVEX = "convex"


def _check(name: str, x: NDArray, shape: tuple[int, ...] | None, positive: bool) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or (shape is not None and a.shape != shape):
        raise ValueError(
            f"{name} must be (B, K){'' if shape is None else f' = {shape}'}, got shape {a.shape}"
        )
    bad = (a <= 0) if positive else (a < 0)
    if not np.all(np.isfinite(a)) or np.any(bad):
        raise ValueError(f"{name} must be finite and {'> 0' if positive else '>= 0'} everywhere")
    return a


def _inverse(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """1 / x with 1 / 0 = +inf, without a division warning."""
    out = np.full(x.shape, np.inf)
    np.divide(1.0, x, out=out, where=x > 0)
    return out


def optimal_partition(
    size_bits: NDArray,
    complexity_wc_cpb: NDArray,
    rate_wc_bps: NDArray,
    uav_freq_hz: NDArray,
    params: SystemParams,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """rho* (B, K) in [0, 1] minimising the planned weighted energy under the worst-case deadline.

    size_bits, complexity_wc_cpb: (B, K), > 0. rate_wc_bps, uav_freq_hz: (B, K), >= 0 (the worst-case
    rate at the associated UAV and the clock that UAV gives the UE). Returns (rho, feasible): feasible
    says whether rho meets the worst-case deadline; where it is False, rho minimises the worst-case delay.
    """
    d = _check("size_bits", size_bits, None, positive=True)
    c = _check("complexity_wc_cpb", complexity_wc_cpb, d.shape, positive=True)
    rate = _check("rate_wc_bps", rate_wc_bps, d.shape, positive=False)
    f_u = _check("uav_freq_hz", uav_freq_hz, d.shape, positive=False)
    t_max = params.deadline_s
    f_max = params.compute.ue_cpu_max_hz
    kappa = params.compute.switched_capacitance
    power_w = params.channel.ue_tx_power_w
    omega = params.reward.energy_weight

    s_per_bit_local = c / f_max
    s_per_bit_offload = _inverse(rate) + c * _inverse(f_u)  # a; +inf when either stage is stopped
    lo = np.maximum(0.0, 1.0 - t_max / (d * s_per_bit_local))
    hi = np.minimum(1.0, t_max / (d * s_per_bit_offload))
    feasible = lo <= hi

    cubic = kappa * c**3 * d**3 / t_max**2
    linear = power_w * d * _inverse(rate) + omega * kappa * c * d * f_u**2
    stationary = 1.0 - np.sqrt(linear / (3.0 * cubic))
    best_feasible = np.minimum(np.maximum(stationary, lo), hi)
    least_delay = s_per_bit_local / (s_per_bit_offload + s_per_bit_local)
    rho = np.where(feasible, best_feasible, least_delay)
    return rho, feasible


def planned_partition(
    params: SystemParams,
    channel: ChannelState | EstimatedCsi,
    tasks: TaskBatch | KnownTasks,
    association: NDArray,
    cpu_share: NDArray,
    cpu_split: NDArray,
) -> NDArray[np.float64]:
    """rho* (B, K) of optimal_partition on what the agents can plan with: the worst-case rates on the
    estimated CSI as if every UE transmitted (the conservative plan of mec.outcome.worst_case_rates), the
    worst-case complexities, and the clock each UE gets from its UAV's CPU share and split (B, M), (B, M, K).

    Of the channel and the tasks it reads only what a planner knows (h_hat, eps_abs; sizes, c_hat, eps_z).
    """
    association = np.asarray(association)
    everyone = np.ones(association.shape, dtype=bool)
    rate_wc = worst_case_rates(params, channel, association, everyone)
    f_u = uav_frequencies_hz(association, cpu_share, cpu_split, params)
    rho, _ = optimal_partition(tasks.size_bits, tasks.complexity_wc_cpb, rate_wc, f_u, params)
    return rho
