"""The vehicles' physics compiled: any number of 100 Hz steps of every vehicle of a batch in one call.

``MultirotorBatch`` (dynamics.py) is the model; with ``VehicleKernel.NUMBA`` (the default) its ``advance``
runs here, with ``VehicleKernel.NUMPY`` as the array operations of dynamics.py and controller.py, which stay
the reference implementation (tests/test_vehicle_kernel.py holds the two together over whole episodes). The
arithmetic is theirs, written out per vehicle and step: the GUIDED-mode events (timeout, braking, hold), the
cascaded controller with every limit, exact integration at the step's acceleration, the attitude and motor
lags, the gusts, the acceleration with the fuselage drag at the new state; then the sample the flight record
keeps, the propulsion power P(||v_air||) and, per call, its trapezoidal integral drawn from the battery.

Why: in numpy a step is a few dozen array operations whose cost is their number, not their size (4.3 ms a
slot per process whatever the number of vehicles, docs/performance.md); here it is the arithmetic, about
0.1 us per vehicle and step. Each vehicle is stepped alone, so its numbers do not depend on its batch.

Where it differs from the numpy code, only rounding can tell: the controller's linear part is summed term by
term instead of by a matrix product, and every vehicle takes the exact limiting step (the numpy code takes
a cheaper one when no limit can bind, which computes the same numbers).

Compiled once per machine: ``cache=True`` keeps the machine code in numba's cache (this package's
``__pycache__``, or ``NUMBA_CACHE_DIR`` where the user sets it), so later processes, the flight workers
included, load it in a fraction of a second. ``warm_up`` compiles (or loads) everything and says how long it
took (``rl.bench``'s ``compile_s``).
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
from numpy.typing import NDArray

from uavflight.vehicle.controller import NEVER, ReferencePhase, StateRows

# Where each scalar sits in the kernel's parameter vector (``parameter_vector``).
P_DT = 0
P_HALF_DT = 1
P_G0 = 2
P_MASS = 3
P_DRAG_K = 4
P_POS_P = 5  # 3: north, east, down
P_VEL_P = 8  # 3
P_VEL_I_DT = 11  # 3: the velocity I gain times dt
P_VEL_D = 14  # 3
P_CORR_XY = 17
P_CORR_UP = 18
P_CORR_DOWN = 19
P_IMAX_XY = 20
P_IMAX_Z = 21
P_THRUST_MIN = 22
P_THRUST_MAX = 23
P_TAN_TILT = 24
P_ALPHA_ATT = 25
P_ALPHA_MOTOR = 26
P_BRAKE = 27
P_POWER_P1 = 28  # the propulsion power model, uavflight.energy.propulsion_power_w
P_POWER_P2 = 29
P_POWER_2V0SQ = 30  # 2 v0^2
P_POWER_TIP_SQ = 31  # U_tip^2
P_POWER_PARASITE = 32  # 1/2 d0 rho s A0
P_CAPACITY_J = 33  # the battery, uavflight.vehicle.battery
P_CELLS = 34
P_CELL_EMPTY_V = 35
P_CELL_FULL_V = 36
P_COUNT = 37

# Where each switch sits in the kernel's integer vector.
F_FEEDFORWARD = 0  # 0: none, 1: the drag at the current state (calm air), 2: the ground-velocity drag (wind)
F_HAS_DRAG = 1
F_WINDY = 2
F_VERTICAL_INTEGRATOR = 3
F_COUNT = 4

FEEDFORWARD_NONE = 0
FEEDFORWARD_STATE_DRAG = 1
FEEDFORWARD_GROUND_DRAG = 2

_TINY = 1e-12  # controller.py's floor for divisions by norms
_TRACKING = int(ReferencePhase.TRACKING)
_BRAKING = int(ReferencePhase.BRAKING)
_HOLDING = int(ReferencePhase.HOLDING)
_NEVER = int(NEVER)

_POS = int(StateRows.POS)
_REF_POS = int(StateRows.REF_POS)
_VEL = int(StateRows.VEL)
_REF_VEL = int(StateRows.REF_VEL)
_ACC = int(StateRows.ACC)
_REF_ACC = int(StateRows.REF_ACC)
_INTEGRATOR = int(StateRows.INTEGRATOR)
_TILT = int(StateRows.TILT)
_THRUST = int(StateRows.THRUST)
_DRAG = int(StateRows.DRAG)
_GROUND_DRAG = int(StateRows.GROUND_DRAG)


# The helpers take and return numbers, never arrays: an array handed to a compiled function is reference
# counted at every call (two atomic operations), which in this loop cost more than the arithmetic.


@numba.njit(cache=True, nogil=True)
def _norm(x: float, y: float) -> float:
    """sqrt(x^2 + y^2): a third of hypot's cost; they agree to an ulp, and nothing here comes near overflow."""
    return math.sqrt(x * x + y * y)


@numba.njit(cache=True, nogil=True)
def _sec_tilt(tilt_n: float, tilt_e: float) -> float:
    """1 / cos(tilt) = sqrt(1 + |t|^2) of a tilt vector t (dynamics.py: hypot(|t|, 1))."""
    return math.sqrt(tilt_n * tilt_n + tilt_e * tilt_e + 1.0)


@numba.njit(cache=True, nogil=True)
def propulsion_power(speed: float, p1: float, p2: float, two_v0_sq: float, tip_sq: float, parasite: float) -> float:
    """P(V) of uavflight.energy.propulsion_power_w, term for term, for one horizontal airspeed."""
    v2 = speed * speed
    blade = p1 * (1.0 + 3.0 * v2 / tip_sq)
    x = v2 / two_v0_sq
    induced = p2 * math.sqrt(1.0 / (math.sqrt(1.0 + x * x) + x))
    return blade + induced + parasite * v2 * speed


@numba.njit(cache=True, nogil=True)
def _handle_event(
    s: NDArray[np.float64],
    i: int,
    step: int,
    p: NDArray[np.float64],
    phase: NDArray[np.int8],
    event_step: NDArray[np.int64],
    stop_pos: NDArray[np.float64],
) -> None:
    """controller.GuidedMode.handle_events for vehicle i, due at step: a braking ends, or a setpoint timed out."""
    if phase[i] == _BRAKING:
        for j in range(3):
            s[_REF_POS + j, i] = stop_pos[j, i]
            s[_REF_VEL + j, i] = 0.0
            s[_REF_ACC + j, i] = 0.0
        phase[i] = _HOLDING
        event_step[i] = _NEVER
    elif phase[i] == _TRACKING:
        decel = p[P_BRAKE]
        vn, ve, vd = s[_VEL, i], s[_VEL + 1, i], s[_VEL + 2, i]
        speed = math.sqrt(vn * vn + ve * ve + vd * vd)
        duration = speed / decel
        floor = max(speed, _TINY)
        for j in range(3):
            v = s[_VEL + j, i]
            s[_REF_POS + j, i] = s[_POS + j, i]
            s[_REF_VEL + j, i] = v
            s[_REF_ACC + j, i] = -decel * v / floor
            stop_pos[j, i] = s[_POS + j, i] + 0.5 * v * duration
        steps = max(math.ceil(duration / p[P_DT] - 1e-9), 1)
        phase[i] = _BRAKING
        event_step[i] = step + steps


@numba.njit(cache=True, nogil=True)
def _drag(vn: float, ve: float, vd: float, drag_k: float) -> tuple[float, float, float]:
    """k |v| v per unit mass (dynamics.MultirotorBatch._drag_of)."""
    speed = math.sqrt(vn * vn + ve * ve + vd * vd) * drag_k
    return vn * speed, ve * speed, vd * speed


@numba.njit(cache=True, nogil=True)
def _linear(
    kp: float,
    kv: float,
    kidt: float,
    kd: float,
    e_p: float,
    e_v: float,
    ref_acc: float,
    acc: float,
    integrator: float,
    feedforward: float,
) -> tuple[float, float, float]:
    """One axis of the controller's linear part (controller.gain_matrix): (c, I_next, a_cmd) before limits."""
    c = kp * e_p
    a = kv * c + (kv + kd * kp) * e_v + (1.0 + kd) * ref_acc - kd * acc + integrator + feedforward
    return c, integrator + kidt * (c + e_v), a


@numba.njit(cache=True, nogil=True)
def _clip(x: float, low: float, high: float) -> float:
    return min(max(x, low), high)


@numba.njit(cache=True, nogil=True)
def advance_batch(
    s: NDArray[np.float64],
    actuator_step: NDArray[np.float64],
    p: NDArray[np.float64],
    f: NDArray[np.int64],
    phase: NDArray[np.int8],
    event_step: NDArray[np.int64],
    stop_pos: NDArray[np.float64],
    gust: NDArray[np.float64],
    wind: NDArray[np.float64],
    phi: NDArray[np.float64],
    mean: NDArray[np.float64],
    innovations: NDArray[np.float64],
    first_step: int,
    num_steps: int,
    record_times: NDArray[np.float64],
    record_kinematics: NDArray[np.float64],
    record_thrust: NDArray[np.float64],
    record_wind: NDArray[np.float64],
    record_at: int,
    battery_energy_j: NDArray[np.float64],
    battery_charge_mah: NDArray[np.float64],
    power_w: NDArray[np.float64],
) -> int:
    """num_steps physics steps of every vehicle from physics step first_step; returns the next event's step.

    s (R, N): the fused state (controller.StateRows), updated in place with actuator_step (4, N), the guided
    mode's phase, event_step, stop_pos (N,), (N,), (3, N) and the wind's gust and wind (3, N); phi, mean
    (3, N) the gusts' factor and the mean wind; innovations (num_steps, 3, N) the steps' gust innovations.
    record_at >= 0: sample k goes to row record_at + k of the record arrays; < 0: nothing recorded.
    battery_energy_j of size N: the steps' propulsion energy (trapezoidal, as uavflight.energy integrates
    it) is drawn from the packs (battery.BatteryState.draw) and power_w (N,) left at the last state's power;
    of size 0: no battery.
    """
    n = s.shape[1]
    windy = f[F_WINDY] != 0
    has_drag = f[F_HAS_DRAG] != 0
    feedforward = f[F_FEEDFORWARD]
    vertical_integrator = f[F_VERTICAL_INTEGRATOR] != 0
    metered = battery_energy_j.size > 0
    dt, half_dt, g0, mass, drag_k = p[P_DT], p[P_HALF_DT], p[P_G0], p[P_MASS], p[P_DRAG_K]
    kp0, kp1, kp2 = p[P_POS_P], p[P_POS_P + 1], p[P_POS_P + 2]
    kv0, kv1, kv2 = p[P_VEL_P], p[P_VEL_P + 1], p[P_VEL_P + 2]
    ki0, ki1, ki2 = p[P_VEL_I_DT], p[P_VEL_I_DT + 1], p[P_VEL_I_DT + 2]
    kd0, kd1, kd2 = p[P_VEL_D], p[P_VEL_D + 1], p[P_VEL_D + 2]
    corr_xy, corr_up, corr_down = p[P_CORR_XY], p[P_CORR_UP], p[P_CORR_DOWN]
    imax_xy, imax_z = p[P_IMAX_XY], p[P_IMAX_Z]
    thrust_min, thrust_max, tan_tilt = p[P_THRUST_MIN], p[P_THRUST_MAX], p[P_TAN_TILT]
    alpha_att, alpha_motor = p[P_ALPHA_ATT], p[P_ALPHA_MOTOR]
    power = np.empty(n)
    energy = np.zeros(n)
    p1, p2, two_v0_sq, tip_sq = p[P_POWER_P1], p[P_POWER_P2], p[P_POWER_2V0SQ], p[P_POWER_TIP_SQ]
    parasite = p[P_POWER_PARASITE]
    if metered:
        for i in range(n):
            vn, ve = s[_VEL, i], s[_VEL + 1, i]
            if windy:
                vn, ve = vn - wind[0, i], ve - wind[1, i]
            power[i] = propulsion_power(_norm(vn, ve), p1, p2, two_v0_sq, tip_sq, parasite)
    # Step after step, each over every vehicle: the vehicles' steps are independent, so the processor
    # overlaps them (a vehicle's own steps form one chain of dependent divisions and square roots).
    for k in range(num_steps):
        step = first_step + k
        # The sample times as the record holds them: (step + 1) dt - step dt.
        width = (step + 1) * dt - step * dt
        for i in range(n):
            if event_step[i] <= step:
                _handle_event(s, i, step, p, phase, event_step, stop_pos)
            vn, ve, vd = s[_VEL, i], s[_VEL + 1, i], s[_VEL + 2, i]
            ff0 = ff1 = ff2 = 0.0
            if feedforward == FEEDFORWARD_GROUND_DRAG:
                ff0, ff1, ff2 = _drag(vn, ve, vd, drag_k)
                s[_GROUND_DRAG, i], s[_GROUND_DRAG + 1, i], s[_GROUND_DRAG + 2, i] = ff0, ff1, ff2
            elif feedforward == FEEDFORWARD_STATE_DRAG:
                ff0, ff1, ff2 = s[_DRAG, i], s[_DRAG + 1, i], s[_DRAG + 2, i]

            # The controller (controller.PositionController, its exact limiting step).
            e_v0, e_v1, e_v2 = s[_REF_VEL, i] - vn, s[_REF_VEL + 1, i] - ve, s[_REF_VEL + 2, i] - vd
            int0, int1, int2 = s[_INTEGRATOR, i], s[_INTEGRATOR + 1, i], s[_INTEGRATOR + 2, i]
            c0, i0, a0 = _linear(
                kp0, kv0, ki0, kd0, s[_REF_POS, i] - s[_POS, i], e_v0, s[_REF_ACC, i], s[_ACC, i], int0, ff0
            )
            c1, i1, a1 = _linear(
                kp1, kv1, ki1, kd1, s[_REF_POS + 1, i] - s[_POS + 1, i], e_v1, s[_REF_ACC + 1, i], s[_ACC + 1, i],
                int1, ff1,
            )  # fmt: skip
            c2, i2, a2 = _linear(
                kp2, kv2, ki2, kd2, s[_REF_POS + 2, i] - s[_POS + 2, i], e_v2, s[_REF_ACC + 2, i], s[_ACC + 2, i],
                int2, ff2,
            )  # fmt: skip
            # The correction's limits (horizontal norm; climb and descent apart) and what they change downstream.
            scale = min(1.0, corr_xy / max(_norm(c0, c1), _TINY))
            change0, change1, change2 = c0 * scale - c0, c1 * scale - c1, _clip(c2, -corr_up, corr_down) - c2
            a0, a1, a2 = a0 + kv0 * change0, a1 + kv1 * change1, a2 + kv2 * change2
            i0, i1, i2 = i0 + ki0 * change0, i1 + ki1 * change1, i2 + ki2 * change2
            scale = min(1.0, imax_xy / max(_norm(i0, i1), _TINY))
            i0, i1, i2 = i0 * scale, i1 * scale, _clip(i2, -imax_z, imax_z)
            up_raw = g0 - a2
            up = _clip(up_raw, thrust_min, thrust_max)
            thrust_limited = (up_raw != up) if vertical_integrator else (up_raw > thrust_max)
            h_limit = min(up * tan_tilt, math.sqrt(max(thrust_max * thrust_max - up * up, 0.0)))
            h_norm = _norm(a0, a1)
            if h_norm > h_limit:  # the tilt (or T_max) cuts the horizontal part; its integrators hold
                ratio = h_limit / max(h_norm, _TINY)
                a0, a1 = a0 * ratio, a1 * ratio
            else:
                s[_INTEGRATOR, i], s[_INTEGRATOR + 1, i] = i0, i1
            if not thrust_limited:
                s[_INTEGRATOR + 2, i] = i2
            tilt_n, tilt_e, thrust = s[_TILT, i], s[_TILT + 1, i], s[_THRUST, i]
            cmd_n, cmd_e = a0 / up, a1 / up
            cmd_thrust = min(up * _sec_tilt(tilt_n, tilt_e), thrust_max)

            # Vehicle and reference alike, exact for the step's constant acceleration.
            for r in range(6):
                half_dt_acc = s[_ACC + r, i] * half_dt
                mid_vel = s[_VEL + r, i] + half_dt_acc
                s[_POS + r, i] = s[_POS + r, i] + mid_vel * dt
                s[_VEL + r, i] = mid_vel + half_dt_acc
            # The attitude and motor lags, exact for the held command.
            change_n, change_e = (cmd_n - tilt_n) * alpha_att, (cmd_e - tilt_e) * alpha_att
            change_thrust = (cmd_thrust - thrust) * alpha_motor
            tilt_n, tilt_e, thrust = tilt_n + change_n, tilt_e + change_e, thrust + change_thrust
            s[_TILT, i], s[_TILT + 1, i], s[_THRUST, i] = tilt_n, tilt_e, thrust
            actuator_step[0, i], actuator_step[1, i], actuator_step[3, i] = change_n, change_e, change_thrust
            if windy:
                for j in range(3):
                    gust[j, i] = gust[j, i] * phi[j, i] + innovations[k, j, i]
                    wind[j, i] = mean[j, i] + gust[j, i]

            # The acceleration at the new state: thrust, gravity, drag (MultirotorBatch._update_acceleration).
            vertical = thrust / _sec_tilt(tilt_n, tilt_e)
            acc0, acc1, acc2 = tilt_n * vertical, tilt_e * vertical, g0 - vertical
            if has_drag:
                vn, ve, vd = s[_VEL, i], s[_VEL + 1, i], s[_VEL + 2, i]
                if windy:
                    vn, ve, vd = vn - wind[0, i], ve - wind[1, i], vd - wind[2, i]
                d0, d1, d2 = _drag(vn, ve, vd, drag_k)
                s[_DRAG, i], s[_DRAG + 1, i], s[_DRAG + 2, i] = d0, d1, d2
                acc0, acc1, acc2 = acc0 - d0, acc1 - d1, acc2 - d2
            s[_ACC, i], s[_ACC + 1, i], s[_ACC + 2, i] = acc0, acc1, acc2

            if record_at >= 0:
                row = record_at + k
                for j in range(3):
                    record_kinematics[row, 0, j, i] = s[_POS + j, i]
                    record_kinematics[row, 1, j, i] = s[_VEL + j, i]
                    record_kinematics[row, 2, j, i] = s[_ACC + j, i]
                record_thrust[row, i] = thrust * mass
                if windy:
                    for j in range(3):
                        record_wind[row, j, i] = wind[j, i]
            if metered:
                vn, ve = s[_VEL, i], s[_VEL + 1, i]
                if windy:
                    vn, ve = vn - wind[0, i], ve - wind[1, i]
                before = power[i]
                power[i] = propulsion_power(_norm(vn, ve), p1, p2, two_v0_sq, tip_sq, parasite)
                energy[i] += width * (power[i] + before) / 2.0
        if record_at >= 0:
            record_times[record_at + k] = (step + 1) * dt
    end = first_step + num_steps
    next_event = _NEVER
    for i in range(n):
        if event_step[i] <= end:
            _handle_event(s, i, end, p, phase, event_step, stop_pos)
        next_event = min(next_event, event_step[i])
        if metered and num_steps > 0:
            soc = _clip(1.0 - battery_energy_j[i] / p[P_CAPACITY_J], 0.0, 1.0)
            volts = p[P_CELLS] * (p[P_CELL_EMPTY_V] + soc * (p[P_CELL_FULL_V] - p[P_CELL_EMPTY_V]))
            battery_charge_mah[i] += energy[i] / volts / 3.6
            battery_energy_j[i] += energy[i]
            power_w[i] = power[i]
    return next_event


@numba.njit(cache=True, nogil=True)
def take_setpoints(
    s: NDArray[np.float64],
    mask: NDArray[np.bool_],
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    acc: NDArray[np.float64],
    phase: NDArray[np.int8],
    last_setpoint_step: NDArray[np.int64],
    event_step: NDArray[np.int64],
    step: int,
    timeout_steps: int,
) -> int:
    """controller.GuidedMode.set_setpoints: the vehicles where mask (N,) is set take their rows of pos, vel,
    acc (N, 3) at physics step ``step``. Returns the next event's step, or -1 (nothing taken) where a masked
    row is not finite (the caller names it)."""
    n = s.shape[1]
    for i in range(n):
        if mask[i]:
            for j in range(3):
                if not (np.isfinite(pos[i, j]) and np.isfinite(vel[i, j]) and np.isfinite(acc[i, j])):
                    return -1
    next_event = _NEVER
    for i in range(n):
        if mask[i]:
            for j in range(3):
                s[_REF_POS + j, i] = pos[i, j]
                s[_REF_VEL + j, i] = vel[i, j]
                s[_REF_ACC + j, i] = acc[i, j]
            phase[i] = _TRACKING
            last_setpoint_step[i] = step
            event_step[i] = step + timeout_steps
        next_event = min(next_event, event_step[i])
    return next_event


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernel, on a throw-away batch; the seconds it took."""
    from uavflight.vehicle.battery import BatteryParams
    from uavflight.vehicle.dynamics import FlightRecord, MultirotorBatch
    from uavflight.vehicle.params import VehicleKernel
    from uavflight.vehicle.wind import WindModel, WindParams

    start = time.perf_counter()
    batch = MultirotorBatch(
        1, wind=WindParams(model=WindModel.MEAN_AND_GUSTS), battery=BatteryParams(), kernel=VehicleKernel.NUMBA
    )
    record = FlightRecord(1, 2)
    batch.record_state(record)
    batch.set_setpoints(np.ones(1, dtype=np.bool_), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)))
    batch.advance(1, record)
    batch.advance(1)
    return time.perf_counter() - start
