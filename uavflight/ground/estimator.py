"""Ground-side state estimation: noisy position fixes from telemetry -> estimated position and velocity.

Each vehicle has a constant-velocity Kalman filter over (north, east, down) positions and velocities, the
state ordered by axis, [n, v_n, e, v_e, d, v_d] (filterpy's order_by_dim). The process noise is
filterpy's discrete white-noise acceleration model (``Q_discrete_white_noise``), with its own
acceleration sigma horizontally and vertically; the measurement is the position, with the noise of the
vehicle's GNSS sensor that the telemetry adds to the true position (``uavflight.vehicle.sensors.PositionFixNoise``:
one default, in one place).

All vehicles share one filter clock: ``update(time_s, mask, fixes)`` predicts every vehicle to time_s and
then corrects the masked ones with their fix, so vehicles may miss fixes at different times.

Two backends (``EstimatorBackend``) compute the same filter, with F and Q built by filterpy
(``kinematic_kf`` and ``Q_discrete_white_noise``) once per distinct time step (the step is keyed on the
nanosecond, so float times that differ in their last bits share one F and Q).

FILTERPY runs one ``filterpy.kalman.KalmanFilter`` per vehicle over the full 6-state model. It is the
reference, and at N = 40 it costs milliseconds per update: too slow for several fixes per slot.

BATCHED (the default) runs every vehicle at once in numpy. It uses the model's structure: F, Q and the
initial covariance are block-diagonal by axis, H picks the positions and R is diagonal, so each (6, 6)
covariance stays block-diagonal, three (2, 2) position-velocity blocks, and the filter is exactly three
independent two-state filters per vehicle. The batched backend keeps those blocks (the three distinct
entries of each, per axis and vehicle) and runs filterpy's predict (F P F^T + Q, with filterpy's F and Q
cut into blocks) as two batched matrix products, and filterpy's update (gain from S = H P H^T + R;
the Joseph-form covariance, which for this H and R reduces exactly to (I - K H) P) as element-wise array
operations; ``covariance`` assembles the (N, 6, 6) matrices. Tests hold it to the FILTERPY backend to
1e-9, and its steady state to scipy's Riccati solution.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from enum import Enum

import numpy as np
from filterpy.common import Q_discrete_white_noise, kinematic_kf
from filterpy.kalman import KalmanFilter
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import block_diag

from uavflight.checks import require_enum, require_positive
from uavflight.guidance.limits import KinematicLimits
from uavflight.vehicle.sensors import PositionFixNoise

_LIMITS = KinematicLimits()
_DEFAULT_FIX_NOISE = PositionFixNoise()
#: Indices of the positions in the filter state [n, v_n, e, v_e, d, v_d].
POSITION_INDEX = np.array([0, 2, 4])
VELOCITY_INDEX = np.array([1, 3, 5])
# Time steps are keyed on the nanosecond for the cache of F and Q, so that sums of float times that
# differ in their last bits share one entry.
_DT_DIGITS = 9


class EstimatorBackend(Enum):
    """Which implementation runs the filter."""

    BATCHED = "batched"  # numpy over all vehicles at once
    FILTERPY = "filterpy"  # one filterpy.kalman.KalmanFilter per vehicle


@dataclass(frozen=True)
class EstimatorParams:
    """Process noise and initial uncertainty of the constant-velocity filter (the measurement noise is the
    sensor's, ``uavflight.vehicle.sensors.PositionFixNoise``, given to ``PositionEstimator``)."""

    # Discrete white-noise acceleration: Bar-Shalom, Li, Kirubarajan, "Estimation with Applications to
    # Tracking and Navigation" (2001), sec. 6.3.3, choose sigma in [a_M / 2, a_M] for a target that
    # manoeuvres up to a_M; horizontally a_M = a_max (Table I), the lower end because the reference is
    # also jerk-limited.
    accel_sigma_horizontal_mps2: float = 0.5 * _LIMITS.accel_max_mps2
    # Vertically the vehicle holds its altitude; its vertical acceleration stays under 0.1 m/s^2
    # (tests/test_vehicle_dynamics.py), so a_M = 1 m/s^2 is generous and its half is taken.
    accel_sigma_vertical_mps2: float = 0.5
    # The reset position is a fix or a planned start: a few fix sigmas.
    initial_pos_sigma_m: float = 5.0
    # Nothing is known of the velocity at a reset but its bound, v_max (Table I).
    initial_vel_sigma_mps: float = _LIMITS.speed_max_mps
    backend: EstimatorBackend = EstimatorBackend.BATCHED

    def __post_init__(self) -> None:
        require_positive(
            self,
            (
                "accel_sigma_horizontal_mps2",
                "accel_sigma_vertical_mps2",
                "initial_pos_sigma_m",
                "initial_vel_sigma_mps",
            ),
        )
        require_enum(self, "backend", EstimatorBackend)


@functools.lru_cache(maxsize=64)
def transition_and_noise(
    dt_s: float, accel_sigma_horizontal_mps2: float, accel_sigma_vertical_mps2: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """F (6, 6) and Q (6, 6) of the constant-velocity model over dt_s, built with filterpy (read-only)."""
    f = kinematic_kf(dim=3, order=1, dt=dt_s, order_by_dim=True).F.copy()
    per_axis = [
        Q_discrete_white_noise(dim=2, dt=dt_s, var=sigma**2)
        for sigma in (accel_sigma_horizontal_mps2, accel_sigma_horizontal_mps2, accel_sigma_vertical_mps2)
    ]
    q = block_diag(*per_axis)
    f.setflags(write=False)
    q.setflags(write=False)
    return f, q


@functools.lru_cache(maxsize=64)
def transition_and_noise_blocks(
    dt_s: float, accel_sigma_horizontal_mps2: float, accel_sigma_vertical_mps2: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """transition_and_noise's F and Q cut into per-axis blocks, for the batched backend (read-only).

    Returns F (3, 2, 2) per axis; C (3, 3, 3) per axis, the map of a block's distinct covariance entries
    [a, b, c] (P = [[a, b], [b, c]]) to those of F P F^T; Q (3, 3, 1) per axis, Q's [a, b, c].
    """
    f6, q6 = transition_and_noise(dt_s, accel_sigma_horizontal_mps2, accel_sigma_vertical_mps2)
    f, q = (np.stack([m[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] for i in range(3)]) for m in (f6, q6))
    for blocks, full in ((f, f6), (q, q6)):
        if not np.array_equal(block_diag(*blocks), full):
            raise ValueError("the constant-velocity model is not block-diagonal by axis")
    f11, f12, f21, f22 = f[:, 0, 0], f[:, 0, 1], f[:, 1, 0], f[:, 1, 1]
    congruence = np.stack(
        [
            np.stack([f11 * f11, 2.0 * f11 * f12, f12 * f12], axis=-1),
            np.stack([f11 * f21, f11 * f22 + f12 * f21, f12 * f22], axis=-1),
            np.stack([f21 * f21, 2.0 * f21 * f22, f22 * f22], axis=-1),
        ],
        axis=1,
    )
    q_entries = np.stack([q[:, 0, 0], q[:, 0, 1], q[:, 1, 1]], axis=1)[:, :, None]
    for arr in (f, congruence, q_entries):
        arr.setflags(write=False)
    return f, congruence, q_entries


class PositionEstimator:
    """Constant-velocity Kalman filters for N vehicles, in local NED (m, m/s), on one shared clock."""

    def __init__(
        self,
        num_vehicles: int,
        params: EstimatorParams = EstimatorParams(),
        fix_noise: PositionFixNoise = _DEFAULT_FIX_NOISE,
    ) -> None:
        if isinstance(num_vehicles, bool) or not isinstance(num_vehicles, int | np.integer):
            raise ValueError(f"num_vehicles = {num_vehicles!r}: must be an integer >= 1")
        if num_vehicles < 1:
            raise ValueError(f"num_vehicles = {num_vehicles!r}: must be an integer >= 1")
        if not isinstance(params, EstimatorParams):
            raise ValueError(f"params = {params!r}: must be an EstimatorParams")
        if not isinstance(fix_noise, PositionFixNoise):
            raise ValueError(f"fix_noise = {fix_noise!r}: must be a PositionFixNoise")
        self.num_vehicles = int(num_vehicles)
        self.params = params
        self.fix_noise = fix_noise
        self._r = fix_noise.covariance_m2
        self._r_axis = fix_noise.sigma_ned_m**2  # (3,) R's diagonal
        n = self.num_vehicles
        # BATCHED, axis-major: x (3 axes, [pos, vel], N) and the covariance blocks' [a, b, c] (3, 3, N).
        self._x = np.zeros((3, 2, n))
        self._p = np.zeros((3, 3, n))
        self._r_col = self._r_axis[:, None]
        self._filters: list[KalmanFilter] = []
        if params.backend is EstimatorBackend.FILTERPY:
            for _ in range(n):
                kf = KalmanFilter(dim_x=6, dim_z=3)
                kf.H = np.zeros((3, 6))
                kf.H[np.arange(3), POSITION_INDEX] = 1.0
                kf.R = self._r.copy()
                self._filters.append(kf)
        self._time_s = 0.0
        self.reset(np.zeros((n, 3)))

    # ----- inputs ---------------------------------------------------------------------------------------

    def reset(self, pos_ned_m: ArrayLike, vel_ned_mps: ArrayLike | None = None, time_s: float = 0.0) -> None:
        """Start every filter at pos_ned_m (N, 3) and vel_ned_mps (N, 3; default 0) with the initial
        uncertainty of the parameters, at time_s."""
        n = self.num_vehicles
        every = np.ones(n, dtype=bool)
        pos = self._rows("pos_ned_m", pos_ned_m, every)
        vel = np.zeros((n, 3)) if vel_ned_mps is None else self._rows("vel_ned_mps", vel_ned_mps, every)
        self._time_s = self._time("time_s", time_s)
        x = np.zeros((n, 6))
        x[:, POSITION_INDEX] = pos
        x[:, VELOCITY_INDEX] = vel
        p0 = np.zeros(6)
        p0[POSITION_INDEX] = self.params.initial_pos_sigma_m**2
        p0[VELOCITY_INDEX] = self.params.initial_vel_sigma_mps**2
        self._x[:, 0] = pos.T
        self._x[:, 1] = vel.T
        self._p[:, 0] = self.params.initial_pos_sigma_m**2
        self._p[:, 1] = 0.0
        self._p[:, 2] = self.params.initial_vel_sigma_mps**2
        for i, kf in enumerate(self._filters):
            kf.x = x[i].reshape(6, 1).copy()
            kf.P = np.diag(p0)

    def predict_to(self, time_s: float) -> None:
        """Move every estimate on to time_s (not before the filter's time)."""
        t = self._time("time_s", time_s)
        dt = round(t - self._time_s, _DT_DIGITS)
        if dt < 0.0:
            raise ValueError(f"time_s = {time_s!r} is before the filter's time {self._time_s!r}")
        self._time_s = t
        if dt == 0.0:
            return
        sigmas = (self.params.accel_sigma_horizontal_mps2, self.params.accel_sigma_vertical_mps2)
        if self._filters:
            f, q = transition_and_noise(dt, *sigmas)
            for kf in self._filters:
                kf.predict(F=f, Q=q)
            return
        self._predict_blocks(*transition_and_noise_blocks(dt, *sigmas))

    def _predict_blocks(self, f: NDArray[np.float64], congruence: NDArray[np.float64], q: NDArray[np.float64]) -> None:
        """x = F x and P = F P F^T + Q on every axis block, as two batched matrix products."""
        self._x = f @ self._x
        self._p = congruence @ self._p + q

    def update(self, time_s: float, mask: ArrayLike, fix_pos_ned_m: ArrayLike) -> None:
        """Predict every vehicle to time_s, then correct those where mask (N,) bool is True with their row
        of fix_pos_ned_m (N, 3); the other rows are ignored."""
        n = self.num_vehicles
        m = np.asarray(mask)
        if m.shape != (n,) or m.dtype != np.bool_:
            raise ValueError(f"mask must be a bool array of shape ({n},), got {m.dtype} {m.shape}")
        z = self._rows("fix_pos_ned_m", fix_pos_ned_m, m)
        self.predict_to(time_s)
        count = np.count_nonzero(m)
        if count == 0:
            return
        if self._filters:
            for i in np.flatnonzero(m):
                self._filters[i].update(z[i].reshape(3, 1))
            return
        # Every vehicle with a fix (the usual case): a slice, not fancy indexing.
        rows = slice(None) if count == n else np.flatnonzero(m)
        self._correct(rows, z[rows])

    def _correct(self, rows: NDArray[np.intp] | slice, z: NDArray[np.float64]) -> None:
        """filterpy's KalmanFilter.update on the axis blocks of the vehicles in rows; z (k, 3) their fixes.

        With H = [1, 0] and R = r per axis: S = a + r, K = [k1, k2] = [a, b] / S. filterpy's Joseph form
        (I - K H) P (I - K H)^T + K r K^T then reduces exactly to a' = r k1, b' = r k2, c' = c - k2 b
        (e.g. (1 - k1)^2 a + r k1^2 = (r^2 a + r a^2) / S^2 = r a / S), which is what is computed.
        """
        fancy = not isinstance(rows, slice)
        x = self._x[:, :, rows] if fancy else self._x  # (3, 2, k)
        p = self._p[:, :, rows] if fancy else self._p  # (3, 3, k)
        a, b, c = p[:, 0], p[:, 1], p[:, 2]
        r = self._r_col
        s = a + r
        k1 = a / s
        k2 = b / s
        innovation = z.T - x[:, 0]
        x[:, 0] += k1 * innovation
        x[:, 1] += k2 * innovation
        c -= k2 * b
        np.multiply(r, k1, out=a)
        np.multiply(r, k2, out=b)
        if fancy:
            self._x[:, :, rows] = x
            self._p[:, :, rows] = p

    # ----- outputs --------------------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        """The time the estimates are for (s)."""
        return self._time_s

    @property
    def pos_ned_m(self) -> NDArray[np.float64]:
        """(N, 3) estimated positions."""
        return self._state()[:, POSITION_INDEX]

    @property
    def vel_ned_mps(self) -> NDArray[np.float64]:
        """(N, 3) estimated velocities."""
        return self._state()[:, VELOCITY_INDEX]

    @property
    def covariance(self) -> NDArray[np.float64]:
        """(N, 6, 6) per-vehicle covariance over [n, v_n, e, v_e, d, v_d]."""
        if self._filters:
            return np.stack([kf.P for kf in self._filters])
        cov = np.zeros((self.num_vehicles, 6, 6))
        cov[:, POSITION_INDEX, POSITION_INDEX] = self._p[:, 0].T
        cov[:, POSITION_INDEX, VELOCITY_INDEX] = self._p[:, 1].T
        cov[:, VELOCITY_INDEX, POSITION_INDEX] = self._p[:, 1].T
        cov[:, VELOCITY_INDEX, VELOCITY_INDEX] = self._p[:, 2].T
        return cov

    @property
    def pos_sigma_m(self) -> NDArray[np.float64]:
        """(N, 3) one-sigma position uncertainty per axis."""
        return np.sqrt(self.covariance[:, POSITION_INDEX, POSITION_INDEX])

    @property
    def vel_sigma_mps(self) -> NDArray[np.float64]:
        """(N, 3) one-sigma velocity uncertainty per axis."""
        return np.sqrt(self.covariance[:, VELOCITY_INDEX, VELOCITY_INDEX])

    def _state(self) -> NDArray[np.float64]:
        """(N, 6) [n, v_n, e, v_e, d, v_d]."""
        if self._filters:
            return np.stack([kf.x.reshape(6) for kf in self._filters])
        x = np.zeros((self.num_vehicles, 6))
        x[:, POSITION_INDEX] = self._x[:, 0].T
        x[:, VELOCITY_INDEX] = self._x[:, 1].T
        return x

    # ----- checks ---------------------------------------------------------------------------------------

    def _rows(self, name: str, value: ArrayLike, needed: NDArray[np.bool_]) -> NDArray[np.float64]:
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != (self.num_vehicles, 3):
            raise ValueError(f"{name} must have shape ({self.num_vehicles}, 3), got {arr.shape}")
        finite = np.isfinite(arr)
        if not finite.all():
            bad = np.flatnonzero(needed & ~finite.all(axis=1))
            if bad.size:
                raise ValueError(f"{name} holds NaN or infinite values in rows {bad.tolist()}")
        return arr

    @staticmethod
    def _time(name: str, value: float) -> float:
        real = isinstance(value, int | float | np.floating) and not isinstance(value, bool)
        if not real or not np.isfinite(value):
            raise ValueError(f"{name} = {value!r}: must be a finite number")
        return float(value)
