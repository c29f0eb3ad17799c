"""Kinematic limits of the UAVs and the validator that checks a sampled multi-UAV trajectory against them.

Norms are checked, never per-axis boxes: a UAV flying diagonally at 20 m/s is at v_max, not at 14 m/s
per axis. When velocities or accelerations are not given they are taken from forward differences of
the samples. A forward difference is the average of the derivative over the interval, and the norm of
an average never exceeds the largest norm inside it, so differencing cannot invent a violation; it can
only miss a peak that falls between samples, which is why callers sample densely.

A violation is reported once per contiguous run of samples over the limit, at the run's worst sample,
so a UAV that overspeeds for ten seconds gives one entry, not a thousand.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavflight.checks import require_nonnegative, require_positive


@dataclass(frozen=True)
class KinematicLimits:
    """Limits of the multirotor fleet (SI units; the MEC frame: x, y over [0, X]^2, altitude up)."""

    speed_max_mps: float = 20.0  # v_max, Table I (norm)
    accel_max_mps2: float = 5.0  # a_max, Table I (norm)
    # j_max is not in the paper; 5 m/s^3 is ArduPilot's horizontal jerk default (PSC_JERK_XY).
    jerk_max_mps3: float = 5.0
    separation_min_m: float = 50.0  # d_min, docs/model.md fill-in (UAV safe separation)
    region_size_m: float = 1000.0  # X, Table I
    altitude_m: float = 200.0  # H, Table I
    # How far the flown altitude may stray from H. The vehicle holds H to under a centimetre; what a
    # validator reads is telemetry with the vertical fix noise (sigma 0.5 m), and 6 sigma keeps that
    # noise alone from ever tripping it.
    altitude_tolerance_m: float = 3.0
    # How far the flown horizontal position may stray from its reference (docs/performance.md: the measured
    # p95 and max).
    tracking_tolerance_m: float = 3.0

    def __post_init__(self) -> None:
        require_positive(
            self,
            (
                "speed_max_mps",
                "accel_max_mps2",
                "jerk_max_mps3",
                "region_size_m",
                "altitude_m",
                "altitude_tolerance_m",
                "tracking_tolerance_m",
            ),
        )
        require_nonnegative(self, ("separation_min_m",))


class Quantity(Enum):
    """What a violation is about."""

    SPEED = "speed"
    ACCELERATION = "acceleration"
    JERK = "jerk"
    SEPARATION = "separation"
    REGION = "region"
    ALTITUDE = "altitude"
    TRACKING = "tracking"


#: The checks a reference (setpoint) trajectory must pass, and those a flown one must pass.
REFERENCE_CHECKS = frozenset({Quantity.SPEED, Quantity.ACCELERATION, Quantity.JERK})
FLOWN_CHECKS = frozenset({Quantity.SEPARATION, Quantity.REGION, Quantity.ALTITUDE})

# Which direction a limit runs: an upper bound is violated above it, a lower bound below it.
_LOWER_BOUNDS = frozenset({Quantity.SEPARATION})


@dataclass(frozen=True)
class Violation:
    """One excursion past a limit, at its worst sample. For SEPARATION, other_uav is the second UAV."""

    uav: int
    time_s: float
    quantity: Quantity
    value: float
    limit: float
    other_uav: int | None = None

    def describe(self) -> str:
        who = f"UAVs {self.uav} and {self.other_uav}" if self.other_uav is not None else f"UAV {self.uav}"
        relation = "<" if self.quantity in _LOWER_BOUNDS else ">"
        return f"t={self.time_s:.3f} s {who}: {self.quantity.value} {self.value:.4g} {relation} limit {self.limit:.4g}"

    def to_dict(self) -> dict:
        out = {
            "uav": self.uav,
            "time_s": self.time_s,
            "quantity": self.quantity.value,
            "value": self.value,
            "limit": self.limit,
        }
        if self.other_uav is not None:
            out["other_uav"] = self.other_uav
        return out


@dataclass(frozen=True)
class ValidationReport:
    """The outcome of a validation: the checks that were run and every violation found."""

    checked: frozenset[Quantity]
    violations: tuple[Violation, ...] = field(default_factory=tuple)
    #: Largest value seen per quantity (smallest for SEPARATION), over all UAVs and samples.
    extremes: dict[Quantity, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.violations

    def of(self, quantity: Quantity) -> tuple[Violation, ...]:
        return tuple(v for v in self.violations if v.quantity is quantity)

    def merged(self, other: ValidationReport) -> ValidationReport:
        extremes = dict(self.extremes)
        for q, value in other.extremes.items():
            if q in extremes:
                extremes[q] = min(extremes[q], value) if q in _LOWER_BOUNDS else max(extremes[q], value)
            else:
                extremes[q] = value
        ordered = sorted(self.violations + other.violations, key=lambda v: (v.time_s, v.uav))
        return ValidationReport(self.checked | other.checked, tuple(ordered), extremes)

    def summary(self) -> str:
        if self.ok:
            checks = ", ".join(sorted(q.value for q in self.checked))
            return f"ok ({checks})"
        lines = [f"{len(self.violations)} violation(s):"]
        lines += ["  " + v.describe() for v in self.violations]
        return "\n".join(lines)


def _runs_over(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, stop) index pairs of the True runs of a 1-D mask."""
    padded = np.concatenate(([False], mask, [False]))
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _upper_violations(
    quantity: Quantity, times: NDArray, values: NDArray, limit: float, slack: float
) -> list[Violation]:
    """values: (T, M) norms at times (T,). One Violation per run above limit + slack, at its peak."""
    found = []
    over = values > limit + slack
    for m in np.flatnonzero(over.any(axis=0)):
        for start, stop in _runs_over(over[:, m]):
            peak = start + int(np.argmax(values[start:stop, m]))
            found.append(Violation(int(m), float(times[peak]), quantity, float(values[peak, m]), limit))
    return found


def _given(name: str, value: ArrayLike, shape: tuple[int, ...]) -> NDArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} must have the shape of pos_xyz_m {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} holds NaN or infinite values")
    return arr


def _forward_difference(times: NDArray, samples: NDArray) -> tuple[NDArray, NDArray]:
    """Average derivative over each interval, placed at the interval's midpoint."""
    dt = np.diff(times)
    return 0.5 * (times[1:] + times[:-1]), np.diff(samples, axis=0) / dt[:, None, None]


def validate_trajectory(
    times_s: ArrayLike,
    pos_xyz_m: ArrayLike,
    limits: KinematicLimits = KinematicLimits(),
    *,
    vel_xyz_mps: ArrayLike | None = None,
    accel_xyz_mps2: ArrayLike | None = None,
    checks: frozenset[Quantity] = REFERENCE_CHECKS | FLOWN_CHECKS,
    reference_xyz_m: ArrayLike | None = None,
    rel_slack: float = 1e-9,
    uav_ids: ArrayLike | None = None,
) -> ValidationReport:
    """Check a sampled trajectory of M UAVs against the limits.

    times_s: (T,) strictly increasing. pos_xyz_m: (T, M, 3) in the MEC frame, or (T, M, 2) when there is
    no altitude (then ALTITUDE is not checked). vel_xyz_mps, accel_xyz_mps2: same shape as positions,
    when known; otherwise differentiated. reference_xyz_m: (T, M, 2 or 3) reference positions for the
    TRACKING check (horizontal distance). rel_slack: relative slack on each limit for rounding.
    uav_ids: (M,) the ids to report (default 0..M-1; MAVLink callers pass sysids).
    """
    t = np.asarray(times_s, dtype=np.float64)
    p = np.asarray(pos_xyz_m, dtype=np.float64)
    if t.ndim != 1 or t.size < 1:
        raise ValueError(f"times_s must be 1-D and non-empty, got shape {t.shape}")
    if p.ndim != 3 or p.shape[0] != t.size or p.shape[2] not in (2, 3):
        raise ValueError(f"pos_xyz_m must have shape (T={t.size}, M, 2 or 3), got {p.shape}")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise ValueError("times_s must be strictly increasing")
    for name, arr in (("pos_xyz_m", p), ("times_s", t)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} holds NaN or infinite values")
    unknown = set(checks) - set(Quantity)
    if unknown:
        raise ValueError(f"unknown checks: {unknown}")
    ids = np.arange(p.shape[1]) if uav_ids is None else np.asarray(uav_ids)
    if ids.shape != (p.shape[1],):
        raise ValueError(f"uav_ids must have shape ({p.shape[1]},), got {ids.shape}")

    horizontal = p[..., :2]
    found: list[Violation] = []
    extremes: dict[Quantity, float] = {}
    run = set(checks)

    def upper(quantity: Quantity, times: NDArray, values: NDArray, limit: float) -> None:
        if values.size:
            extremes[quantity] = float(values.max())
            found.extend(_upper_violations(quantity, times, values, limit, rel_slack * limit))

    # Derivatives: the given ones, else forward differences of the level below.
    vel_t, vel = (t, _given("vel_xyz_mps", vel_xyz_mps, p.shape)) if vel_xyz_mps is not None else (None, None)
    if vel is None and t.size > 1:
        vel_t, vel = _forward_difference(t, p)
    acc_t, acc = (t, _given("accel_xyz_mps2", accel_xyz_mps2, p.shape)) if accel_xyz_mps2 is not None else (None, None)
    if acc is None and vel is not None and vel_t.size > 1:
        acc_t, acc = _forward_difference(vel_t, vel)
    jerk_t, jerk = (None, None)
    if acc is not None and acc_t.size > 1:
        jerk_t, jerk = _forward_difference(acc_t, acc)

    if Quantity.SPEED in run and vel is not None:
        upper(Quantity.SPEED, vel_t, np.linalg.norm(vel[..., :2], axis=-1), limits.speed_max_mps)
    if Quantity.ACCELERATION in run and acc is not None:
        upper(Quantity.ACCELERATION, acc_t, np.linalg.norm(acc[..., :2], axis=-1), limits.accel_max_mps2)
    if Quantity.JERK in run and jerk is not None:
        upper(Quantity.JERK, jerk_t, np.linalg.norm(jerk[..., :2], axis=-1), limits.jerk_max_mps3)

    if Quantity.REGION in run:
        x_max = limits.region_size_m
        outside = np.linalg.norm(horizontal - np.clip(horizontal, 0.0, x_max), axis=-1)
        extremes[Quantity.REGION] = float(outside.max())
        found.extend(_upper_violations(Quantity.REGION, t, outside, 0.0, rel_slack * x_max))
    if Quantity.ALTITUDE in run and p.shape[2] == 3:
        off = np.abs(p[..., 2] - limits.altitude_m)
        upper(Quantity.ALTITUDE, t, off, limits.altitude_tolerance_m)
    if Quantity.TRACKING in run and reference_xyz_m is not None:
        ref = np.asarray(reference_xyz_m, dtype=np.float64)
        if ref.ndim != 3 or ref.shape[:2] != p.shape[:2] or ref.shape[2] not in (2, 3):
            raise ValueError(f"reference_xyz_m must have shape ({t.size}, {p.shape[1]}, 2 or 3), got {ref.shape}")
        if not np.all(np.isfinite(ref)):
            raise ValueError("reference_xyz_m holds NaN or infinite values")
        err = np.linalg.norm(horizontal - ref[..., :2], axis=-1)
        upper(Quantity.TRACKING, t, err, limits.tracking_tolerance_m)
    if Quantity.SEPARATION in run and p.shape[1] > 1:
        found.extend(_separation_violations(t, horizontal, limits.separation_min_m, rel_slack, extremes))

    # Report in the caller's ids; the pair's second UAV too.
    found = [
        Violation(
            int(ids[v.uav]),
            v.time_s,
            v.quantity,
            v.value,
            v.limit,
            None if v.other_uav is None else int(ids[v.other_uav]),
        )
        for v in found
    ]
    found.sort(key=lambda v: (v.time_s, v.uav, v.quantity.value))
    # Report only the checks that had data to run on (a single sample has no derivatives).
    checked = frozenset(q for q in run if q in extremes)
    return ValidationReport(checked, tuple(found), extremes)


def _separation_violations(
    t: NDArray, xy: NDArray, d_min: float, rel_slack: float, extremes: dict[Quantity, float]
) -> list[Violation]:
    m = xy.shape[1]
    i_idx, j_idx = np.triu_indices(m, k=1)
    dist = np.linalg.norm(xy[:, i_idx] - xy[:, j_idx], axis=-1)  # (T, pairs)
    extremes[Quantity.SEPARATION] = float(dist.min())
    found = []
    under = dist < d_min * (1.0 - rel_slack)
    for pair in np.flatnonzero(under.any(axis=0)):
        for start, stop in _runs_over(under[:, pair]):
            worst = start + int(np.argmin(dist[start:stop, pair]))
            found.append(
                Violation(
                    int(i_idx[pair]),
                    float(t[worst]),
                    Quantity.SEPARATION,
                    float(dist[worst, pair]),
                    d_min,
                    other_uav=int(j_idx[pair]),
                )
            )
    return found
