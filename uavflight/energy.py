"""Rotary-wing propulsion power P(V) and its integral over a flown speed profile.

The model is Zeng, Xu and Zhang, "Energy Minimization for Wireless Communication With Rotary-Wing UAV",
IEEE TWC 18(4), 2019, eq. (12), with the paper's Table I values:

    P(V) = P1 (1 + 3 V^2 / U_tip^2) + P2 (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2)
           + 1/2 d0 rho_air s A0 V^3

V is the horizontal airspeed; with no wind it is the ground speed the paper uses.

The parameters are the rotorcraft's, one set for this model and for the simulated vehicle's dynamics
(docs/model.md, "One airframe"): its mass, its fuselage drag area S_FP = d0 s A0 and the air density fly the
vehicle and price its flight alike. Table I gives P1, P2 and v0 for Zeng's aircraft (W = 20 N) at sea-level
density (1.225 kg/m^3); at another weight or density they follow Zeng's eqs. (7)-(8): the blade-profile power
P1 = delta/8 rho s A Omega^3 R^3 is proportional to rho, the hover induced power P2 = (1 + k) W^1.5 / sqrt(2 rho A)
to W^1.5 / sqrt(rho), and the hover induced velocity v0 = sqrt(W / (2 rho A)) to sqrt(W / rho). At the reference
weight and density the factors are exactly 1, so the defaults are Table I's numbers bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavflight.checks import require_nonnegative, require_positive

#: Standard gravity g0 (CGPM 1901, ISO 80000-3), m/s^2.
STANDARD_GRAVITY_MPS2 = 9.80665
#: Zeng, Xu, Zhang 2019's aircraft, at which Table I's P1, P2 and v0 hold: weight W = 20 N ...
REFERENCE_MASS_KG = 20.0 / STANDARD_GRAVITY_MPS2
#: ... in sea-level air (Zeng 2019, Table I).
REFERENCE_AIR_DENSITY_KGPM3 = 1.225


@dataclass(frozen=True)
class RotorcraftPowerParams:
    """The rotorcraft, for the power model and the vehicle dynamics alike (SI units; module docstring)."""

    blade_profile_power_w: float = 59.03  # P1, Table I, at the reference density
    induced_power_w: float = 79.07  # P2, Table I (induced power in hover), at the reference weight and density
    tip_speed_mps: float = 120.0  # U_tip, Table I
    mean_induced_velocity_mps: float = 3.6  # v0, Table I (mean rotor induced velocity in hover), at the reference
    # d0 and rho_air are not in the paper; Zeng, Xu, Zhang 2019, Table I, use these.
    fuselage_drag_ratio: float = 0.6  # d0
    air_density_kgpm3: float = REFERENCE_AIR_DENSITY_KGPM3  # rho_air (apart from the channel's path gain)
    rotor_solidity: float = 0.05  # s, Table I (the paper's "g")
    rotor_disc_area_m2: float = 0.503  # A0, Table I (its unit m/s^2 is a typo)
    mass_kg: float = REFERENCE_MASS_KG  # W / g0 with Zeng 2019's W = 20 N

    def __post_init__(self) -> None:
        require_positive(
            self,
            (
                "blade_profile_power_w",
                "induced_power_w",
                "tip_speed_mps",
                "mean_induced_velocity_mps",
                "air_density_kgpm3",
                "rotor_solidity",
                "rotor_disc_area_m2",
                "mass_kg",
            ),
        )
        # d0 = 0 is a body without fuselage drag: no parasite power, no drag force.
        require_nonnegative(self, ("fuselage_drag_ratio",))

    @property
    def weight_n(self) -> float:
        return self.mass_kg * STANDARD_GRAVITY_MPS2

    @property
    def fuselage_drag_area_m2(self) -> float:
        """S_FP = d0 s A0, Zeng 2019 eq. (11): the drag D = 1/2 rho S_FP V^2 the parasite power pays for."""
        return self.fuselage_drag_ratio * self.rotor_solidity * self.rotor_disc_area_m2

    @property
    def drag_coefficient_per_m(self) -> float:
        """k in a_drag = -k |v_air| v_air: 1/2 rho S_FP / m (1/m)."""
        return 0.5 * self.air_density_kgpm3 * self.fuselage_drag_area_m2 / self.mass_kg

    def scaled_powers(self) -> tuple[float, float, float]:
        """(P1 W, P2 W, v0 m/s) at this weight and density (module docstring; Table I's at the reference)."""
        weight = self.mass_kg / REFERENCE_MASS_KG
        density = self.air_density_kgpm3 / REFERENCE_AIR_DENSITY_KGPM3
        return (
            self.blade_profile_power_w * density,
            self.induced_power_w * weight**1.5 / math.sqrt(density),
            self.mean_induced_velocity_mps * math.sqrt(weight / density),
        )


def propulsion_power_w(
    speed_mps: ArrayLike, params: RotorcraftPowerParams = RotorcraftPowerParams()
) -> NDArray[np.float64]:
    """P(V) in watts for each speed (any shape; speeds are norms, so they must be >= 0)."""
    v = np.asarray(speed_mps, dtype=np.float64)
    if np.any(~np.isfinite(v)) or np.any(v < 0):
        raise ValueError("speed_mps must be finite and >= 0 (it is the norm of the velocity)")
    p = params
    p1, p2, v0 = p.scaled_powers()
    v2 = v * v
    v0_2 = v0**2
    blade = p1 * (1.0 + 3.0 * v2 / p.tip_speed_mps**2)
    # sqrt(1 + x^2) - x with x = V^2 / (2 v0^2) loses digits at high speed; 1 / (sqrt(1 + x^2) + x) does not.
    x = v2 / (2.0 * v0_2)
    induced = p2 * np.sqrt(1.0 / (np.sqrt(1.0 + x * x) + x))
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
