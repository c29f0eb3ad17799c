"""The autopilot of a batch of multirotors: guided-mode setpoints and the cascaded position controller.

Modelled on ArduPilot's GUIDED mode and AC_PosControl, for N vehicles at once, in local NED (north, east,
down; m, m/s, m/s^2).

GUIDED MODE (``GuidedMode``). A setpoint is a position, velocity and acceleration. Between setpoints the
reference moves on with them, p + v tau + a tau^2 / 2 and v + a tau (ArduPilot's update_pos_vel_accel),
so 10 Hz setpoints give a smooth reference at the physics rate. When no setpoint has come for longer than
the timeout (GUID_TIMEOUT) the vehicle brakes: the reference restarts at the vehicle's own position and
velocity and decelerates at the braking limit along that velocity until it stops, then holds that point
until a new setpoint arrives. The braking is acceleration-limited, not jerk-limited; the attitude lag
smooths the step in the commanded tilt.

POSITION CONTROLLER (``PositionController``), per step, with e_p = p_ref - p and e_v = v_ref - v:
    c     = Kp e_p, limited (horizontal norm; climb and descent apart)    position P -> velocity correction
    e     = v_ref + c - v = c + e_v                                        velocity error
    a_cmd = a_ref + Kv e + I + Kd de/dt (+ k |v| v, the fuselage drag, fed forward)
    I    += Ki e dt, norm-limited, and frozen on the axes whose output was limited (anti-windup)
The derivative is exact rather than differenced: de/dt = Kp e_v + (a_ref - a), with the vehicle's
acceleration a taken from its state (the velocity here is noise-free, so ArduPilot's 5 Hz D filter, there
for sensor noise, has nothing to filter). While c is at its limit the D term still uses Kp e_v.

Thrust per unit mass f = a_cmd - g (g = +g0 down). Altitude first: the upward part u = g0 - a_cmd_down is
kept (within the thrust range [T_min, T_max] / m) and only the horizontal part is cut, to
    |f_h| <= min(u tan(tilt_max), sqrt((T_max / m)^2 - u^2)),
so that neither the tilt limit nor the thrust limit costs altitude. The attitude is carried as the tilt
vector t = f_h / u (north, east), the tangent of the tilt along its direction: with yaw held at 0 it is
(-tan(pitch), tan(roll) / cos(pitch)), i.e. (-pitch, roll) to first order, and |t| = tan(tilt). The tilt
limit is then the disk |t| <= tan(tilt_max), a convex set, so the first-order attitude lag of t (in
dynamics.py) never leaves it. The collective thrust is u / cos(tilt) at the vehicle's current tilt
(ArduPilot's angle boost), so the vertical thrust is the commanded one while the attitude catches up.

SPEED. The controller reads the vehicle's fused state array (rows of ``StateRows`` by N vehicles,
component-major so that every row is contiguous). Its linear part (P, PID, feed-forward and the
integrator step) is one (9, R) x (R, M) matrix product per world of M vehicles (the same BLAS call in every
batch, so a world flies the same alone or among others); one comparison tells whether any limit could
bind, and only then does the exact limiting run (``_limit``), so an unlimited step costs a dozen array
operations.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from uavflight.energy import STANDARD_GRAVITY_MPS2
from uavflight.vehicle.params import (
    AirframeParams,
    GuidedModeParams,
    PositionControllerParams,
)

# A positive floor for divisions by norms that may be zero.
_TINY = 1e-12
#: Event step of a vehicle with nothing scheduled.
NEVER = np.iinfo(np.int64).max


class StateRows(IntEnum):
    """Rows of the fused (R, N) state array: the first row of each block (3 rows unless said)."""

    POS = 0  # vehicle position
    REF_POS = 3  # reference position
    VEL = 6
    REF_VEL = 9
    ACC = 12  # vehicle acceleration at the current state
    REF_ACC = 15
    INTEGRATOR = 18  # velocity-loop integrator (m/s^2)
    TILT = 21  # 2 rows: tilt vector north, east
    ONE = 23  # 1 row of ones, so that [tilt, 1, thrust] is the actuator block of four rows
    THRUST = 24  # 1 row: collective thrust per unit mass (m/s^2)
    DRAG = 25  # k |v_air| v_air (m/s^2)
    GROUND_DRAG = 28  # k |v| v with the ground velocity: the drag the autopilot can know of
    COUNT = 31


class ReferencePhase(IntEnum):
    """What a vehicle's reference is doing (stored per vehicle as an int8)."""

    TRACKING = 0  # following the last setpoint
    BRAKING = 1  # setpoint timed out: decelerating to a stop
    HOLDING = 2  # stopped after a timeout, holding position until a new setpoint


def gain_matrix(params: PositionControllerParams, dt_s: float, drag_row: int | None) -> NDArray[np.float64]:
    """(9, R): fused state -> [c (3), I_next (3), a_cmd before limits (3)], axis by axis.

    drag_row: the first row of the drag to feed forward (StateRows.DRAG or GROUND_DRAG), or None.
    """
    r = StateRows
    pos_p = (params.pos_p_xy, params.pos_p_xy, params.pos_p_z)
    vel_p = (params.vel_p_xy, params.vel_p_xy, params.vel_p_z)
    vel_i = (params.vel_i_xy, params.vel_i_xy, params.vel_i_z)
    vel_d = (params.vel_d_xy, params.vel_d_xy, params.vel_d_z)
    g = np.zeros((9, r.COUNT))
    for j in range(3):
        kp, kv, kidt, kd = pos_p[j], vel_p[j], vel_i[j] * dt_s, vel_d[j]
        corr, integ_next, acc = j, 3 + j, 6 + j
        # e_p = ref_pos - pos and so on: every error enters as +reference, -vehicle.
        for row, sign in ((r.REF_POS + j, 1.0), (r.POS + j, -1.0)):
            g[corr, row] = sign * kp
            g[integ_next, row] = sign * kidt * kp
            g[acc, row] = sign * kv * kp
        for row, sign in ((r.REF_VEL + j, 1.0), (r.VEL + j, -1.0)):
            g[integ_next, row] = sign * kidt
            g[acc, row] = sign * (kv + kd * kp)
        g[acc, r.REF_ACC + j] = 1.0 + kd  # feed-forward plus the D term's a_ref
        g[acc, r.ACC + j] = -kd
        g[integ_next, r.INTEGRATOR + j] = 1.0
        g[acc, r.INTEGRATOR + j] = 1.0
        if drag_row is not None:
            g[acc, drag_row + j] = 1.0
    return g


class PositionController:
    """Cascaded position controller for N vehicles; ``update()`` once per physics step.

    It reads the fused state (R, N) it is given (see ``StateRows``) and writes the command into
    ``command`` (4, N): tilt vector north, east (tangent of the tilt), 1, collective thrust per unit mass
    (m/s^2), laid out like the state's actuator block. It also leaves ``acc_cmd`` (3, N), the limited
    acceleration command, and which vehicles it had to limit, (N,) bool: ``tilt_limited`` (the horizontal
    part was cut) and ``thrust_limited`` (the upward part was cut at T_max, or, where the vertical loop
    integrates and so needs to know, at T_min).
    """

    def __init__(
        self,
        state: NDArray[np.float64],
        params: PositionControllerParams,
        airframe: AirframeParams,
        dt_s: float,
        drag_row: int | None,
        vehicles_per_world: int | None = None,
    ) -> None:
        """vehicles_per_world: the vehicles come in whole worlds of this many (None: one world of all)."""
        n = state.shape[1]
        m = n if vehicles_per_world is None else vehicles_per_world
        if isinstance(m, bool) or not isinstance(m, int) or m < 1 or n % m:
            raise ValueError(f"vehicles_per_world = {vehicles_per_world!r}: must divide the {n} vehicles")
        if not state.flags.c_contiguous:
            raise ValueError("state must be C-contiguous: the controller reads it through per-world views")
        self.params = params
        self._state = state
        self._gain = gain_matrix(params, dt_s, drag_row)
        self._out = np.zeros((9, n))  # [c, I_next, a_cmd]
        # The linear part as one product per world, (9, R) x (R, M) on (W, R, M) views: BLAS computes a
        # column of one (9, R) x (R, N) product differently with N (column blocks of 4 here, others
        # elsewhere), which would tie a world's flight to its batch; one call per world has the same
        # shape in every batch. About 5 us a step more than one product at W = 8 worlds of 5.
        self._state_by_world = state.reshape(state.shape[0], n // m, m).transpose(1, 0, 2)
        self._out_by_world = self._out.reshape(9, n // m, m).transpose(1, 0, 2)
        self.acc_cmd = self._out[6:9]
        self._integrator = state[StateRows.INTEGRATOR : StateRows.INTEGRATOR + 3]
        self._sec_tilt: NDArray[np.float64] = np.ones(n)

        g0 = STANDARD_GRAVITY_MPS2
        self._thrust_max = airframe.thrust_to_weight * g0  # per unit mass
        self._thrust_min = airframe.min_thrust_fraction * self._thrust_max
        self._tan_tilt = math.tan(params.tilt_max_rad)
        self._g0 = np.array(g0)
        self._thrust_min_0d = np.array(self._thrust_min)
        self._thrust_max_0d = np.array(self._thrust_max)
        self._tan_tilt_0d = np.array(self._tan_tilt)
        self._vel_p = np.array([params.vel_p_xy, params.vel_p_xy, params.vel_p_z])[:, None]
        self._vel_i_dt = np.array([params.vel_i_xy, params.vel_i_xy, params.vel_i_z])[:, None] * dt_s
        self._vertical_integrator = params.vel_i_z > 0.0

        # One test for every limit: rows 0-5 |c| and |I_next| against thresholds below which no norm
        # limit can bind (|x| <= sqrt(2) max|x_i|); row 6 |a_cmd_h| against u tan(tilt_max); row 7 u
        # against the upward thrust above which T_max, not the tilt, bounds the horizontal part.
        s2 = math.sqrt(2.0)
        self._check = np.zeros((8, n))
        self._threshold = np.zeros((8, n))
        self._threshold[0:6] = np.array(
            [
                params.pos_correction_max_xy_mps / s2,
                params.pos_correction_max_xy_mps / s2,
                min(params.pos_correction_max_up_mps, params.pos_correction_max_down_mps),
                params.vel_imax_xy_mps2 / s2,
                params.vel_imax_xy_mps2 / s2,
                params.vel_imax_z_mps2,
            ]
        )[:, None]
        self._threshold[7] = self._thrust_max * math.cos(params.tilt_max_rad)
        self._over = np.zeros((8, n), dtype=bool)
        self._up = self._check[7]  # upward thrust per unit mass, floored at T_min
        self._below_floor = np.zeros(n, dtype=bool)

        self.tilt_limited = np.zeros(n, dtype=bool)
        self.thrust_limited = np.zeros(n, dtype=bool)
        self._flags_set = False
        self.command = np.zeros((4, n))
        self.command[2] = 1.0

        # Views made once: making a view costs a quarter of an array operation.
        out = self._out
        self._out_limited_part = out[0:6]
        self._out_integrator_next = out[3:6]
        self._out_acc_h = out[6:8]
        self._out_acc_n, self._out_acc_e, self._out_acc_d = out[6], out[7], out[8]
        self._check_limited_part = self._check[0:6]
        self._check_acc_h = self._check[6]
        self._threshold_acc_h = self._threshold[6]
        self._command_tilt = self.command[0:2]
        self._command_thrust = self.command[3]

    def reset(self) -> None:
        """Clear the limit flags (the integrators live in the state, which the vehicle resets)."""
        self.tilt_limited.fill(False)
        self.thrust_limited.fill(False)
        self._flags_set = False

    def set_sec_tilt(self, sec_tilt: NDArray[np.float64]) -> None:
        """Where to read 1 / cos(current tilt) (N,), for the angle boost."""
        self._sec_tilt = sec_tilt

    def update(self) -> None:
        """One step of the cascade, from the state to ``command``."""
        up, check = self._up, self._check
        np.matmul(self._gain, self._state_by_world, out=self._out_by_world)
        np.abs(self._out_limited_part, out=self._check_limited_part)
        np.hypot(self._out_acc_n, self._out_acc_e, out=self._check_acc_h)
        np.subtract(self._g0, self._out_acc_d, out=up)
        below = 0
        if self._vertical_integrator:
            np.less(up, self._thrust_min_0d, out=self._below_floor)
            below = np.count_nonzero(self._below_floor)
        np.maximum(up, self._thrust_min_0d, out=up)
        np.multiply(up, self._tan_tilt_0d, out=self._threshold_acc_h)
        np.greater(check, self._threshold, out=self._over)
        if below or np.count_nonzero(self._over):
            self._limit()
            return
        if self._flags_set:
            self.reset()
        np.copyto(self._integrator, self._out_integrator_next)
        # No cap on the thrust needed here: u <= T_max cos(tilt_max) (row 7 of the check) and the current
        # tilt is within tilt_max (the lag stays in the disk), so u / cos(tilt) <= T_max.
        np.divide(self._out_acc_h, up, out=self._command_tilt)
        np.multiply(up, self._sec_tilt, out=self._command_thrust)

    def _limit(self) -> None:
        """The exact step when some limit may bind: correction and integrator norms, thrust, tilt."""
        p = self.params
        out = self._out
        corr, integ_next, acc = out[0:3], out[3:6], out[6:9]

        limited = corr.copy()
        norm = np.hypot(corr[0], corr[1])
        limited[0:2] *= np.minimum(1.0, p.pos_correction_max_xy_mps / np.maximum(norm, _TINY))
        # NED: climbing is a negative down component.
        np.clip(corr[2], -p.pos_correction_max_up_mps, p.pos_correction_max_down_mps, out=limited[2])
        change = limited - corr
        acc += self._vel_p * change
        integ_next += self._vel_i_dt * change
        corr[:] = limited
        norm = np.hypot(integ_next[0], integ_next[1])
        integ_next[0:2] *= np.minimum(1.0, p.vel_imax_xy_mps2 / np.maximum(norm, _TINY))
        np.clip(integ_next[2], -p.vel_imax_z_mps2, p.vel_imax_z_mps2, out=integ_next[2])

        up_raw = STANDARD_GRAVITY_MPS2 - acc[2]
        up = np.clip(up_raw, self._thrust_min, self._thrust_max, out=self._up)
        if self._vertical_integrator:
            np.not_equal(up_raw, up, out=self.thrust_limited)
        else:
            np.greater(up_raw, self._thrust_max, out=self.thrust_limited)
        h_limit = np.minimum(up * self._tan_tilt, np.sqrt(np.maximum(self._thrust_max**2 - up * up, 0.0)))
        h_norm = np.hypot(acc[0], acc[1])
        np.greater(h_norm, h_limit, out=self.tilt_limited)
        acc[0:2] *= np.where(self.tilt_limited, h_limit / np.maximum(h_norm, _TINY), 1.0)
        self._flags_set = True

        free_h = ~self.tilt_limited
        self._integrator[0:2, free_h] = integ_next[0:2, free_h]
        free_v = ~self.thrust_limited
        self._integrator[2, free_v] = integ_next[2, free_v]

        command = self.command
        np.divide(acc[0:2], up, out=command[0:2])
        np.minimum(up * self._sec_tilt, self._thrust_max, out=command[3])


class GuidedMode:
    """Setpoints, their timeout and the braking to a hover, for N vehicles.

    It writes the reference into the fused state's REF_POS, REF_VEL and REF_ACC rows (the vehicle
    integrates them between setpoints) and schedules its events in physics steps: a timeout (start
    braking) and the end of a braking (hold).
    """

    def __init__(self, state: NDArray[np.float64], params: GuidedModeParams, dt_s: float) -> None:
        n = state.shape[1]
        self.params = params
        self._dt = dt_s
        # "For longer than the timeout": the first step that starts more than timeout_s after the setpoint.
        self._timeout_steps = math.floor(params.setpoint_timeout_s / dt_s + 1e-9) + 1
        r = StateRows
        self._ref_pos = state[r.REF_POS : r.REF_POS + 3]
        self._ref_vel = state[r.REF_VEL : r.REF_VEL + 3]
        self._ref_acc = state[r.REF_ACC : r.REF_ACC + 3]
        self.phase = np.zeros(n, dtype=np.int8)
        self.last_setpoint_step = np.zeros(n, dtype=np.int64)
        self._event_step = np.full(n, NEVER, dtype=np.int64)
        self._stop_pos = np.zeros((3, n))
        self.next_event_step = NEVER

    def reset(self, step: int) -> None:
        """Every vehicle tracking the reference it has now, as if a setpoint had arrived at step."""
        self.phase.fill(ReferencePhase.TRACKING)
        self.last_setpoint_step.fill(step)
        self._event_step.fill(step + self._timeout_steps)
        self.next_event_step = step + self._timeout_steps

    def set_setpoints(
        self,
        rows: NDArray[np.intp],
        pos_ned_m: NDArray[np.float64],
        vel_ned_mps: NDArray[np.float64],
        acc_ned_mps2: NDArray[np.float64],
        step: int,
    ) -> None:
        """The vehicles in rows (indices) take those rows of the (N, 3) setpoint at physics step ``step``."""
        self._ref_pos[:, rows] = pos_ned_m[rows].T
        self._ref_vel[:, rows] = vel_ned_mps[rows].T
        self._ref_acc[:, rows] = acc_ned_mps2[rows].T
        self.phase[rows] = ReferencePhase.TRACKING
        self.last_setpoint_step[rows] = step
        self._event_step[rows] = step + self._timeout_steps
        self.next_event_step = int(self._event_step.min())

    def set_all_setpoints(
        self,
        pos_ned_m: NDArray[np.float64],
        vel_ned_mps: NDArray[np.float64],
        acc_ned_mps2: NDArray[np.float64],
        step: int,
    ) -> None:
        """Every vehicle takes its row of the (N, 3) setpoint now (physics step ``step``)."""
        self._ref_pos[:] = pos_ned_m.T
        self._ref_vel[:] = vel_ned_mps.T
        self._ref_acc[:] = acc_ned_mps2.T
        self.phase.fill(ReferencePhase.TRACKING)
        self.last_setpoint_step.fill(step)
        self._event_step.fill(step + self._timeout_steps)
        self.next_event_step = step + self._timeout_steps

    def handle_events(self, step: int, pos_ned_m: NDArray[np.float64], vel_ned_mps: NDArray[np.float64]) -> None:
        """Run the events due at ``step`` (before that step is integrated); pos, vel: (3, N) the vehicles'."""
        due = self._event_step <= step
        stopping = np.flatnonzero(due & (self.phase == ReferencePhase.BRAKING))
        if stopping.size:
            self._ref_pos[:, stopping] = self._stop_pos[:, stopping]
            self._ref_vel[:, stopping] = 0.0
            self._ref_acc[:, stopping] = 0.0
            self.phase[stopping] = ReferencePhase.HOLDING
            self._event_step[stopping] = NEVER
        timed_out = np.flatnonzero(due & (self.phase == ReferencePhase.TRACKING))
        if timed_out.size:
            self._start_braking(timed_out, step, pos_ned_m[:, timed_out], vel_ned_mps[:, timed_out])
        self.next_event_step = int(self._event_step.min())

    def _start_braking(
        self,
        rows: NDArray[np.intp],
        step: int,
        pos_ned_m: NDArray[np.float64],
        vel_ned_mps: NDArray[np.float64],
    ) -> None:
        decel = self.params.brake_accel_mps2
        speed = np.linalg.norm(vel_ned_mps, axis=0)
        duration_s = speed / decel
        self._ref_pos[:, rows] = pos_ned_m
        self._ref_vel[:, rows] = vel_ned_mps
        self._ref_acc[:, rows] = -decel * vel_ned_mps / np.maximum(speed, _TINY)
        # Where it comes to rest, p0 + v0 T / 2 exactly; the step grid ends the braking on or after T.
        self._stop_pos[:, rows] = pos_ned_m + 0.5 * vel_ned_mps * duration_s
        steps = np.maximum(np.ceil(duration_s / self._dt - 1e-9), 1).astype(np.int64)
        self.phase[rows] = ReferencePhase.BRAKING
        self._event_step[rows] = step + steps
