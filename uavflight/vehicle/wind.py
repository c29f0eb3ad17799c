"""Wind for a batch of vehicles: a mean wind plus gusts, each gust axis a first-order Gauss-Markov process.

The gust model is the Dryden spectrum's first-order form. Its longitudinal component has exactly the
transfer function sigma * sqrt(2 L / (pi V)) / (1 + (L / V) s), i.e. a Gauss-Markov process with standard
deviation sigma and correlation time tau = L / V; the lateral and vertical Dryden components are
second-order, and here take the same first-order shape with their own sigma and L ("Dryden-like").
Under Taylor's frozen-turbulence hypothesis the field is carried past the vehicle by the wind, so V is
the advection speed of the air mass, not the vehicle's own speed (a hovering multirotor still sees gusts).

Defaults: MIL-HDBK-1797 (MIL-F-8785C) low-altitude Dryden at the paper's altitude H, light turbulence
(wind speed at 20 ft, W20 = 15 kt). With h in feet:
    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2,
    sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4.

Each step's gust is the exact discretisation g[k+1] = phi g[k] + sigma sqrt(1 - phi^2) n[k], phi =
exp(-dt / tau), n ~ N(0, 1), seeded; the gust starts from its stationary distribution, so its statistics do
not depend on time. Wind is off by default (``WindModel.CALM``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from uavflight.checks import require_enum, require_finite, require_nonnegative, require_positive
from uavflight.guidance.limits import KinematicLimits
from uavflight.streams import WorldNormals

_FEET_PER_M = 1.0 / 0.3048
_KNOT_MPS = 1852.0 / 3600.0


class WindModel(Enum):
    """Which wind the vehicles fly in."""

    CALM = "calm"  # still air
    MEAN_AND_GUSTS = "mean_and_gusts"  # a constant mean wind plus Dryden-like gusts


@dataclass(frozen=True)
class DrydenLowAltitude:
    """Low-altitude Dryden gust intensities and length scales (MIL-HDBK-1797), SI units."""

    sigma_horizontal_mps: float
    sigma_vertical_mps: float
    length_horizontal_m: float
    length_vertical_m: float

    @classmethod
    def at(cls, altitude_m: float, wind_speed_20ft_mps: float) -> DrydenLowAltitude:
        """The model at an altitude (valid below 1000 ft, about 305 m) for a wind speed at 20 ft."""
        h_ft = altitude_m * _FEET_PER_M
        if not 10.0 <= h_ft <= 1000.0:
            raise ValueError(f"altitude_m = {altitude_m!r}: low-altitude Dryden holds for 10-1000 ft")
        base = 0.177 + 0.000823 * h_ft
        sigma_w = 0.1 * wind_speed_20ft_mps
        return cls(
            sigma_horizontal_mps=sigma_w / base**0.4,
            sigma_vertical_mps=sigma_w,
            length_horizontal_m=h_ft / base**1.2 / _FEET_PER_M,
            length_vertical_m=altitude_m,
        )


# MIL-HDBK-1797 "light" turbulence: W20 = 15 knots, at the paper's altitude H = 200 m (Table I).
_LIGHT_W20_MPS = 15.0 * _KNOT_MPS
_DRYDEN_DEFAULT = DrydenLowAltitude.at(KinematicLimits().altitude_m, _LIGHT_W20_MPS)


@dataclass(frozen=True)
class WindParams:
    """Mean wind and gusts in local NED (m/s). Default: calm."""

    model: WindModel = WindModel.CALM
    mean_north_mps: float = 0.0
    mean_east_mps: float = 0.0
    mean_down_mps: float = 0.0
    gust_sigma_horizontal_mps: float = _DRYDEN_DEFAULT.sigma_horizontal_mps  # about 0.88 m/s
    gust_sigma_vertical_mps: float = _DRYDEN_DEFAULT.sigma_vertical_mps  # about 0.77 m/s
    gust_length_horizontal_m: float = _DRYDEN_DEFAULT.length_horizontal_m  # about 298 m
    gust_length_vertical_m: float = _DRYDEN_DEFAULT.length_vertical_m  # 200 m
    # Taylor's hypothesis: the gust field passes at the air mass's speed; MIL-HDBK-1797's W20 of light
    # turbulence (15 kt), so tau is about 39 s horizontally and 26 s vertically.
    gust_advection_speed_mps: float = _LIGHT_W20_MPS

    def __post_init__(self) -> None:
        require_enum(self, "model", WindModel)
        require_finite(self, ("mean_north_mps", "mean_east_mps", "mean_down_mps"))
        require_nonnegative(self, ("gust_sigma_horizontal_mps", "gust_sigma_vertical_mps"))
        require_positive(self, ("gust_length_horizontal_m", "gust_length_vertical_m", "gust_advection_speed_mps"))

    @property
    def mean_ned_mps(self) -> NDArray[np.float64]:
        """(3,) the mean wind."""
        return np.array([self.mean_north_mps, self.mean_east_mps, self.mean_down_mps])

    @property
    def gust_sigma_ned_mps(self) -> NDArray[np.float64]:
        """(3,) the gust standard deviation per axis."""
        h, v = self.gust_sigma_horizontal_mps, self.gust_sigma_vertical_mps
        return np.array([h, h, v])

    @property
    def gust_time_constant_ned_s(self) -> NDArray[np.float64]:
        """(3,) the gust correlation time per axis, L / V."""
        h = self.gust_length_horizontal_m / self.gust_advection_speed_mps
        v = self.gust_length_vertical_m / self.gust_advection_speed_mps
        return np.array([h, h, v])


class WindField:
    """The wind each of N vehicles feels, advanced one physics step at a time; arrays are (3, N).

    Usage per block of steps: ``prepare(num_steps)`` draws that block's innovations at once; then
    ``step(k)`` for k = 0 .. num_steps - 1 moves the gusts on and leaves the wind in ``wind_ned_mps``
    (3, N). Drawing by block or a step at a time gives the same numbers (each generator is read in order).
    rng: one generator for every vehicle, or WorldNormals, each world's vehicles drawing from their own.
    """

    def __init__(
        self, num_vehicles: int, params: WindParams, dt_s: float, rng: np.random.Generator | WorldNormals
    ) -> None:
        if isinstance(num_vehicles, bool) or not isinstance(num_vehicles, int) or num_vehicles < 1:
            raise ValueError(f"num_vehicles = {num_vehicles!r}: must be an integer >= 1")
        real = isinstance(dt_s, int | float) and not isinstance(dt_s, bool)
        if not real or not math.isfinite(dt_s) or dt_s <= 0:
            raise ValueError(f"dt_s = {dt_s!r}: must be a finite number > 0")
        if not isinstance(params, WindParams):
            raise ValueError(f"params = {params!r}: must be a WindParams")
        n = num_vehicles
        self.params = params
        self.enabled = params.model is WindModel.MEAN_AND_GUSTS
        self._normals = WorldNormals([rng], n) if isinstance(rng, np.random.Generator) else rng
        if not isinstance(self._normals, WorldNormals) or self._normals.num_vehicles != n:
            raise ValueError(f"rng = {rng!r}: must be a numpy.random.Generator or WorldNormals of {n} vehicles")
        tau = params.gust_time_constant_ned_s
        self._sigma = params.gust_sigma_ned_mps[:, None]
        self._innovation_sigma = (params.gust_sigma_ned_mps * np.sqrt(-np.expm1(-2.0 * dt_s / tau)))[:, None]
        self._phi = np.repeat(np.exp(-dt_s / tau)[:, None], n, axis=1)
        self._mean = np.repeat(params.mean_ned_mps[:, None], n, axis=1)
        self.gust_ned_mps = np.zeros((3, n))
        self.wind_ned_mps = np.zeros((3, n))
        self._innovations = np.zeros((0, 3, n))
        self.reset()

    def reset(self) -> None:
        """No wind when CALM; otherwise the mean plus gusts drawn from their stationary distribution."""
        if self.enabled:
            self._normals.fill(self.gust_ned_mps, axis=1)
            self.gust_ned_mps *= self._sigma
            np.add(self._mean, self.gust_ned_mps, out=self.wind_ned_mps)
        else:
            self.gust_ned_mps.fill(0.0)
            self.wind_ned_mps.fill(0.0)

    def prepare(self, num_steps: int) -> None:
        """Draw the innovations of the next num_steps steps (nothing when calm)."""
        if not self.enabled or num_steps == 0:
            return
        if self._innovations.shape[0] < num_steps:
            self._innovations = np.empty((num_steps, *self.gust_ned_mps.shape))
        block = self._innovations[:num_steps]
        self._normals.fill(block, axis=2)
        block *= self._innovation_sigma

    def step(self, k: int) -> None:
        """Move the gusts on by one physics step with the k-th prepared innovation."""
        gust = self.gust_ned_mps
        np.multiply(gust, self._phi, out=gust)
        np.add(gust, self._innovations[k], out=gust)
        np.add(self._mean, gust, out=self.wind_ned_mps)

    def sample(self, num_steps: int) -> NDArray[np.float64]:
        """(num_steps, N, 3) the wind over the next num_steps steps (advances the field; for analysis)."""
        if isinstance(num_steps, bool) or not isinstance(num_steps, int) or num_steps < 0:
            raise ValueError(f"num_steps = {num_steps!r}: must be an integer >= 0")
        out = np.empty((num_steps, self.gust_ned_mps.shape[1], 3))
        self.prepare(num_steps)
        for k in range(num_steps):
            if self.enabled:
                self.step(k)
            out[k] = self.wind_ned_mps.T
        return out
