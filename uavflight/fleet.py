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
from uavflight.checks import require_enum, require_int_at_least, require_positive
from uavflight.energy import RotorcraftPowerParams, propulsion_energy_j, propulsion_power_w
from uavflight.estimation import EstimatorParams, PositionEstimator
from uavflight.frames import GeoHome, ned_to_xyz, xyz_to_ned
from uavflight.ground import GroundStation
from uavflight.limits import KinematicLimits
from uavflight.mavlink_links import MemoryPipe
from uavflight.profile import JerkLimitedPlanner, SlotReference
from uavflight.tlog import TlogWriter
from uavflight.vehicle.battery import BatteryParams
from uavflight.vehicle.dynamics import FlightRecord
from uavflight.vehicle.multirotor import SimulatedMultirotors, TelemetryRates
from uavflight.vehicle.params import MultirotorParams
from uavflight.vehicle.wind import WindParams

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
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    home: GeoHome = field(default_factory=GeoHome)
    #: A MAVLink signing key file (a passphrase, as MAVProxy's ``signing setup``); None: unsigned.
    signing_key_file: Path | None = None
    start_time_us: int = DEFAULT_START_TIME_US

    def __post_init__(self) -> None:
        require_enum(self, "mode", FlightMode)
        require_positive(self, ("setpoint_rate_hz",))
        require_int_at_least(self, "start_time_us", mav.SIGNING_EPOCH_UNIX_US)
        for name, kind in (
            ("telemetry", TelemetryRates),
            ("vehicle", MultirotorParams),
            ("wind", WindParams),
            ("estimator", EstimatorParams),
            ("battery", BatteryParams),
            ("home", GeoHome),
        ):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"FleetConfig.{name} must be a {kind.__name__}, got {getattr(self, name)!r}")

    def signing(self) -> mav.SigningConfig | None:
        return None if self.signing_key_file is None else mav.SigningConfig.from_key_file(self.signing_key_file)


@dataclass(frozen=True)
class SlotFlight:
    """One flown slot. World-major arrays: (B, M, ...); MEC frame (x east, y north, altitude up).

    pos_xyz_m, vel_xyz_mps: the true state at the slot's end. pos_est_xyz_m, vel_est_xyz_mps: what the
    ground knows then (the filter's estimate; the truth in IDEAL mode). energy_fly_j: propulsion energy
    of the slot. tracking_error_max_m: largest horizontal distance between flown and reference positions
    over the slot (0 in IDEAL mode). times_s (T,): the flown samples' times since reset, with
    flown_pos_xyz_m, flown_vel_xyz_mps (B, M, T, 3). reference: the slot's jerk-limited reference (RUCKIG
    only; its arrays are (B*M, ...), world-major).
    """

    pos_xyz_m: NDArray[np.float64]
    vel_xyz_mps: NDArray[np.float64]
    pos_est_xyz_m: NDArray[np.float64]
    vel_est_xyz_mps: NDArray[np.float64]
    energy_fly_j: NDArray[np.float64]
    tracking_error_max_m: NDArray[np.float64]
    times_s: NDArray[np.float64]
    flown_pos_xyz_m: NDArray[np.float64]
    flown_vel_xyz_mps: NDArray[np.float64]
    slot_start_s: float
    reference: SlotReference | None = None
    failsafe_active: NDArray[np.bool_] | None = None


class Fleet:
    """B x M UAVs (see the module docstring)."""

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
        self.recorder = recorder
        self.n = num_worlds * num_uavs
        self.mode = self.config.mode
        self._pos_xy = np.zeros((self.n, 2))
        self._vel_xy = np.zeros((self.n, 2))
        self._slot_index = 0
        if self.mode is FlightMode.RUCKIG:
            self._build_chain()

    # -- construction ----------------------------------------------------------------------------------
    def _build_chain(self) -> None:
        cfg = self.config
        rate = cfg.vehicle.physics_rate_hz
        self._dt_us = _whole(1e6 / rate, "1e6 / physics_rate_hz (physics step in microseconds)")
        self._slot_steps = _whole(self.slot_s * rate, "slot_s * physics_rate_hz (physics steps per slot)")
        self._sp_steps = _whole(rate / cfg.setpoint_rate_hz, "physics_rate_hz / setpoint_rate_hz")
        self.planner = JerkLimitedPlanner(self.n, self.limits, self.slot_s, cfg.setpoint_rate_hz)
        self._pipes = [MemoryPipe() for _ in range(self.n)]
        sysids = [m + 1 for _ in range(self.num_worlds) for m in range(self.num_uavs)]
        self.sysids = sysids
        self._record = FlightRecord(self.n, self._slot_steps + 1)
        self._periods_us = {name: round(1e6 / hz) for name, hz in cfg.telemetry.streams().items() if hz > 0}
        self.vehicles: SimulatedMultirotors | None = None
        self.ground: GroundStation | None = None

    def _start_chain(self, seed: np.random.SeedSequence) -> None:
        cfg = self.config
        signing = cfg.signing()
        estimator = PositionEstimator(self.n, cfg.estimator)
        vehicle_seed, _ = seed.spawn(2)
        self.vehicles = SimulatedMultirotors(
            [p.vehicle for p in self._pipes],
            self.sysids,
            params=cfg.vehicle,
            wind=cfg.wind,
            fix_noise=cfg.estimator.noise,
            battery=cfg.battery,
            power=self.power,
            home=cfg.home,
            boot_time_us=cfg.start_time_us,
            seed=vehicle_seed,
            signing=signing,
        )
        self.ground = GroundStation(
            [p.ground for p in self._pipes],
            self.sysids,
            estimator,
            boot_time_us=cfg.start_time_us,
            signing=signing,
            recorder=self.recorder,
        )

    # -- state -----------------------------------------------------------------------------------------
    def _bm(self, rows: NDArray) -> NDArray:
        return rows.reshape(self.num_worlds, self.num_uavs, *rows.shape[1:])

    def true_xy_m(self) -> NDArray[np.float64]:
        """(B, M, 2) true horizontal positions now."""
        if self.mode is FlightMode.IDEAL:
            return self._bm(self._pos_xy.copy())
        return self._bm(ned_to_xyz(self.vehicles.dynamics.pos_ned_m)[:, :2])

    def true_vel_xy_mps(self) -> NDArray[np.float64]:
        if self.mode is FlightMode.IDEAL:
            return self._bm(self._vel_xy.copy())
        return self._bm(ned_to_xyz(self.vehicles.dynamics.vel_ned_mps)[:, :2])

    def known_xy_m(self) -> NDArray[np.float64]:
        """(B, M, 2) the horizontal positions the ground knows now (the filter's estimate in RUCKIG mode)."""
        if self.mode is FlightMode.IDEAL:
            return self.true_xy_m()
        return self._bm(ned_to_xyz(self.ground.estimator.pos_ned_m)[:, :2])

    def known_vel_xy_mps(self) -> NDArray[np.float64]:
        if self.mode is FlightMode.IDEAL:
            return self.true_vel_xy_mps()
        return self._bm(ned_to_xyz(self.ground.estimator.vel_ned_mps)[:, :2])

    @property
    def time_s(self) -> float:
        return self._slot_index * self.slot_s

    def time_us(self) -> int:
        """The simulated clock now, Unix microseconds (RUCKIG mode's MAVLink time base)."""
        return self.config.start_time_us + round(self.time_s * 1e6)

    # -- episode ---------------------------------------------------------------------------------------
    def reset(self, uav_xy_m: NDArray, seed: int | np.random.SeedSequence | None = None) -> None:
        """Put the UAVs at rest at uav_xy_m (B, M, 2), at the flight altitude; time back to 0."""
        xy = np.asarray(uav_xy_m, dtype=np.float64)
        if xy.shape != (self.num_worlds, self.num_uavs, 2) or not np.all(np.isfinite(xy)):
            raise ValueError(
                f"uav_xy_m must be finite with shape ({self.num_worlds}, {self.num_uavs}, 2), got {xy.shape}"
            )
        self._pos_xy = xy.reshape(self.n, 2).copy()
        self._vel_xy = np.zeros((self.n, 2))
        self._slot_index = 0
        if self.mode is FlightMode.IDEAL:
            return
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        self._start_chain(ss)
        self.planner.reset(self._pos_xy)
        start_ned = xyz_to_ned(np.column_stack((self._pos_xy, np.full(self.n, self.limits.altitude_m))))
        self.vehicles.reset(start_ned)
        self.ground.estimator.reset(start_ned, np.zeros((self.n, 3)))
        self._step = 0
        self._next_due_us = dict.fromkeys(self._periods_us, 0)
        self._telemetry_at(0)

    # -- one slot --------------------------------------------------------------------------------------
    def step(self, accel_cmd_xy_mps2: NDArray) -> SlotFlight:
        """Fly one slot from commands (B, M, 2) in m/s^2 with norm <= a_max."""
        a = np.asarray(accel_cmd_xy_mps2, dtype=np.float64)
        if a.shape != (self.num_worlds, self.num_uavs, 2):
            raise ValueError(
                f"accel_cmd_xy_mps2 must have shape ({self.num_worlds}, {self.num_uavs}, 2), got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError("accel_cmd_xy_mps2 holds NaN or infinite values")
        norm = np.linalg.norm(a, axis=-1)
        if np.any(norm > self.limits.accel_max_mps2 * (1.0 + 1e-9)):
            w, m = np.argwhere(norm > self.limits.accel_max_mps2 * (1.0 + 1e-9))[0]
            raise ValueError(
                f"accel_cmd_xy_mps2[{w}, {m}] has norm {norm[w, m]:.6g} m/s^2 > a_max = {self.limits.accel_max_mps2}"
            )
        a = a.reshape(self.n, 2)
        flight = self._step_ideal(a) if self.mode is FlightMode.IDEAL else self._step_ruckig(a)
        self._slot_index += 1
        return flight

    def _step_ideal(self, a: NDArray) -> SlotFlight:
        d, v_max = self.slot_s, self.limits.speed_max_mps
        q0, v0 = self._pos_xy, self._vel_xy
        q1 = q0 + v0 * d + 0.5 * a * d * d
        v1 = v0 + a * d
        speed = np.linalg.norm(v1, axis=-1, keepdims=True)
        v1 = np.where(speed > v_max, v1 * (v_max / np.maximum(speed, 1e-300)), v1)
        energy = propulsion_power_w(np.linalg.norm(v0, axis=-1), self.power) * d
        self._pos_xy, self._vel_xy = q1, v1
        h = np.full((self.n, 1), self.limits.altitude_m)
        end_pos = self._bm(np.hstack((q1, h)))
        end_vel = self._bm(np.hstack((v1, np.zeros((self.n, 1)))))
        t0 = self._slot_index * d
        flown_pos = np.stack((self._bm(np.hstack((q0, h))), end_pos), axis=2)
        flown_vel = np.stack((self._bm(np.hstack((v0, np.zeros((self.n, 1))))), end_vel), axis=2)
        return SlotFlight(
            pos_xyz_m=end_pos,
            vel_xyz_mps=end_vel,
            pos_est_xyz_m=end_pos.copy(),
            vel_est_xyz_mps=end_vel.copy(),
            energy_fly_j=self._bm(energy),
            tracking_error_max_m=np.zeros((self.num_worlds, self.num_uavs)),
            times_s=np.array([t0, t0 + d]),
            flown_pos_xyz_m=flown_pos,
            flown_vel_xyz_mps=flown_vel,
            slot_start_s=t0,
        )

    def _telemetry_at(self, step: int) -> None:
        """Send the telemetry due at this physics step and let the ground take it in."""
        t_us = self.config.start_time_us + step * self._dt_us
        due = set()
        for name, period in self._periods_us.items():
            if t_us - self.config.start_time_us >= self._next_due_us[name]:
                due.add(name)
                while self._next_due_us[name] <= t_us - self.config.start_time_us:
                    self._next_due_us[name] += period
        if due:
            self.vehicles.send_telemetry(t_us, due)
            self.ground.receive(t_us)

    def _next_telemetry_step(self) -> int:
        next_us = min(self._next_due_us.values())
        return -(-next_us // self._dt_us)

    def _step_ruckig(self, a: NDArray) -> SlotFlight:
        ref = self.planner.plan_slot(a)
        h = self.limits.altitude_m
        s0 = self._step
        end = s0 + self._slot_steps
        record = self._record
        record.clear()
        self.vehicles.dynamics.record_state(record)
        sp_steps = self._sp_steps
        sp_index = 0
        zeros = np.zeros((self.n, 1))
        step = s0
        while True:
            next_sp = s0 + sp_index * sp_steps
            target = min(next_sp if next_sp < end else end, max(self._next_telemetry_step(), step), end)
            if target > step:
                self.vehicles.advance(target - step, record)
                step = target
            if self._next_telemetry_step() <= step:
                self._telemetry_at(step)
            if step == next_sp and step < end:
                pos = xyz_to_ned(np.hstack((ref.pos_xy_m[:, sp_index], np.full((self.n, 1), h))))
                vel = xyz_to_ned(np.hstack((ref.vel_xy_mps[:, sp_index], zeros)))
                acc = xyz_to_ned(np.hstack((ref.accel_xy_mps2[:, sp_index], zeros)))
                t_us = self.config.start_time_us + step * self._dt_us
                self.ground.send_setpoints(t_us, pos, vel, acc)
                self.vehicles.receive(t_us)
                sp_index += 1
            if step >= end and self._next_telemetry_step() > end:
                break
        self._step = end
        times = record.times_s.copy()
        flown_pos = ned_to_xyz(record.pos_ned_m)  # (T, N, 3)
        flown_vel = ned_to_xyz(record.vel_ned_mps)
        energy = propulsion_energy_j(times, record.horizontal_airspeed_mps(), self.power)
        t0 = s0 * self._dt_us / 1e6
        ref_xy, _, _ = ref.sample(times - t0)  # (N, T, 2)
        err = np.linalg.norm(flown_pos[..., :2].transpose(1, 0, 2) - ref_xy, axis=-1)
        dyn = self.vehicles.dynamics
        est = self.ground.estimator
        return SlotFlight(
            pos_xyz_m=self._bm(ned_to_xyz(dyn.pos_ned_m)),
            vel_xyz_mps=self._bm(ned_to_xyz(dyn.vel_ned_mps)),
            pos_est_xyz_m=self._bm(ned_to_xyz(est.pos_ned_m)),
            vel_est_xyz_mps=self._bm(ned_to_xyz(est.vel_ned_mps)),
            energy_fly_j=self._bm(energy),
            tracking_error_max_m=self._bm(err.max(axis=1)),
            times_s=times,
            flown_pos_xyz_m=self._bm(flown_pos.transpose(1, 0, 2)),
            flown_vel_xyz_mps=self._bm(flown_vel.transpose(1, 0, 2)),
            slot_start_s=t0,
            reference=ref,
            failsafe_active=self._bm(dyn.failsafe_active),
        )

    def send_named_values(self, values: dict[str, NDArray]) -> None:
        """NAMED_VALUE_FLOAT from every UAV now (RUCKIG mode): name -> (B, M) values."""
        if self.mode is not FlightMode.RUCKIG:
            raise ValueError("named values travel over MAVLink: only in RUCKIG mode")
        t_us = self.config.start_time_us + self._step * self._dt_us
        self.vehicles.send_named_values(t_us, {k: np.asarray(v).reshape(self.n) for k, v in values.items()})
        self.ground.receive(t_us)

    def close(self) -> None:
        """Release the links (memory pipes hold nothing outside the process; kept for symmetry with UDP)."""
        if self.mode is FlightMode.RUCKIG:
            for pipe in self._pipes:
                pipe.close()


def _whole(value: float, what: str) -> int:
    n = round(value)
    if n < 1 or abs(value - n) > 1e-9 * max(1.0, abs(value)):
        raise ValueError(f"{what} = {value!r}: must be a whole number >= 1")
    return n
