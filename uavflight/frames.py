"""The two frames of the project and the one place where they meet.

The MEC plane: x and y in metres over the square service region [0, X]^2, altitude z up from the ground
(``*_xyz_m``, ``*_xy_m``). MAVLink's local frame MAV_FRAME_LOCAL_NED: north, east, down in metres
(``*_ned_m``), with its origin at the region's (0, 0) corner on the ground. x points east and y north, so

    north = y, east = x, down = -z.

The geodetic home (latitude, longitude, altitude above mean sea level) sits at that origin; global
positions are a flat-earth offset from it, vectorised, that agrees with pymavlink's great-circle
``mavextra.gps_offset`` to a few centimetres over a kilometre (the tests compare the two).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavflight.checks import require_finite, require_in_range

#: ned = MEC_TO_NED @ xyz. A permutation with one sign flip; it is its own inverse.
MEC_TO_NED: NDArray[np.float64] = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
NED_TO_MEC: NDArray[np.float64] = MEC_TO_NED.T.copy()

#: Earth radius that pymavlink's mavextra uses (metres).
EARTH_RADIUS_M = 6378100.0


def xyz_to_ned(xyz_m: ArrayLike) -> NDArray[np.float64]:
    """MEC (x, y, altitude) -> local NED (north, east, down); any leading shape, last axis 3."""
    a = np.asarray(xyz_m, dtype=np.float64)
    return np.stack((a[..., 1], a[..., 0], -a[..., 2]), axis=-1)


def ned_to_xyz(ned_m: ArrayLike) -> NDArray[np.float64]:
    """Local NED (north, east, down) -> MEC (x, y, altitude); any leading shape, last axis 3."""
    a = np.asarray(ned_m, dtype=np.float64)
    return np.stack((a[..., 1], a[..., 0], -a[..., 2]), axis=-1)


@dataclass(frozen=True)
class GeoHome:
    """Geodetic position of the local origin. The default is ArduPilot SITL's CMAC home field."""

    lat_deg: float = -35.363262
    lon_deg: float = 149.165237
    alt_msl_m: float = 584.0

    def __post_init__(self) -> None:
        require_in_range(self, "lat_deg", -89.0, 89.0)
        require_in_range(self, "lon_deg", -180.0, 180.0)
        require_finite(self, ("alt_msl_m",))

    @classmethod
    def parse(cls, text: str) -> GeoHome:
        """Read 'LAT,LON,ALT' (degrees, degrees, metres above mean sea level)."""
        parts = text.split(",")
        if len(parts) != 3:
            raise ValueError(f"home {text!r}: expected LAT,LON,ALT, e.g. -35.363262,149.165237,584")
        try:
            lat, lon, alt = (float(p) for p in parts)
        except ValueError as exc:
            raise ValueError(f"home {text!r}: LAT, LON and ALT must be numbers") from exc
        return cls(lat, lon, alt)


def ned_to_geodetic(ned_m: ArrayLike, home: GeoHome) -> tuple[NDArray, NDArray, NDArray]:
    """(lat_deg, lon_deg, alt_msl_m) of local NED positions (flat-earth offset from home)."""
    a = np.asarray(ned_m, dtype=np.float64)
    dlat = np.degrees(a[..., 0] / EARTH_RADIUS_M)
    dlon = np.degrees(a[..., 1] / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))))
    return home.lat_deg + dlat, home.lon_deg + dlon, home.alt_msl_m - a[..., 2]


def geodetic_to_ned(lat_deg: ArrayLike, lon_deg: ArrayLike, alt_msl_m: ArrayLike, home: GeoHome) -> NDArray:
    """Inverse of ned_to_geodetic."""
    north = np.radians(np.asarray(lat_deg, dtype=np.float64) - home.lat_deg) * EARTH_RADIUS_M
    east = (
        np.radians(np.asarray(lon_deg, dtype=np.float64) - home.lon_deg)
        * EARTH_RADIUS_M
        * math.cos(math.radians(home.lat_deg))
    )
    down = home.alt_msl_m - np.asarray(alt_msl_m, dtype=np.float64)
    return np.stack(np.broadcast_arrays(north, east, down), axis=-1)
