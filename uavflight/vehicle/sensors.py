"""The vehicle's navigation sensors: GNSS position fixes with their noise (a baro-aided altitude vertically).

The noise is the sensor's, so it is configured with the vehicle (``MultirotorParams.gnss``); the ground's
Kalman filter takes the same figures as its measurement covariance, as a ground station would take the
receiver's data-sheet accuracy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from uavflight.checks import require_positive
from uavflight.streams import WorldNormals

# CEP (the radius holding half of the fixes) of a circular normal error is sqrt(2 ln 2) sigma per axis.
_CEP_PER_SIGMA = float(np.sqrt(2.0 * np.log(2.0)))


@dataclass(frozen=True)
class PositionFixNoise:
    """The noise of a position fix, per axis (m, one sigma)."""

    # Standalone GNSS: u-blox NEO-M8 data sheet (UBX-15031086), horizontal accuracy 2.5 m CEP;
    # sigma = CEP / sqrt(2 ln 2), about 2.1 m per horizontal axis.
    horizontal_sigma_m: float = 2.5 / _CEP_PER_SIGMA
    # Baro-aided altitude: Bosch BMP388 data sheet, relative pressure accuracy +-0.08 hPa (+-0.66 m);
    # taken as about 1.3 sigma, 0.5 m.
    vertical_sigma_m: float = 0.5

    def __post_init__(self) -> None:
        require_positive(self, ("horizontal_sigma_m", "vertical_sigma_m"))

    @property
    def sigma_ned_m(self) -> NDArray[np.float64]:
        """(3,) sigma per axis, north, east, down."""
        return np.array([self.horizontal_sigma_m, self.horizontal_sigma_m, self.vertical_sigma_m])

    @property
    def covariance_m2(self) -> NDArray[np.float64]:
        """(3, 3) R, the measurement covariance."""
        return np.diag(self.sigma_ned_m**2)


def draw_position_fix_noise(
    rng: np.random.Generator | WorldNormals, n: int, noise: PositionFixNoise = PositionFixNoise()
) -> NDArray[np.float64]:
    """(n, 3) NED position-fix errors for n fixes (what telemetry adds to the true positions).

    rng: one generator for every fix, or WorldNormals of n vehicles, each world's fixes from its own.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
        raise ValueError(f"n = {n!r}: must be an integer >= 0")
    if isinstance(rng, np.random.Generator):
        rng = WorldNormals([rng], int(n))
    if not isinstance(rng, WorldNormals) or rng.num_vehicles != n:
        raise ValueError(f"rng = {rng!r}: must be a numpy.random.Generator or WorldNormals of n = {n} vehicles")
    return rng.fill(np.empty((int(n), 3)), axis=0) * noise.sigma_ned_m
