"""A batch of N simulated multirotors in local NED, flown by their autopilots at the physics rate.

N is B worlds x M UAVs flattened. The model per vehicle:

    p' = v
    v' = (T / m) u(s) + g0 e_down - k |v - w| (v - w),       u(s) = (s_n, s_e, -1) / sqrt(1 + |s|^2)
    s' = (s_cmd - s) / tau_att,   T' = (T_cmd - T) / tau_motor

with the collective thrust T along the body's up axis u (yaw held at 0; s is the tilt vector of
controller.py, whose norm is tan(tilt)), quadratic fuselage drag on the air-relative velocity (k = 1/2 rho
S_FP / m, the rotorcraft's: uavflight.energy.RotorcraftPowerParams), the wind w of wind.py (calm by default),
and first-order lags on attitude and thrust.

One physics step: the controller computes its command from the state; position and velocity advance
exactly for the step's constant acceleration (p += v dt + a dt^2 / 2, v += a dt); the lags advance exactly
for the held command (by the factor 1 - exp(-dt / tau)); the wind moves on; the acceleration is recomputed
at the new state. The GUIDED-mode reference is integrated by the same update as the vehicle.

Why the state is one fused array: at N = 40 a numpy operation costs about a microsecond whatever its
size, so the cost of a step is the number of operations. The state is (R, N), component-major, with the
rows of ``controller.StateRows``: vehicle and reference positions (rows 0-5), velocities (6-11) and
accelerations (12-17) sit in contiguous pairs, so both are integrated by five operations; the controller's
linear part is one matrix product over the whole state; the actuator block [tilt (2), 1, thrust] lags in
three. A step costs about thirty operations. The public accessors return (N, 3) copies.

Who steps it (``VehicleKernel``): by default ``uavflight.vehicle.kernel``, compiled, every vehicle and every
step of an ``advance`` in one call on this same state array (0.4 ms for a slot of 40 vehicles against 4.3-4.9
ms here); the numpy steps of this module and controller.py are its reference, and agree with it to rounding.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavflight.energy import STANDARD_GRAVITY_MPS2, RotorcraftPowerParams, propulsion_power_w
from uavflight.streams import WorldNormals
from uavflight.vehicle.battery import BatteryParams, BatteryState
from uavflight.vehicle.controller import GuidedMode, PositionController, ReferencePhase, StateRows
from uavflight.vehicle.params import MultirotorParams, VehicleKernel
from uavflight.vehicle.wind import WindField, WindParams

_R = StateRows
_DEFAULT_PARAMS = MultirotorParams()
_ZENG = RotorcraftPowerParams()
_CALM = WindParams()


def _require_count(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} = {value!r}: must be an integer >= {minimum}")
    return int(value)


def _as_rows(name: str, value: ArrayLike, num_vehicles: int) -> NDArray[np.float64]:
    """value as an (N, 3) float array, or a ValueError naming it."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (num_vehicles, 3):
        raise ValueError(f"{name} must have shape ({num_vehicles}, 3), got {arr.shape}")
    return arr


def _require_finite_rows(name: str, arr: NDArray[np.float64], rows: NDArray[np.intp]) -> None:
    bad = rows[~np.isfinite(arr[rows]).all(axis=1)]
    if bad.size:
        raise ValueError(f"{name} holds NaN or infinite values in rows {bad.tolist()}")


class FlightRecord:
    """Preallocated per-step samples of a batch's flight: time, kinematics, thrust, wind.

    Made once (e.g. per slot: ``FlightRecord(num_vehicles, capacity_steps=101)``), cleared and refilled.
    ``MultirotorBatch.record_state`` appends the current state (a slot's first sample) and
    ``MultirotorBatch.advance(..., record)`` appends one sample after each physics step. The arrays come
    back as views of the filled part: (T, N, 3) in NED, (T, N), or (N, T) for the speeds that
    ``uavflight.energy.propulsion_energy_j(record.times_s, record.horizontal_speed_mps())`` integrates.
    """

    def __init__(self, num_vehicles: int, capacity_steps: int) -> None:
        self.num_vehicles = _require_count("num_vehicles", num_vehicles, 1)
        self.capacity_steps = _require_count("capacity_steps", capacity_steps, 1)
        self._times = np.zeros(capacity_steps)
        # Stored as the batch holds them, [pos, vel, acc] x axis x vehicle, so a sample is one copy.
        self._kinematics = np.zeros((capacity_steps, 3, 3, num_vehicles))
        self._thrust = np.zeros((capacity_steps, num_vehicles))
        self._wind = np.zeros((capacity_steps, 3, num_vehicles))
        self._size = 0

    def clear(self) -> None:
        """Forget every sample (the storage is kept)."""
        self._wind[: self._size] = 0.0
        self._size = 0

    @property
    def num_samples(self) -> int:
        return self._size

    def reserve(self, num_samples: int) -> None:
        """Raise unless num_samples more samples fit."""
        if self._size + num_samples > self.capacity_steps:
            raise ValueError(
                f"FlightRecord holds {self._size} of {self.capacity_steps} samples; {num_samples} more do not fit"
            )

    def _take_slot(self) -> int:
        i = self._size
        self._size = i + 1
        return i

    @property
    def times_s(self) -> NDArray[np.float64]:
        """(T,) the simulated time of each sample (s)."""
        return self._times[: self._size]

    @property
    def pos_ned_m(self) -> NDArray[np.float64]:
        """(T, N, 3)."""
        return self._kinematics[: self._size, 0].transpose(0, 2, 1)

    @property
    def vel_ned_mps(self) -> NDArray[np.float64]:
        """(T, N, 3)."""
        return self._kinematics[: self._size, 1].transpose(0, 2, 1)

    @property
    def acc_ned_mps2(self) -> NDArray[np.float64]:
        """(T, N, 3)."""
        return self._kinematics[: self._size, 2].transpose(0, 2, 1)

    @property
    def thrust_n(self) -> NDArray[np.float64]:
        """(T, N) collective thrust."""
        return self._thrust[: self._size]

    @property
    def wind_ned_mps(self) -> NDArray[np.float64]:
        """(T, N, 3) the wind each vehicle flew in (zeros when calm)."""
        return self._wind[: self._size].transpose(0, 2, 1)

    def horizontal_speed_mps(self) -> NDArray[np.float64]:
        """(N, T) horizontal ground speed."""
        vel = self._kinematics[: self._size, 1]
        return np.hypot(vel[:, 0], vel[:, 1]).T

    def horizontal_airspeed_mps(self) -> NDArray[np.float64]:
        """(N, T) horizontal speed through the air (the V of the rotary-wing power model)."""
        air = self._kinematics[: self._size, 1] - self._wind[: self._size]
        return np.hypot(air[:, 0], air[:, 1]).T


class MultirotorBatch:
    """N multirotors with their GUIDED-mode autopilots, integrated at the physics rate.

    A new batch hovers at the origin until ``reset`` places it. Positions, velocities and accelerations
    are local NED (m, m/s, m/s^2); state accessors return (N, 3) copies.
    """

    def __init__(
        self,
        num_vehicles: int,
        params: MultirotorParams = _DEFAULT_PARAMS,
        wind: WindParams = _CALM,
        seed: int | np.random.SeedSequence | Sequence[np.random.SeedSequence] | None = 0,
        rotorcraft: RotorcraftPowerParams = _ZENG,
        battery: BatteryParams | None = None,
        kernel: VehicleKernel = VehicleKernel.NUMBA,
    ) -> None:
        """battery: the packs the vehicles fly on (``battery``, drawn from by every ``advance``), or None.
        kernel: what steps the physics (``VehicleKernel``; the numbers agree to rounding)."""
        n = _require_count("num_vehicles", num_vehicles, 1)
        if not isinstance(params, MultirotorParams):
            raise ValueError(f"params = {params!r}: must be a MultirotorParams")
        if not isinstance(rotorcraft, RotorcraftPowerParams):
            raise ValueError(f"rotorcraft = {rotorcraft!r}: must be a RotorcraftPowerParams")
        if not isinstance(wind, WindParams):
            raise ValueError(f"wind = {wind!r}: must be a WindParams")
        if battery is not None and not isinstance(battery, BatteryParams):
            raise ValueError(f"battery = {battery!r}: must be a BatteryParams or None")
        if not isinstance(kernel, VehicleKernel):
            raise ValueError(f"kernel = {kernel!r}: must be a VehicleKernel")
        self.num_vehicles = n
        self.params = params
        self.rotorcraft = rotorcraft
        self.kernel = kernel
        self.battery_params = battery
        #: Energy drawn from each vehicle's pack since the last reset (None without a battery).
        self.battery: BatteryState | None = None if battery is None else BatteryState.fresh(n)
        #: (N,) the propulsion power P(||v_air||) at the state the last advance ended in (W).
        self.power_w = propulsion_power_w(np.zeros(n), rotorcraft)
        self._dt = params.physics_dt_s
        dt = self._dt
        airframe = params.airframe
        self._mass = rotorcraft.mass_kg
        self._mass_0d = np.array(rotorcraft.mass_kg)
        self._drag_k = np.array(rotorcraft.drag_coefficient_per_m)
        self._has_drag = rotorcraft.fuselage_drag_area_m2 > 0.0
        self._g0 = np.array(STANDARD_GRAVITY_MPS2)

        # The gusts' stream: one for all the vehicles, or one per world of a sequence (uavflight.streams).
        worlds = WorldNormals.of(seed, n)
        self.wind = WindField(n, wind, dt, worlds)
        self._windy = self.wind.enabled

        s = np.zeros((_R.COUNT, n))
        self._state = s
        self._pos = s[_R.POS : _R.POS + 3]
        self._vel = s[_R.VEL : _R.VEL + 3]
        self._acc = s[_R.ACC : _R.ACC + 3]
        self._acc_h = s[_R.ACC : _R.ACC + 2]
        self._acc_d = s[_R.ACC + 2]
        self._ref_pos = s[_R.REF_POS : _R.REF_POS + 3]
        self._ref_vel = s[_R.REF_VEL : _R.REF_VEL + 3]
        self._ref_acc = s[_R.REF_ACC : _R.REF_ACC + 3]
        self._integrator = s[_R.INTEGRATOR : _R.INTEGRATOR + 3]
        self._actuator = s[_R.TILT : _R.THRUST + 1]  # [tilt north, tilt east, 1, thrust / m]
        self._tilt = s[_R.TILT : _R.TILT + 2]
        self._tilt_n, self._tilt_e = s[_R.TILT], s[_R.TILT + 1]
        self._thrust = s[_R.THRUST]
        self._drag = s[_R.DRAG : _R.DRAG + 3]
        self._ground_drag = s[_R.GROUND_DRAG : _R.GROUND_DRAG + 3]
        # Vehicle and reference side by side: rows 0-5 positions, 6-11 velocities, 12-17 accelerations.
        self._pos_pair = s[0:6]
        self._vel_pair = s[6:12]
        self._acc_pair = s[12:18]
        self._kinematics = s[0:18].reshape(3, 6, n)[:, 0:3]  # [pos, vel, acc] of the vehicle
        self._half_dt_acc = np.zeros((6, n))
        self._mid_vel = np.zeros((6, n))
        self._pos_step = np.zeros((6, n))
        self._half_dt = np.array(0.5 * dt)
        self._dt_0d = np.array(dt)

        alpha_att = -math.expm1(-dt / airframe.attitude_time_constant_s)
        alpha_motor = -math.expm1(-dt / airframe.motor_time_constant_s)
        self._lag_factor = np.zeros((4, n))
        self._lag_factor[[0, 1]] = alpha_att
        self._lag_factor[3] = alpha_motor
        self._actuator_step = np.zeros((4, n))  # the last step's change of [tilt, 1, thrust]

        self._tilt_norm = np.zeros(n)
        self._sec_tilt = np.ones(n)
        self._vertical_thrust = np.zeros(n)
        self._one = np.array(1.0)
        self._air_vel = np.zeros((3, n))
        self._speed_h = np.zeros(n)
        self._speed = np.zeros(n)
        # (vector, north, east, down) views of the velocities whose drag is taken, made once.
        self._vel_rows = (self._vel, *self._vel)
        self._air_vel_rows = (self._air_vel, *self._air_vel)

        feedforward = params.controller.drag_feedforward and self._has_drag
        # Calm air: the ground velocity is the air velocity, so the drag already computed is the one to
        # feed forward. In wind the autopilot only knows its ground velocity.
        drag_row = None if not feedforward else (_R.GROUND_DRAG if self._windy else _R.DRAG)
        self._ground_feedforward = feedforward and self._windy
        self.controller = PositionController(
            s, params.controller, airframe, dt, drag_row, vehicles_per_world=worlds.vehicles_per_world
        )
        self.controller.set_sec_tilt(self._sec_tilt)
        self.guided = GuidedMode(s, params.guided, dt)
        self._step_index = 0
        if kernel is VehicleKernel.NUMBA:
            self._setup_kernel(feedforward)
        self.reset(np.zeros((n, 3)))

    def _setup_kernel(self, feedforward: bool) -> None:
        """The compiled kernel's parameter vectors and the empty arrays that stand for what is not kept."""
        # Imported here: numba's import costs half a second, which only a batch that uses it should pay.
        from uavflight.vehicle import kernel as k

        self._kernel = k
        params, controller = self.params, self.controller
        pc = params.controller
        p = np.zeros(k.P_COUNT)
        p[k.P_DT], p[k.P_HALF_DT], p[k.P_G0] = self._dt, 0.5 * self._dt, STANDARD_GRAVITY_MPS2
        p[k.P_MASS], p[k.P_DRAG_K] = self._mass, float(self._drag_k)
        p[k.P_POS_P : k.P_POS_P + 3] = (pc.pos_p_xy, pc.pos_p_xy, pc.pos_p_z)
        p[k.P_VEL_P : k.P_VEL_P + 3] = (pc.vel_p_xy, pc.vel_p_xy, pc.vel_p_z)
        p[k.P_VEL_I_DT : k.P_VEL_I_DT + 3] = controller._vel_i_dt[:, 0]
        p[k.P_VEL_D : k.P_VEL_D + 3] = (pc.vel_d_xy, pc.vel_d_xy, pc.vel_d_z)
        p[k.P_CORR_XY], p[k.P_CORR_UP] = pc.pos_correction_max_xy_mps, pc.pos_correction_max_up_mps
        p[k.P_CORR_DOWN] = pc.pos_correction_max_down_mps
        p[k.P_IMAX_XY], p[k.P_IMAX_Z] = pc.vel_imax_xy_mps2, pc.vel_imax_z_mps2
        p[k.P_THRUST_MIN], p[k.P_THRUST_MAX] = controller._thrust_min, controller._thrust_max
        p[k.P_TAN_TILT] = controller._tan_tilt
        p[k.P_ALPHA_ATT], p[k.P_ALPHA_MOTOR] = self._lag_factor[0, 0], self._lag_factor[3, 0]
        p[k.P_BRAKE] = params.guided.brake_accel_mps2
        body = self.rotorcraft
        p1, p2, v0 = body.scaled_powers()
        p[k.P_POWER_P1], p[k.P_POWER_P2], p[k.P_POWER_2V0SQ] = p1, p2, 2.0 * v0**2
        p[k.P_POWER_TIP_SQ] = body.tip_speed_mps**2
        p[k.P_POWER_PARASITE] = (
            0.5 * body.fuselage_drag_ratio * body.air_density_kgpm3 * body.rotor_solidity * body.rotor_disc_area_m2
        )
        if self.battery_params is not None:
            pack = self.battery_params
            p[k.P_CAPACITY_J], p[k.P_CELLS] = pack.capacity_j, pack.cells
            p[k.P_CELL_EMPTY_V], p[k.P_CELL_FULL_V] = pack.cell_empty_v, pack.cell_full_v
        self._kernel_params = p
        flags = np.zeros(k.F_COUNT, dtype=np.int64)
        if feedforward:
            flags[k.F_FEEDFORWARD] = k.FEEDFORWARD_GROUND_DRAG if self._windy else k.FEEDFORWARD_STATE_DRAG
        flags[k.F_HAS_DRAG], flags[k.F_WINDY] = self._has_drag, self._windy
        flags[k.F_VERTICAL_INTEGRATOR] = controller._vertical_integrator
        self._kernel_flags = flags
        n = self.num_vehicles
        self._no_innovations = np.zeros((0, 3, n))
        self._no_record = (np.zeros(0), np.zeros((0, 3, 3, n)), np.zeros((0, n)), np.zeros((0, 3, n)))
        self._no_battery = (np.zeros(0), np.zeros(0), np.zeros(0))

    # ----- time -----------------------------------------------------------------------------------------

    @property
    def physics_dt_s(self) -> float:
        return self._dt

    @property
    def time_s(self) -> float:
        """Simulated time since the last reset (s)."""
        return self._step_index * self._dt

    @property
    def step_index(self) -> int:
        """Physics steps since the last reset."""
        return self._step_index

    # ----- commands -------------------------------------------------------------------------------------

    def reset(self, pos_ned_m: ArrayLike, vel_ned_mps: ArrayLike | None = None) -> None:
        """Place the vehicles at pos_ned_m (N, 3), moving at vel_ned_mps (N, 3; default 0): level, at
        hover thrust, integrators cleared, the reference at their own state; time back to 0; the wind's
        gusts drawn afresh from the seeded stream."""
        n = self.num_vehicles
        pos = _as_rows("pos_ned_m", pos_ned_m, n)
        vel = np.zeros((n, 3)) if vel_ned_mps is None else _as_rows("vel_ned_mps", vel_ned_mps, n)
        every = np.arange(n)
        _require_finite_rows("pos_ned_m", pos, every)
        _require_finite_rows("vel_ned_mps", vel, every)
        self._state.fill(0.0)
        self._pos[:] = pos.T
        self._vel[:] = vel.T
        self._ref_pos[:] = pos.T
        self._ref_vel[:] = vel.T
        self._state[_R.ONE] = 1.0
        self._thrust.fill(STANDARD_GRAVITY_MPS2)
        self._actuator_step.fill(0.0)
        self.controller.reset()
        self._step_index = 0
        self.guided.reset(0)
        self.wind.reset()
        self._update_acceleration()
        if self.battery is not None:
            # In place: whoever holds the packs' arrays keeps seeing them.
            self.battery.energy_used_j.fill(0.0)
            self.battery.charge_used_mah.fill(0.0)

    def set_setpoints(
        self, mask: ArrayLike, pos_ned_m: ArrayLike, vel_ned_mps: ArrayLike, acc_ned_mps2: ArrayLike
    ) -> None:
        """Vehicles where mask (N,) bool is True take their row of the setpoint now; other rows are ignored.

        pos_ned_m, vel_ned_mps, acc_ned_mps2: (N, 3) local NED. The masked rows must be finite.
        """
        n = self.num_vehicles
        m = np.asarray(mask)
        if m.shape != (n,) or m.dtype != np.bool_:
            raise ValueError(f"mask must be a bool array of shape ({n},), got {m.dtype} {m.shape}")
        pos = _as_rows("pos_ned_m", pos_ned_m, n)
        vel = _as_rows("vel_ned_mps", vel_ned_mps, n)
        acc = _as_rows("acc_ned_mps2", acc_ned_mps2, n)
        named = (("pos_ned_m", pos), ("vel_ned_mps", vel), ("acc_ned_mps2", acc))
        if self.kernel is VehicleKernel.NUMBA:
            guided = self.guided
            next_event = self._kernel.take_setpoints(
                self._state,
                m,
                *(np.ascontiguousarray(arr) for _, arr in named),
                guided.phase,
                guided.last_setpoint_step,
                guided._event_step,
                self._step_index,
                guided._timeout_steps,
            )
            if next_event >= 0:
                guided.next_event_step = next_event
                return
            # A masked row is not finite: nothing was taken; the numpy checks below name it.
        if np.count_nonzero(m) == n:
            # The fleet's usual call: every vehicle at once, without fancy indexing.
            for name, arr in named:
                if not np.isfinite(arr).all():
                    _require_finite_rows(name, arr, np.arange(n))
            self.guided.set_all_setpoints(pos, vel, acc, step=self._step_index)
            return
        rows = np.flatnonzero(m)
        for name, arr in named:
            _require_finite_rows(name, arr, rows)
        if rows.size:
            self.guided.set_setpoints(rows, pos, vel, acc, step=self._step_index)

    def advance(self, num_steps: int, record: FlightRecord | None = None) -> None:
        """Integrate num_steps physics steps; with a record, append the state after each step.

        With a battery, the steps' propulsion energy (P(||v_air||) by the trapezoidal rule over the samples,
        as ``uavflight.energy.propulsion_energy_j`` integrates it) is drawn from each pack, and ``power_w``
        is left at the power of the state reached. The NUMPY kernel integrates it over the record's samples
        from its last one on, so it needs a record that ends at the current state.
        """
        num_steps = _require_count("num_steps", num_steps, 0)
        if record is not None:
            self._check_record(record)
            record.reserve(num_steps)
        elif self.battery is not None and self.kernel is VehicleKernel.NUMPY:
            raise ValueError("a batch with a battery advances with a record under VehicleKernel.NUMPY")
        self.wind.prepare(num_steps)
        if self.kernel is VehicleKernel.NUMBA:
            self._advance_compiled(num_steps, record)
            return
        first = None if record is None else record.num_samples - 1
        guided = self.guided
        step = self._physics_step
        start = self._step_index
        end = start + num_steps
        # Between events every step is the same; events (timeouts, stops) run at the step they fall on.
        # An event due at step k runs once the state is at step k, before step k is integrated (and
        # before the caller reads the state, if k ends this call).
        while True:
            if self._step_index >= guided.next_event_step:
                guided.handle_events(self._step_index, self._pos, self._vel)
            if self._step_index >= end:
                break
            stop = min(end, guided.next_event_step)
            if record is None:
                for k in range(self._step_index - start, stop - start):
                    step(k)
            else:
                for k in range(self._step_index - start, stop - start):
                    step(k)
                    self._append(record)
        if self.battery is not None and num_steps:
            times = record.times_s[first:]
            power = propulsion_power_w(record.horizontal_airspeed_mps()[:, first:], self.rotorcraft)
            self.battery.draw(np.trapezoid(power, times, axis=1), self.battery_params)
            self.power_w[:] = power[:, -1]

    def _advance_compiled(self, num_steps: int, record: FlightRecord | None) -> None:
        """advance() by the compiled kernel (uavflight.vehicle.kernel), in one call."""
        wind, guided = self.wind, self.guided
        innovations = wind._innovations[:num_steps] if self._windy and num_steps else self._no_innovations
        if record is None:
            at, (times, kinematics, thrust, record_wind) = -1, self._no_record
        else:
            at, times, kinematics = record.num_samples, record._times, record._kinematics
            thrust, record_wind = record._thrust, record._wind
        if self.battery is None:
            energy, charge, power = self._no_battery
        else:
            energy, charge, power = self.battery.energy_used_j, self.battery.charge_used_mah, self.power_w
        guided.next_event_step = self._kernel.advance_batch(
            self._state,
            self._actuator_step,
            self._kernel_params,
            self._kernel_flags,
            guided.phase,
            guided._event_step,
            guided._stop_pos,
            wind.gust_ned_mps,
            wind.wind_ned_mps,
            wind._phi,
            wind._mean,
            innovations,
            self._step_index,
            num_steps,
            times,
            kinematics,
            thrust,
            record_wind,
            at,
            energy,
            charge,
            power,
        )
        self._step_index += num_steps
        if record is not None:
            record._size += num_steps

    def record_state(self, record: FlightRecord) -> None:
        """Append the current state to record (e.g. a slot's first sample)."""
        self._check_record(record)
        record.reserve(1)
        self._append(record)

    def _check_record(self, record: FlightRecord) -> None:
        if not isinstance(record, FlightRecord) or record.num_vehicles != self.num_vehicles:
            raise ValueError(f"record must be a FlightRecord for {self.num_vehicles} vehicles: {record!r}")

    # ----- one step -------------------------------------------------------------------------------------

    def _physics_step(self, k: int) -> None:
        """Controller, exact integration at the step's acceleration, lags, wind, the new acceleration.

        k: the step's index within the current advance (it picks the wind's prepared innovation).
        """
        if self._ground_feedforward:
            self._drag_of(self._vel_rows, self._ground_drag)
        self.controller.update()

        half_dt_acc, mid_vel = self._half_dt_acc, self._mid_vel
        np.multiply(self._acc_pair, self._half_dt, out=half_dt_acc)
        np.add(self._vel_pair, half_dt_acc, out=mid_vel)
        np.multiply(mid_vel, self._dt_0d, out=self._pos_step)
        np.add(self._pos_pair, self._pos_step, out=self._pos_pair)
        np.add(mid_vel, half_dt_acc, out=self._vel_pair)

        change, actuator = self._actuator_step, self._actuator
        np.subtract(self.controller.command, actuator, out=change)
        np.multiply(change, self._lag_factor, out=change)
        np.add(actuator, change, out=actuator)

        if self._windy:
            self.wind.step(k)
        self._step_index += 1
        self._update_acceleration()

    def _update_acceleration(self) -> None:
        """The acceleration at the current state: thrust, gravity, drag."""
        np.hypot(self._tilt_n, self._tilt_e, out=self._tilt_norm)
        np.hypot(self._tilt_norm, self._one, out=self._sec_tilt)
        vertical = self._vertical_thrust
        np.divide(self._thrust, self._sec_tilt, out=vertical)
        np.multiply(self._tilt, vertical, out=self._acc_h)
        np.subtract(self._g0, vertical, out=self._acc_d)
        if self._has_drag:
            if self._windy:
                np.subtract(self._vel, self.wind.wind_ned_mps, out=self._air_vel)
                self._drag_of(self._air_vel_rows, self._drag)
            else:
                self._drag_of(self._vel_rows, self._drag)
            np.subtract(self._acc, self._drag, out=self._acc)

    def _drag_of(self, vel_rows: tuple[NDArray[np.float64], ...], out: NDArray[np.float64]) -> None:
        """out (3, N) = k |v| v per unit mass; vel_rows: v (3, N) and its three rows."""
        vel, north, east, down = vel_rows
        speed = self._speed
        np.hypot(north, east, out=self._speed_h)
        np.hypot(self._speed_h, down, out=speed)
        np.multiply(speed, self._drag_k, out=speed)
        np.multiply(vel, speed, out=out)

    def _append(self, record: FlightRecord) -> None:
        i = record._take_slot()
        record._times[i] = self._step_index * self._dt
        record._kinematics[i] = self._kinematics
        np.multiply(self._thrust, self._mass_0d, out=record._thrust[i])
        if self._windy:
            record._wind[i] = self.wind.wind_ned_mps

    # ----- state ----------------------------------------------------------------------------------------

    @property
    def pos_ned_m(self) -> NDArray[np.float64]:
        """(N, 3)."""
        return self._pos.T.copy()

    @property
    def vel_ned_mps(self) -> NDArray[np.float64]:
        """(N, 3)."""
        return self._vel.T.copy()

    @property
    def acc_ned_mps2(self) -> NDArray[np.float64]:
        """(N, 3) the acceleration at the current state (thrust, gravity, drag)."""
        return self._acc.T.copy()

    @property
    def thrust_n(self) -> NDArray[np.float64]:
        """(N,) collective thrust."""
        return self._thrust * self._mass

    @property
    def attitude_rad(self) -> NDArray[np.float64]:
        """(N, 3) roll, pitch, yaw (Z-Y-X Euler angles of the body in NED; yaw is held at 0)."""
        return _euler_from_tilt(self._tilt)

    @property
    def body_rates_radps(self) -> NDArray[np.float64]:
        """(N, 3) p, q, r: the body angular rates over the last physics step."""
        now = _euler_from_tilt(self._tilt)
        before = _euler_from_tilt(self._tilt - self._actuator_step[0:2])
        roll_rate = (now[:, 0] - before[:, 0]) / self._dt
        pitch_rate = (now[:, 1] - before[:, 1]) / self._dt
        # Z-Y-X kinematics with zero yaw rate: p = roll', q = pitch' cos(roll), r = -pitch' sin(roll).
        roll = now[:, 0]
        return np.stack((roll_rate, pitch_rate * np.cos(roll), -pitch_rate * np.sin(roll)), axis=1)

    @property
    def tilt_rad(self) -> NDArray[np.float64]:
        """(N,) the angle between the thrust axis and the vertical."""
        return np.arctan(np.hypot(self._tilt_n, self._tilt_e))

    @property
    def failsafe_active(self) -> NDArray[np.bool_]:
        """(N,) True where the setpoint timed out (braking or holding)."""
        return self.guided.phase != ReferencePhase.TRACKING

    @property
    def reference_phase(self) -> NDArray[np.int8]:
        """(N,) ReferencePhase values."""
        return self.guided.phase.copy()

    @property
    def reference_pos_ned_m(self) -> NDArray[np.float64]:
        """(N, 3) the position the controller tracks now (the last setpoint moved on, or the braking)."""
        return self._ref_pos.T.copy()

    @property
    def reference_vel_ned_mps(self) -> NDArray[np.float64]:
        """(N, 3)."""
        return self._ref_vel.T.copy()

    @property
    def reference_acc_ned_mps2(self) -> NDArray[np.float64]:
        """(N, 3)."""
        return self._ref_acc.T.copy()

    def reference_ned(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(position, velocity, acceleration) of the reference, each (N, 3): what POSITION_TARGET reports."""
        return self.reference_pos_ned_m, self.reference_vel_ned_mps, self.reference_acc_ned_mps2


def _euler_from_tilt(tilt: NDArray[np.float64]) -> NDArray[np.float64]:
    """(2, N) tilt vectors -> (N, 3) roll, pitch, yaw = 0.

    The body's down axis is (-t_n, -t_e, 1) / sqrt(1 + |t|^2) = (cos r sin p, -sin r, cos r cos p), so
    tan(pitch) = -t_n and roll = atan2(t_e, sqrt(1 + t_n^2)).
    """
    pitch = -np.arctan(tilt[0])
    roll = np.arctan2(tilt[1], np.hypot(1.0, tilt[0]))
    return np.stack((roll, pitch, np.zeros_like(roll)), axis=1)
