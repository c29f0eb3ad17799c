"""Rotary-wing propulsion power P(V) and its integral over a flown speed profile.

The model is Zeng, Xu and Zhang, "Energy Minimization for Wireless Communication With Rotary-Wing UAV",
IEEE TWC 18(4), 2019, eq. (12), with the paper's Table I values:

    P(V) = P1 (1 + 3 V^2 / U_tip^2) + P2 (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2)
           + 1/2 d0 rho_air s A0 V^3

V is the horizontal airspeed; with no wind it is the ground speed the paper uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavflight.checks import require_positive


@dataclass(frozen=True)
class RotorcraftPowerParams:
    """Parameters of the rotary-wing power model (SI units)."""

    blade_profile_power_w: float = 59.03  # P1, Table I
    induced_power_w: float = 79.07  # P2, Table I (induced power in hover)
    tip_speed_mps: float = 120.0  # U_tip, Table I
    mean_induced_velocity_mps: float = 3.6  # v0, Table I (mean rotor induced velocity in hover)
    # d0 and rho_air are not in the paper; Zeng, Xu, Zhang 2019, Table I, use these.
    fuselage_drag_ratio: float = 0.6  # d0
    air_density_kgpm3: float = 1.225  # rho_air (kept apart from the channel's path gain, see MODEL.md)
    rotor_solidity: float = 0.05  # s, Table I (the paper's "g")
    rotor_disc_area_m2: float = 0.503  # A0, Table I (its unit m/s^2 is a typo)

    def __post_init__(self) -> None:
        require_positive(
            self,
            (
                "blade_profile_power_w",
                "induced_power_w",
                "tip_speed_mps",
                "mean_induced_velocity_mps",
                "fuselage_drag_ratio",
                "air_density_kgpm3",
                "rotor_solidity",
                "rotor_disc_area_m2",
            ),
        )


def propulsion_power_w(
    speed_mps: ArrayLike, params: RotorcraftPowerParams = RotorcraftPowerParams()
) -> NDArray[np.float64]:
    """P(V) in watts for each speed (any shape; speeds are norms, so they must be >= 0)."""
    v = np.asarray(speed_mps, dtype=np.float64)
    if np.any(~np.isfinite(v)) or np.any(v < 0):
        raise ValueError("speed_mps must be finite and >= 0 (it is the norm of the velocity)")
    p = params
    v2 = v * v
    v0_2 = p.mean_induced_velocity_mps**2
    blade = p.blade_profile_power_w * (1.0 + 3.0 * v2 / p.tip_speed_mps**2)
    # sqrt(1 + x^2) - x with x = V^2 / (2 v0^2) loses digits at high speed; 1 / (sqrt(1 + x^2) + x) does not.
    x = v2 / (2.0 * v0_2)
    induced = p.induced_power_w * np.sqrt(1.0 / (np.sqrt(1.0 + x * x) + x))
    parasite = 0.5 * p.fuselage_drag_ratio * p.air_density_kgpm3 * p.rotor_solidity * p.rotor_disc_area_m2 * v2 * v
    return blade + induced + parasite


def propulsion_energy_j(
    times_s: ArrayLike,
    speed_mps: ArrayLike,
    params: RotorcraftPowerParams = RotorcraftPowerParams(),
) -> NDArray[np.float64]:
    """Integral of P(|v(t)|) over sampled speeds, by the trapezoidal rule along the last axis.

    times_s: (T,) increasing sample times. speed_mps: (..., T) speeds at those times.
    Returns the energy in joules with the leading shape of speed_mps.
    """
    t = np.asarray(times_s, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"times_s must be a 1-D array of at least 2 samples, got shape {t.shape}")
    if v.shape[-1] != t.size:
        raise ValueError(f"speed_mps has {v.shape[-1]} samples on its last axis, times_s has {t.size}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("times_s must be strictly increasing")
    return np.trapezoid(propulsion_power_w(v, params), t, axis=-1)
