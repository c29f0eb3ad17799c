"""The fleet: B worlds x M UAVs stepped one slot at a time from acceleration commands.

Two modes take the same commands (B, M, 2), accelerations in m/s^2 in the MEC plane with norm <= a_max:

IDEAL, the paper's kinematics (MODEL.md "Flight"): q <- q + v delta + a delta^2 / 2, v <- clip(v + a delta)
to v_max, E_fly = P(||v[n]||) delta. No MAVLink, no vehicle; what the ground knows is the truth.

RUCKIG, the whole chain of DESIGN.md step 4, per slot:
  1. ``JerkLimitedPlanner`` plans every UAV's jerk-limited reference from its current reference state
     to v + a delta, within v_max, a_max and j_max as norms;
  2. the ground station sends the reference sampled at the setpoint rate as SET_POSITION_TARGET_LOCAL_NED
     over each UAV's MAVLink link (in memory by default);
  3. each simulated multirotor parses its own frames, its cascaded autopilot tracks them at the physics
     rate, and it reports telemetry back over the link at the rates of ``TelemetryRates``;
  4. the ground parses the telemetry and its Kalman filter fuses the noisy position fixes;
  5. the propulsion energy integrates P(||v_air(t)||) over the flown samples at the physics rate.
What the ground knows (``known_xy_m``) is the filter's estimate; the truth is the vehicles' state.

Time is kept in whole physics steps; MAVLink timestamps are Unix microseconds from
``FleetConfig.start_time_us``, a fixed date, so runs (and their tlogs) are reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from uavflight import mavlink as mav
from uavflight.chain import FlightChain
from uavflight.checks import require_enum, require_int_at_least, require_positive
from uavflight.energy import RotorcraftPowerParams, propulsion_power_w
from uavflight.estimation import EstimatorParams
from uavflight.fence import FenceMode, FenceParams, fence_ideal, intended_position
from uavflight.frames import GeoHome
from uavflight.limits import KinematicLimits
from uavflight.slot_flight import SlotFlight
from uavflight.tlog import TlogWriter
from uavflight.vehicle.battery import BatteryParams
from uavflight.vehicle.multirotor import TelemetryRates
from uavflight.vehicle.params import MultirotorParams
from uavflight.vehicle.wind import WindParams
from uavflight.workers import ChainWorker

#: 2025-01-01T00:00:00Z in Unix microseconds: the simulated clock's origin (MAVLink signing needs a
#: time after 2015, and a tlog should not start in the future).
DEFAULT_START_TIME_US = 1_735_689_600_000_000


class FlightMode(Enum):
    """How a slot is flown: the paper's kinematics, or the whole ruckig -> MAVLink -> vehicle chain."""

    IDEAL = "ideal"
    RUCKIG = "ruckig"


@dataclass(frozen=True)
class FleetConfig:
    """The flight chain's own settings (limits, slot length and power model come from the caller)."""

    mode: FlightMode = FlightMode.IDEAL
    setpoint_rate_hz: float = 10.0  # DESIGN.md: SET_POSITION_TARGET_LOCAL_NED at 10 Hz
    telemetry: TelemetryRates = field(default_factory=TelemetryRates)
    vehicle: MultirotorParams = field(default_factory=MultirotorParams)
    wind: WindParams = field(default_factory=WindParams)
    fence: FenceParams = field(default_factory=FenceParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    home: GeoHome = field(default_factory=GeoHome)
    #: A MAVLink signing key file (a passphrase, as MAVProxy's ``signing setup``); None: unsigned.
    signing_key_file: Path | None = None
    start_time_us: int = DEFAULT_START_TIME_US
    # Processes flying the RUCKIG chain, each a slice of the worlds (1: in this process). The chain is
    # per-frame pymavlink work under the GIL, so a second process is how a second core helps. Results
    # are reproducible for a given value; a different value splits the random streams differently.
    workers: int = 1

    def __post_init__(self) -> None:
        require_enum(self, "mode", FlightMode)
        require_positive(self, ("setpoint_rate_hz",))
        require_int_at_least(self, "start_time_us", mav.SIGNING_EPOCH_UNIX_US)
        require_int_at_least(self, "workers", 1)
        for name, kind in (
            ("telemetry", TelemetryRates),
            ("vehicle", MultirotorParams),
            ("wind", WindParams),
            ("fence", FenceParams),
            ("estimator", EstimatorParams),
            ("battery", BatteryParams),
            ("home", GeoHome),
        ):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"FleetConfig.{name} must be a {kind.__name__}, got {getattr(self, name)!r}")

    def signing(self) -> mav.SigningConfig | None:
        return None if self.signing_key_file is None else mav.SigningConfig.from_key_file(self.signing_key_file)


class Fleet:
    """B x M UAVs (see the module docstring).

    ``step(commands)`` flies a slot; ``begin_step(commands)`` then ``finish_step()`` do the same in two
    halves, so that a caller can work while worker processes fly.
    """

    def __init__(
        self,
        num_worlds: int,
        num_uavs: int,
        *,
        limits: KinematicLimits | None = None,
        slot_s: float = 1.0,
        power: RotorcraftPowerParams | None = None,
        config: FleetConfig | None = None,
        recorder: TlogWriter | None = None,
    ) -> None:
        self.num_worlds = num_worlds
        self.num_uavs = num_uavs
        require_int_at_least(self, "num_worlds", 1)
        require_int_at_least(self, "num_uavs", 1)
        if not slot_s > 0:
            raise ValueError(f"slot_s = {slot_s!r}: must be > 0")
        self.limits = limits if limits is not None else KinematicLimits()
        self.power = power if power is not None else RotorcraftPowerParams()
        self.config = config if config is not None else FleetConfig()
        self.slot_s = slot_s
        self.n = num_worlds * num_uavs
        self.mode = self.config.mode
        self._pos = np.zeros((self.n, 3))
        self._vel = np.zeros((self.n, 3))
        self._pos_known = np.zeros((self.n, 3))
        self._vel_known = np.zeros((self.n, 3))
        self._slot_index = 0
        self._pending: NDArray | SlotFlight | None = None
        self._chain: FlightChain | None = None
        self._workers: list[ChainWorker] = []
        if self.mode is FlightMode.RUCKIG:
            self._build_chain(recorder)
        elif recorder is not None:
            raise ValueError("a tlog recorder needs the MAVLink chain: FlightMode.RUCKIG")

    def _build_chain(self, recorder: TlogWriter | None) -> None:
        workers = min(self.config.workers, self.num_worlds)
        if recorder is not None and workers > 1:
            raise ValueError("a tlog recorder records one process's links: use FleetConfig.workers = 1")
        world_chunks = np.array_split(np.arange(self.num_worlds), workers)
        self._rows = [np.arange(chunk[0] * self.num_uavs, (chunk[-1] + 1) * self.num_uavs) for chunk in world_chunks]
        self.sysids = [m + 1 for _ in range(self.num_worlds) for m in range(self.num_uavs)]
        args = [
            {
                "sysids": [self.sysids[i] for i in rows],
                "num_uavs": self.num_uavs,
                "limits": self.limits,
                "slot_s": self.slot_s,
                "power": self.power,
                "config": self.config,
            }
            for rows in self._rows
        ]
        if workers == 1:
            self._chain = FlightChain(**args[0], recorder=recorder)
        else:
            self._workers = [ChainWorker(a) for a in args]

    # -- state -----------------------------------------------------------------------------------------
    def _bm(self, rows: NDArray) -> NDArray:
        return rows.reshape(self.num_worlds, self.num_uavs, *rows.shape[1:])

    def true_xy_m(self) -> NDArray[np.float64]:
        """(B, M, 2) true horizontal positions now."""
        return self._bm(self._pos[:, :2].copy())

    def true_vel_xy_mps(self) -> NDArray[np.float64]:
        return self._bm(self._vel[:, :2].copy())

    def known_xy_m(self) -> NDArray[np.float64]:
        """(B, M, 2) the horizontal positions the ground knows now (the filter's estimate in RUCKIG mode)."""
        return self._bm(self._pos_known[:, :2].copy())

    def known_vel_xy_mps(self) -> NDArray[np.float64]:
        return self._bm(self._vel_known[:, :2].copy())

    @property
    def time_s(self) -> float:
        return self._slot_index * self.slot_s

    def time_us(self) -> int:
        """The simulated clock now, Unix microseconds (the MAVLink time base)."""
        return self.config.start_time_us + round(self.time_s * 1e6)

    # -- episode ---------------------------------------------------------------------------------------
    def reset(self, uav_xy_m: NDArray, seed: int | np.random.SeedSequence | None = None) -> None:
        """Put the UAVs at rest at uav_xy_m (B, M, 2), at the flight altitude; time back to 0."""
        xy = np.asarray(uav_xy_m, dtype=np.float64)
        if xy.shape != (self.num_worlds, self.num_uavs, 2) or not np.all(np.isfinite(xy)):
            raise ValueError(
                f"uav_xy_m must be finite with shape ({self.num_worlds}, {self.num_uavs}, 2), got {xy.shape}"
            )
        if self._pending is not None:
            raise RuntimeError("a slot is in flight: finish_step() before reset()")
        rows = xy.reshape(self.n, 2)
        self._pos = np.column_stack((rows, np.full(self.n, self.limits.altitude_m)))
        self._vel = np.zeros((self.n, 3))
        self._slot_index = 0
        if self.mode is FlightMode.IDEAL:
            self._pos_known, self._vel_known = self._pos.copy(), self._vel.copy()
            return
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        seeds = ss.spawn(len(self._rows))
        if self._chain is not None:
            self._chain.reset(rows, seeds[0])
            states = [(self._chain.true_state_xyz(), self._chain.known_state_xyz())]
        else:
            for worker, r, s in zip(self._workers, self._rows, seeds, strict=True):
                worker.begin("reset", (rows[r], s))
            states = [worker.finish() for worker in self._workers]
        self._pos = np.concatenate([t[0] for t, _ in states])
        self._vel = np.concatenate([t[1] for t, _ in states])
        self._pos_known = np.concatenate([k[0] for _, k in states])
        self._vel_known = np.concatenate([k[1] for _, k in states])

    # -- one slot --------------------------------------------------------------------------------------
    def step(self, accel_cmd_xy_mps2: NDArray) -> SlotFlight:
        """Fly one slot from commands (B, M, 2) in m/s^2 with norm <= a_max."""
        self.begin_step(accel_cmd_xy_mps2)
        return self.finish_step()

    def begin_step(self, accel_cmd_xy_mps2: NDArray) -> None:
        """Check the commands and start the slot (worker processes fly it while the caller goes on)."""
        if self._pending is not None:
            raise RuntimeError("a slot is already in flight: call finish_step()")
        a = self._checked_commands(accel_cmd_xy_mps2)
        if self.mode is FlightMode.IDEAL:
            self._pending = self._step_ideal(a)
        elif self._workers:
            for worker, rows in zip(self._workers, self._rows, strict=True):
                worker.begin("step", a[rows])
            self._pending = a
        else:
            self._pending = a

    def finish_step(self) -> SlotFlight:
        """The slot started by begin_step, flown."""
        if self._pending is None:
            raise RuntimeError("no slot in flight: call begin_step() first")
        pending, self._pending = self._pending, None
        if isinstance(pending, SlotFlight):
            flight = pending
        else:
            parts = [self._chain.step(pending)] if self._chain is not None else [w.finish() for w in self._workers]
            flight = self._merge(parts)
        self._slot_index += 1
        return flight

    def _checked_commands(self, accel_cmd_xy_mps2: NDArray) -> NDArray:
        a = np.asarray(accel_cmd_xy_mps2, dtype=np.float64)
        if a.shape != (self.num_worlds, self.num_uavs, 2):
            raise ValueError(
                f"accel_cmd_xy_mps2 must have shape ({self.num_worlds}, {self.num_uavs}, 2), got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError("accel_cmd_xy_mps2 holds NaN or infinite values")
        norm = np.linalg.norm(a, axis=-1)
        over = norm > self.limits.accel_max_mps2 * (1.0 + 1e-9)
        if np.any(over):
            w, m = np.argwhere(over)[0]
            raise ValueError(
                f"accel_cmd_xy_mps2[{w}, {m}] has norm {norm[w, m]:.6g} m/s^2 > a_max = {self.limits.accel_max_mps2}"
            )
        return a.reshape(self.n, 2)

    def _step_ideal(self, a: NDArray) -> SlotFlight:
        d, v_max = self.slot_s, self.limits.speed_max_mps
        q0, v0 = self._pos[:, :2], self._vel[:, :2]
        intended = intended_position(q0, v0, a, d)
        v1 = v0 + a * d
        speed = np.linalg.norm(v1, axis=-1, keepdims=True)
        v1 = np.where(speed > v_max, v1 * (v_max / np.maximum(speed, 1e-300)), v1)
        if self.config.fence.mode is FenceMode.REGION:
            q1, v1, fenced = fence_ideal(intended, v1, self.limits.region_size_m)
        else:
            q1, fenced = intended, np.zeros(self.n, dtype=bool)
        energy = propulsion_power_w(np.linalg.norm(v0, axis=-1), self.power) * d
        start_pos, start_vel = self._pos, self._vel
        self._pos = np.column_stack((q1, start_pos[:, 2]))
        self._vel = np.column_stack((v1, np.zeros(self.n)))
        self._pos_known, self._vel_known = self._pos.copy(), self._vel.copy()
        t0 = self._slot_index * d
        return SlotFlight(
            pos_xyz_m=self._bm(self._pos.copy()),
            vel_xyz_mps=self._bm(self._vel.copy()),
            pos_est_xyz_m=self._bm(self._pos.copy()),
            vel_est_xyz_mps=self._bm(self._vel.copy()),
            energy_fly_j=self._bm(energy),
            tracking_error_max_m=np.zeros((self.num_worlds, self.num_uavs)),
            times_s=np.array([t0, t0 + d]),
            flown_pos_xyz_m=self._bm(np.stack((start_pos, self._pos), axis=1)),
            flown_vel_xyz_mps=self._bm(np.stack((start_vel, self._vel), axis=1)),
            slot_start_s=t0,
            intended_xy_m=self._bm(intended),
            fenced=self._bm(fenced),
        )

    def _merge(self, parts: list[SlotFlight]) -> SlotFlight:
        flight = SlotFlight.concatenate(parts)
        n = self.n
        self._pos, self._vel = flight.pos_xyz_m.reshape(n, 3), flight.vel_xyz_mps.reshape(n, 3)
        self._pos_known = flight.pos_est_xyz_m.reshape(n, 3)
        self._vel_known = flight.vel_est_xyz_mps.reshape(n, 3)
        return flight

    # -- MAVLink extras --------------------------------------------------------------------------------
    def send_named_values(self, values: dict[str, NDArray]) -> None:
        """NAMED_VALUE_FLOAT from every UAV now (RUCKIG mode): name -> (B, M) values."""
        if self.mode is not FlightMode.RUCKIG:
            raise ValueError("named values travel over MAVLink: only in RUCKIG mode")
        rows = {k: np.asarray(v, dtype=np.float64).reshape(self.n) for k, v in values.items()}
        if self._chain is not None:
            self._chain.send_named_values(rows)
        else:
            for worker, r in zip(self._workers, self._rows, strict=True):
                worker.named_values({k: v[r] for k, v in rows.items()})

    def link_counts(self) -> dict[str, NDArray]:
        """Per-UAV link counters, (B, M) each (RUCKIG mode)."""
        if self.mode is not FlightMode.RUCKIG:
            raise ValueError("link counters exist only in RUCKIG mode")
        parts = [self._chain.link_counts()] if self._chain is not None else [w.counts() for w in self._workers]
        return {k: self._bm(np.concatenate([p[k] for p in parts])) for k in parts[0]}

    def close(self) -> None:
        """Stop the worker processes and release the links."""
        if self._chain is not None:
            self._chain.close()
        for worker in self._workers:
            worker.close()
        self._workers = []
