"""Parameters of the simulated multirotor: airframe, position controller, guided mode, physics rate.

Kept apart from the dynamics and the controller (as RotorPy keeps its vehicle parameters apart), one
default each, every value the paper does not give citing where it comes from. SI units throughout;
angles in radians, rates in hertz, time constants in seconds.

The body that flies is the paper's rotorcraft, ``uavflight.energy.RotorcraftPowerParams``: its mass, fuselage
drag area S_FP = d0 s A0 and the air density are read from there, so that the drag force the vehicle flies
against is the one whose parasite power the energy model charges for, D = 1/2 rho S_FP V^2, and one value of
each lives in one place (docs/model.md, "One airframe"). ``AirframeParams`` holds the rest of the airframe:
thrust range and actuator lags.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from uavflight.checks import require_in_range, require_nonnegative, require_positive
from uavflight.guidance.limits import KinematicLimits
from uavflight.vehicle.sensors import PositionFixNoise

_LIMITS = KinematicLimits()


class VehicleKernel(Enum):
    """What steps the vehicles' physics: the same model either way (to rounding), at different speeds."""

    NUMBA = "numba"  # uavflight.vehicle.kernel: every vehicle and step compiled, in one call per advance
    NUMPY = "numpy"  # dynamics.py's array operations per step: the reference implementation


@dataclass(frozen=True)
class AirframeParams:
    """The airframe's thrust range and actuator lags (mass, drag and air density: the rotorcraft's)."""

    # PX4 MPC_THR_HOVER default 0.5: hover at half of the collective thrust, i.e. thrust-to-weight 2 with
    # the linear thrust curve that PX4's hover-thrust estimator assumes.
    thrust_to_weight: float = 2.0
    # PX4 MPC_THR_MIN default 0.12: the least collective thrust the position controller commands, as a
    # fraction of the maximum (props keep spinning, attitude stays controllable).
    min_thrust_fraction: float = 0.12
    # ArduPilot ATC_INPUT_TC, Copter default 0.15 s: the time constant with which the attitude follows
    # its target.
    attitude_time_constant_s: float = 0.15
    # PX4's x500 in Gazebo (gz MulticopterMotorModel): rotor time constants 0.0125 s up, 0.025 s down;
    # one first-order lag for the collective thrust, the slower of the two.
    motor_time_constant_s: float = 0.025

    def __post_init__(self) -> None:
        require_positive(self, ("attitude_time_constant_s", "motor_time_constant_s"))
        require_in_range(self, "thrust_to_weight", 1.0, math.inf, low_open=True, high_open=True)
        # The least thrust must lie below the weight, or the vehicle could not descend or hold altitude.
        require_in_range(self, "min_thrust_fraction", 0.0, 1.0 / self.thrust_to_weight, high_open=True)


@dataclass(frozen=True)
class PositionControllerParams:
    """The cascade position P -> velocity PID -> acceleration -> tilt and thrust, ArduPilot's AC_PosControl.

    Gains are ArduPilot Copter's PSC_* defaults (libraries/AC_AttitudeControl/AC_PosControl.cpp, "default
    gains for Copter"), in SI units as there: position P 1/s, velocity P 1/s, velocity I 1/s^2, velocity
    D dimensionless. They were checked against the tracking they must deliver rather than retuned: on
    the jerk-limited reference of ``KinematicLimits`` (20 m/s, 5 m/s^2, 5 m/s^3) at 10 Hz setpoints the
    horizontal error is at most 0.36 m (p95 0.32 m), a tenth of the fleet's tracking tolerance, and the
    horizontal velocity loop, with the attitude and motor lags, keeps 62 deg of phase margin at
    2.2 rad/s. Doubling both P gains (2, 4; still inside ArduPilot's documented ranges) halves the error
    (0.15 m) but slows the integrator's closed-loop mode from 0.47 to 0.26 1/s; the stock gains stay,
    being what a stock ArduCopter would fly.
    """

    pos_p_xy: float = 1.0  # PSC_POSXY_P
    pos_p_z: float = 1.0  # PSC_POSZ_P
    vel_p_xy: float = 2.0  # PSC_VELXY_P
    vel_i_xy: float = 1.0  # PSC_VELXY_I
    vel_d_xy: float = 0.5  # PSC_VELXY_D
    vel_p_z: float = 5.0  # PSC_VELZ_P
    # Copter has no vertical velocity I: its vertical integrator is PSC_ACCZ_I on the throttle, which
    # corrects a throttle-to-thrust model error that this vehicle does not have (its thrust is exact).
    vel_i_z: float = 0.0
    vel_d_z: float = 0.0  # PSC_VELZ_D, Copter default 0
    vel_imax_xy_mps2: float = 10.0  # PSC_VELXY_IMAX 1000 cm/s^2
    vel_imax_z_mps2: float = 10.0  # PSC_VELZ_IMAX 1000 cm/s^2
    # AC_PosControl.h POSCONTROL_SPEED, _SPEED_UP, _SPEED_DOWN (500, 250, 150 cm/s): how fast the
    # position P may pull the vehicle back onto its reference, on top of the reference's own velocity.
    pos_correction_max_xy_mps: float = 5.0
    pos_correction_max_up_mps: float = 2.5
    pos_correction_max_down_mps: float = 1.5
    # PX4 MPC_TILTMAX_AIR default 45 deg. ArduCopter's ANGLE_MAX default (30 deg) gives at most
    # g tan 30 = 5.66 m/s^2, less than a_max = 5 m/s^2 plus the fuselage drag at 17.5 m/s (1.4 m/s^2)
    # that the reference asks for, so the reference could not be flown.
    tilt_max_rad: float = math.radians(45.0)
    # Feed the vehicle's own fuselage drag forward (k |v| v with its ground velocity: the autopilot knows
    # its velocity, not the wind); the integrator takes what is left.
    drag_feedforward: bool = True

    def __post_init__(self) -> None:
        require_positive(
            self,
            (
                "pos_p_xy",
                "pos_p_z",
                "vel_p_xy",
                "vel_p_z",
                "pos_correction_max_xy_mps",
                "pos_correction_max_up_mps",
                "pos_correction_max_down_mps",
            ),
        )
        require_nonnegative(self, ("vel_i_xy", "vel_i_z", "vel_d_xy", "vel_d_z", "vel_imax_xy_mps2", "vel_imax_z_mps2"))
        require_in_range(self, "tilt_max_rad", 0.0, math.pi / 2.0, low_open=True, high_open=True)
        if not isinstance(self.drag_feedforward, bool):
            raise ValueError(f"PositionControllerParams.drag_feedforward = {self.drag_feedforward!r}: must be a bool")


@dataclass(frozen=True)
class GuidedModeParams:
    """What the vehicle does with its setpoints over time (ArduPilot's GUIDED mode)."""

    # ArduCopter GUID_TIMEOUT default 3 s: with no new setpoint for longer, the vehicle stops.
    setpoint_timeout_s: float = 3.0
    # The braking deceleration after a timeout: the fleet's a_max (Table I), the largest the reference
    # itself uses, so the vehicle stops as fast as it was allowed to fly.
    brake_accel_mps2: float = _LIMITS.accel_max_mps2

    def __post_init__(self) -> None:
        require_positive(self, ("setpoint_timeout_s", "brake_accel_mps2"))


@dataclass(frozen=True)
class MultirotorParams:
    """Everything a simulated multirotor needs besides the wind and the power model: airframe, autopilot,
    sensors, physics rate."""

    airframe: AirframeParams = field(default_factory=AirframeParams)
    controller: PositionControllerParams = field(default_factory=PositionControllerParams)
    guided: GuidedModeParams = field(default_factory=GuidedModeParams)
    # The GNSS receiver's fix noise: what the telemetry's positions carry, and the ground filter's R.
    gnss: PositionFixNoise = field(default_factory=PositionFixNoise)
    # docs/design.md (one slot's data path): 100 Hz physics under 10 Hz setpoints, ten steps per setpoint.
    physics_rate_hz: float = 100.0

    def __post_init__(self) -> None:
        for name, kind in (
            ("airframe", AirframeParams),
            ("controller", PositionControllerParams),
            ("guided", GuidedModeParams),
            ("gnss", PositionFixNoise),
        ):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"MultirotorParams.{name} = {getattr(self, name)!r}: must be a {kind.__name__}")
        require_positive(self, ("physics_rate_hz",))

    @property
    def physics_dt_s(self) -> float:
        return 1.0 / self.physics_rate_hz
