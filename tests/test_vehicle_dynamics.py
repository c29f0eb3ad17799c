"""The batched multirotor: hover, tilt limit, tracking of jerk-limited references, failsafe, wind, inputs.

References are built here with ruckig directly (the fleet's planner is not used), sent as 10 Hz
setpoints of position, velocity and acceleration, and the flown trajectory is compared with the ruckig
trajectory itself at the physics rate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory
from scipy.spatial.transform import Rotation

from uavflight.energy import STANDARD_GRAVITY_MPS2, RotorcraftPowerParams, propulsion_energy_j, propulsion_power_w
from uavflight.vehicle.controller import PositionController, ReferencePhase, StateRows
from uavflight.vehicle.dynamics import FlightRecord, MultirotorBatch
from uavflight.vehicle.params import (
    AirframeParams,
    GuidedModeParams,
    MultirotorParams,
    PositionControllerParams,
)
from uavflight.vehicle.wind import DrydenLowAltitude, WindField, WindModel, WindParams

G0 = STANDARD_GRAVITY_MPS2
ALTITUDE_M = 200.0
ORIGIN_NED = np.array([300.0, 200.0, -ALTITUDE_M])
V_MAX, A_MAX, J_MAX = 20.0, 5.0, 5.0
SETPOINT_DT_S = 0.1
STEPS_PER_SETPOINT = 10
DEFAULT_PARAMS = MultirotorParams()


# ----- references ---------------------------------------------------------------------------------------


def _velocity_profile(dofs: int, v0, a0, v1, v_max: float, a_max: float, j_max: float) -> Trajectory:
    otg = Ruckig(dofs)
    inp = InputParameter(dofs)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position = [0.0] * dofs
    inp.current_velocity = list(v0)
    inp.current_acceleration = list(a0)
    inp.target_velocity = list(v1)
    inp.target_acceleration = [0.0] * dofs
    inp.max_velocity = [v_max] * dofs
    inp.max_acceleration = [a_max] * dofs
    inp.max_jerk = [j_max] * dofs
    traj = Trajectory(dofs)
    assert otg.calculate(inp, traj) == Result.Working
    return traj


def straight_reference():
    """Rest -> 20 m/s -> 5 s cruise -> rest -> 5 s hover, along a fixed horizontal direction (norms: 20, 5,
    5 exactly). Returns ref(t) -> (pos, vel, acc) NED offsets, and the duration."""
    up = _velocity_profile(1, [0.0], [0.0], [V_MAX], V_MAX, A_MAX, J_MAX)
    down = _velocity_profile(1, [V_MAX], [0.0], [0.0], V_MAX, A_MAX, J_MAX)
    cruise_s = 5.0
    p_up = up.at_time(up.duration)[0][0]
    p_down = down.at_time(down.duration)[0][0]
    direction = np.array([math.cos(0.5), math.sin(0.5), 0.0])

    def along(t: float) -> tuple[float, float, float]:
        if t < up.duration:
            return tuple(x[0] for x in up.at_time(t))
        t -= up.duration
        if t < cruise_s:
            return p_up + V_MAX * t, V_MAX, 0.0
        t -= cruise_s
        if t < down.duration:
            p, v, a = (x[0] for x in down.at_time(t))
            return p_up + V_MAX * cruise_s + p, v, a
        return p_up + V_MAX * cruise_s + p_down, 0.0, 0.0

    def ref(t: float):
        p, v, a = along(t)
        return p * direction, v * direction, a * direction

    return ref, up.duration + cruise_s + down.duration + 5.0


def circle_reference(speed_mps: float = 15.0, radius_m: float = 100.0, slots: int = 40):
    """What the fleet does with a turning command: per 1 s slot, ruckig (velocity interface, per-axis
    limits scaled by 1/sqrt(2) so the norms stay within 20, 5, 5) from the reference's state to the next
    velocity on a circle, ramping the speed up over the first four slots."""
    rate = speed_mps / radius_m
    scale = 1.0 / math.sqrt(2.0)
    segments = []
    pos, vel, acc = np.zeros(2), np.zeros(2), np.zeros(2)
    for k in range(slots):
        heading = rate * (k + 1)
        target = speed_mps * min(1.0, (k + 1) / 4) * np.array([-math.sin(heading), math.cos(heading)])
        traj = _velocity_profile(2, vel, acc, target, V_MAX * scale, A_MAX * scale, J_MAX * scale)
        segments.append((pos.copy(), traj))
        p, v, a = traj.at_time(1.0)
        pos, vel, acc = pos + np.array(p), np.array(v), np.array(a)

    def ref(t: float):
        k = min(math.floor(t + 1e-9), slots - 1)
        start, traj = segments[k]
        p, v, a = traj.at_time(t - k)
        return np.r_[start + p, 0.0], np.r_[v, 0.0], np.r_[a, 0.0]

    return ref, float(slots)


def fly_reference(ref, duration_s: float, params: MultirotorParams = DEFAULT_PARAMS, every: int = 1):
    """Fly one vehicle along ref with setpoints every `every` physics steps (10 = 10 Hz); return the record
    and the reference positions at the recorded times."""
    batch = MultirotorBatch(1, params)
    batch.reset(ORIGIN_NED[None])
    steps = round(duration_s / batch.physics_dt_s)
    record = FlightRecord(1, steps + 1)
    batch.record_state(record)
    mask = np.ones(1, dtype=bool)
    for k in range(0, steps, every):
        p, v, a = ref(k * batch.physics_dt_s)
        batch.set_setpoints(mask, (ORIGIN_NED + p)[None], v[None], a[None])
        batch.advance(every, record)
    truth = np.array([ref(t)[0] for t in record.times_s]) + ORIGIN_NED
    return record, truth


def horizontal_error_m(record: FlightRecord, truth: np.ndarray) -> np.ndarray:
    return np.linalg.norm(record.pos_ned_m[:, 0, :2] - truth[:, :2], axis=1)


# ----- hover --------------------------------------------------------------------------------------------


def test_hover_needs_exactly_the_weight() -> None:
    batch = MultirotorBatch(3)
    start = ORIGIN_NED + np.array([[0.0, 0.0, 0.0], [50.0, -20.0, 10.0], [-7.0, 3.0, -40.0]])
    batch.reset(start)
    weight_n = 20.0  # Zeng 2019's rotorcraft
    assert batch.thrust_n == pytest.approx(np.full(3, weight_n), rel=1e-12)
    batch.advance(250)  # inside the setpoint timeout
    np.testing.assert_allclose(batch.thrust_n, weight_n, rtol=1e-12)
    np.testing.assert_allclose(batch.pos_ned_m, start, atol=1e-9)
    np.testing.assert_allclose(batch.attitude_rad, 0.0, atol=1e-12)
    np.testing.assert_allclose(batch.acc_ned_mps2, 0.0, atol=1e-12)


def test_hover_settles_to_the_weight_from_a_disturbance() -> None:
    batch = MultirotorBatch(2)
    start = np.tile(ORIGIN_NED, (2, 1))
    batch.reset(start, vel_ned_mps=np.array([[0.0, 2.0, 0.0], [-1.0, 0.5, 0.5]]))
    batch.set_setpoints(np.ones(2, dtype=bool), start, np.zeros((2, 3)), np.zeros((2, 3)))
    for _ in range(30):  # 30 s of a hold setpoint at 10 Hz
        for _ in range(10):
            batch.set_setpoints(np.ones(2, dtype=bool), start, np.zeros((2, 3)), np.zeros((2, 3)))
            batch.advance(10)
    np.testing.assert_allclose(batch.thrust_n, 20.0, rtol=1e-7)
    np.testing.assert_allclose(batch.pos_ned_m, start, atol=1e-5)
    np.testing.assert_allclose(batch.vel_ned_mps, 0.0, atol=1e-5)


# ----- attitude, thrust and the tilt limit ----------------------------------------------------------------


def _thrust_acceleration(attitude_rad: np.ndarray, thrust_n: np.ndarray, mass_kg: float) -> np.ndarray:
    """(..., 3) thrust / m along the body's up axis, from roll, pitch, yaw (..., 3) and thrust (...,),
    by scipy's rotations."""
    roll, pitch, yaw = np.moveaxis(attitude_rad.reshape(-1, 3), -1, 0)
    body_to_ned = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll])).as_matrix()
    body_down = body_to_ned[:, :, 2].reshape(attitude_rad.shape)
    return -(thrust_n / mass_kg)[..., None] * body_down


@settings(max_examples=12)
@given(
    heading=st.floats(0.0, 2.0 * math.pi),
    demand_mps2=st.floats(1.0, 40.0),
    tilt_max_deg=st.floats(15.0, 60.0),
    drag=st.booleans(),
)
def test_tilt_limit_bounds_the_horizontal_acceleration(heading, demand_mps2, tilt_max_deg, drag) -> None:
    """Level flight under an acceleration demand up to 4 g, reversed halfway: the tilt never exceeds
    tilt_max; the thrust's horizontal part never exceeds (g0 - its vertical part) tan(tilt_max), exactly;
    and with the altitude held that is g0 tan(tilt_max), up to the altitude loop's transients."""
    body = RotorcraftPowerParams() if drag else RotorcraftPowerParams(fuselage_drag_ratio=0.0)
    tilt_max = math.radians(tilt_max_deg)
    params = MultirotorParams(controller=PositionControllerParams(tilt_max_rad=tilt_max))
    batch = MultirotorBatch(1, params, rotorcraft=body)
    batch.reset(ORIGIN_NED[None])
    demand = demand_mps2 * np.array([math.cos(heading), math.sin(heading), 0.0])
    pos, vel = ORIGIN_NED.copy(), np.zeros(3)
    attitude, thrust, tilt, velocity, acceleration = [], [], [], [], []
    for n in range(40):
        acc = demand if n < 20 else -demand
        batch.set_setpoints(np.ones(1, dtype=bool), pos[None], vel[None], acc[None])
        pos, vel = pos + vel * SETPOINT_DT_S + 0.5 * acc * SETPOINT_DT_S**2, vel + acc * SETPOINT_DT_S
        for _ in range(STEPS_PER_SETPOINT):
            batch.advance(1)
            attitude.append(batch.attitude_rad[0])
            thrust.append(batch.thrust_n[0])
            tilt.append(batch.tilt_rad[0])
            velocity.append(batch.vel_ned_mps[0])
            acceleration.append(batch.acc_ned_mps2[0])
    thrust_acc = _thrust_acceleration(np.array(attitude), np.array(thrust), body.mass_kg)
    v = np.array(velocity)
    drag_acc = body.drag_coefficient_per_m * np.linalg.norm(v, axis=1, keepdims=True) * v
    # The acceleration is thrust, gravity and drag, nothing else.
    np.testing.assert_allclose(np.array(acceleration), thrust_acc + np.array([0.0, 0.0, G0]) - drag_acc, atol=1e-9)
    horizontal = np.hypot(thrust_acc[:, 0], thrust_acc[:, 1])
    assert max(tilt) <= tilt_max * (1.0 + 1e-12)
    assert (horizontal / (-thrust_acc[:, 2] * math.tan(tilt_max))).max() <= 1.0 + 1e-9
    assert (horizontal / (G0 * math.tan(tilt_max))).max() <= 1.005  # measured at most 1.0025 (58 deg)


def test_attitude_follows_a_steady_acceleration() -> None:
    """A steady acceleration of 1.5 m/s^2 without drag (reached with a jerk ramp, then held 15 s for the
    velocity loop's integrator to settle): north, pitch -atan(1.5 / g0) and no roll; east, roll
    atan(1.5 / g0); thrust m sqrt(g0^2 + 1.5^2)."""
    body = RotorcraftPowerParams(fuselage_drag_ratio=0.0)
    batch = MultirotorBatch(2, rotorcraft=body)
    start = np.tile(ORIGIN_NED, (2, 1))
    batch.reset(start)
    accel, ramp_s = 1.5, 1.0
    direction = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

    def ref(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        jerk = accel / ramp_s
        if t < ramp_s:
            return jerk * t**3 / 6, jerk * t**2 / 2, jerk * t
        t -= ramp_s
        p0, v0 = jerk * ramp_s**3 / 6, jerk * ramp_s**2 / 2
        return p0 + v0 * t + accel * t**2 / 2, v0 + accel * t, accel

    for k in range(160):
        p, v, a = ref(k * SETPOINT_DT_S)
        batch.set_setpoints(np.ones(2, dtype=bool), start + p * direction, v * direction, a * direction)
        batch.advance(STEPS_PER_SETPOINT)
    angle = math.atan(accel / G0)
    np.testing.assert_allclose(batch.attitude_rad[0], [0.0, -angle, 0.0], atol=1e-4)
    np.testing.assert_allclose(batch.attitude_rad[1], [angle, 0.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(batch.thrust_n, body.mass_kg * math.hypot(G0, accel), rtol=1e-5)
    np.testing.assert_allclose(batch.acc_ned_mps2, accel * direction, atol=1e-3)


def test_body_rates_match_the_rotation_between_steps() -> None:
    """p, q, r against the rotation vector of R_k^T R_k+1 over one step (scipy), during a turn."""
    batch = MultirotorBatch(1)
    batch.reset(ORIGIN_NED[None])
    ref, _ = circle_reference(slots=6)
    rates, rotvecs = [], []
    for k in range(50):
        p, v, a = ref(k * SETPOINT_DT_S)
        batch.set_setpoints(np.ones(1, dtype=bool), (ORIGIN_NED + p)[None], v[None], a[None])
        for _ in range(STEPS_PER_SETPOINT):
            roll, pitch, yaw = batch.attitude_rad[0]
            before = Rotation.from_euler("ZYX", [yaw, pitch, roll])
            batch.advance(1)
            roll, pitch, yaw = batch.attitude_rad[0]
            after = Rotation.from_euler("ZYX", [yaw, pitch, roll])
            rotvecs.append((before.inv() * after).as_rotvec() / batch.physics_dt_s)
            rates.append(batch.body_rates_radps[0])
    rates, rotvecs = np.array(rates), np.array(rotvecs)
    assert np.abs(rates).max() > 0.05  # the turn really rotates the body
    np.testing.assert_allclose(rates, rotvecs, atol=2e-3)


# ----- tracking -----------------------------------------------------------------------------------------

# Measured with the default parameters (ArduPilot Copter PSC gains), 10 Hz setpoints: straight p95 0.315 m,
# max 0.358 m; circle p95 0.196 m, max 0.286 m; altitude error at most 6.4 mm and 3.6 mm.


def test_tracks_a_jerk_limited_straight_profile() -> None:
    record, truth = fly_reference(*straight_reference(), every=STEPS_PER_SETPOINT)
    error = horizontal_error_m(record, truth)
    assert np.percentile(error, 95) < 0.34
    assert error.max() < 0.39
    altitude_error = np.abs(record.pos_ned_m[:, 0, 2] - ORIGIN_NED[2])
    assert altitude_error.max() < 0.01
    assert np.abs(record.acc_ned_mps2[:, 0, 2]).max() < 0.1
    # It really flew the profile: 20 m/s reached, back to rest at the end.
    speed = record.horizontal_speed_mps()[0]
    assert speed.max() == pytest.approx(V_MAX, abs=0.3)  # measured overshoot 0.24 m/s
    assert speed[-1] < 0.05  # 5 s after the stop; the velocity integrator's slow mode decays over ~2 s


def test_tracks_a_circle_of_slot_profiles() -> None:
    record, truth = fly_reference(*circle_reference(), every=STEPS_PER_SETPOINT)
    error = horizontal_error_m(record, truth)
    assert np.percentile(error, 95) < 0.22
    assert error.max() < 0.32
    assert np.abs(record.pos_ned_m[:, 0, 2] - ORIGIN_NED[2]).max() < 0.005


def test_the_reference_between_ten_hz_setpoints_follows_the_profile() -> None:
    """Between setpoints the reference moves on with their velocity and acceleration: at every physics
    step it stays within j tau^3 / 6 (0.83 mm) of the ruckig profile, and its velocity within j tau^2 / 2
    (2.5 cm/s), tau = 0.1 s, j = 5 m/s^3."""
    ref, duration = straight_reference()
    batch = MultirotorBatch(1)
    batch.reset(ORIGIN_NED[None])
    worst_pos, worst_vel = 0.0, 0.0
    for k in range(round(duration / SETPOINT_DT_S)):
        p, v, a = ref(k * SETPOINT_DT_S)
        batch.set_setpoints(np.ones(1, dtype=bool), (ORIGIN_NED + p)[None], v[None], a[None])
        for _ in range(STEPS_PER_SETPOINT):
            batch.advance(1)
            p, v, _ = ref(batch.time_s)
            worst_pos = max(worst_pos, np.linalg.norm(batch.reference_pos_ned_m[0] - ORIGIN_NED - p))
            worst_vel = max(worst_vel, np.linalg.norm(batch.reference_vel_ned_mps[0] - v))
    assert worst_pos <= J_MAX * SETPOINT_DT_S**3 / 6 * (1 + 1e-6)
    assert worst_vel <= J_MAX * SETPOINT_DT_S**2 / 2 * (1 + 1e-6)
    assert worst_pos > 1e-4  # the bound is nearly reached: the profile does change its acceleration


# ----- setpoints ----------------------------------------------------------------------------------------


def test_setpoint_moves_on_with_its_velocity_and_acceleration() -> None:
    batch = MultirotorBatch(3)
    start = np.tile(ORIGIN_NED, (3, 1))
    batch.reset(start)
    pos = start + np.array([[1.0, 2.0, 0.5], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    vel = np.array([[3.0, -1.0, 0.2], [0.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    acc = np.array([[0.5, 0.25, -0.1], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    batch.advance(5)
    batch.set_setpoints(np.array([True, True, False]), pos, vel, acc)
    batch.advance(37)
    tau = 37 * batch.physics_dt_s
    np.testing.assert_allclose(
        batch.reference_pos_ned_m[:2], (pos + vel * tau + 0.5 * acc * tau**2)[:2], rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(batch.reference_vel_ned_mps[:2], (vel + acc * tau)[:2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(batch.reference_acc_ned_mps2[:2], acc[:2], rtol=0, atol=0)
    # The unmasked vehicle kept its own reference: its start, at rest.
    np.testing.assert_allclose(batch.reference_pos_ned_m[2], start[2], atol=1e-12)
    pos_ref, vel_ref, acc_ref = batch.reference_ned()
    np.testing.assert_array_equal(pos_ref, batch.reference_pos_ned_m)
    np.testing.assert_array_equal(vel_ref, batch.reference_vel_ned_mps)
    np.testing.assert_array_equal(acc_ref, batch.reference_acc_ned_mps2)


def test_unmasked_rows_are_ignored_even_when_nan() -> None:
    batch = MultirotorBatch(2)
    batch.reset(np.tile(ORIGIN_NED, (2, 1)))
    pos = np.array([ORIGIN_NED + 1.0, [np.nan] * 3])
    batch.set_setpoints(np.array([True, False]), pos, np.zeros((2, 3)), np.zeros((2, 3)))
    np.testing.assert_allclose(batch.reference_pos_ned_m, [ORIGIN_NED + 1.0, ORIGIN_NED])


# ----- failsafe -----------------------------------------------------------------------------------------


def test_failsafe_brakes_to_a_hover_and_a_new_setpoint_resumes() -> None:
    batch = MultirotorBatch(2)
    start = np.tile(ORIGIN_NED, (2, 1))
    batch.reset(start)
    ramp_acc, ramp_s = np.array([0.0, 2.5, 0.0]), 4.0  # to 10 m/s east, then cruise

    def ref(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if t < ramp_s:
            return 0.5 * ramp_acc * t**2, ramp_acc * t, ramp_acc
        return (
            0.5 * ramp_acc * ramp_s**2 + ramp_acc * ramp_s * (t - ramp_s),
            ramp_acc * ramp_s,
            0.0 * ramp_acc,
        )

    def send(mask):
        p, v, a = ref(batch.time_s)
        batch.set_setpoints(mask, start + p, np.tile(v, (2, 1)), np.tile(a, (2, 1)))

    both, only_first = np.ones(2, dtype=bool), np.array([True, False])
    for _ in range(60):
        send(both)
        batch.advance(STEPS_PER_SETPOINT)
    send(both)
    last_setpoint_step = batch.step_index
    # From now on vehicle 1 hears nothing; vehicle 0 keeps receiving at 10 Hz.
    timeout_steps = round(batch.params.guided.setpoint_timeout_s / batch.physics_dt_s)
    for _ in range(timeout_steps // STEPS_PER_SETPOINT):
        batch.advance(STEPS_PER_SETPOINT)
        send(only_first)
    assert batch.step_index == last_setpoint_step + timeout_steps
    assert not batch.failsafe_active.any()  # 3.00 s is not longer than 3 s
    batch.advance(1)
    assert batch.failsafe_active.tolist() == [False, True]
    assert batch.reference_phase[1] == ReferencePhase.BRAKING
    # The braking starts from the vehicle's own state at the timeout.
    trigger_pos, trigger_vel = batch.pos_ned_m[1], batch.vel_ned_mps[1]
    np.testing.assert_array_equal(batch.reference_pos_ned_m[1], trigger_pos)
    assert np.linalg.norm(trigger_vel) == pytest.approx(10.0, abs=0.05)

    decel = batch.params.guided.brake_accel_mps2
    stop_point = trigger_pos + 0.5 * trigger_vel * np.linalg.norm(trigger_vel) / decel
    record = FlightRecord(2, 800)
    for _ in range(80):  # 8 s: 2 s of braking and time to settle
        batch.advance(STEPS_PER_SETPOINT, record)
        send(only_first)
    assert batch.reference_phase[1] == ReferencePhase.HOLDING
    braking_acc = np.linalg.norm(record.acc_ned_mps2[:, 1, :2], axis=1)
    assert braking_acc.max() < 1.15 * decel  # within its limit, the attitude lag's overshoot included
    np.testing.assert_allclose(batch.reference_pos_ned_m[1], stop_point, atol=1e-3)
    assert np.linalg.norm(batch.pos_ned_m[1] - stop_point) < 0.05
    assert np.linalg.norm(batch.vel_ned_mps[1]) < 0.03  # measured 0.013 m/s, 6 s after the stop
    held = batch.pos_ned_m[1]
    for _ in range(50):  # it stays there, however long
        batch.advance(STEPS_PER_SETPOINT)
        send(only_first)
    assert batch.failsafe_active[1]
    assert np.linalg.norm(batch.pos_ned_m[1] - held) < 0.01
    assert not batch.failsafe_active[0]
    assert np.linalg.norm(batch.pos_ned_m[0] - batch.reference_pos_ned_m[0]) < 0.05

    # A new setpoint: vehicle 1 flies again, north to 5 m/s from where it holds (2 s at 2.5 m/s^2).
    resume_pos, resume_time = batch.pos_ned_m[1], batch.time_s
    north = np.array([2.5, 0.0, 0.0])

    def resume(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if t < 2.0:
            return resume_pos + 0.5 * north * t**2, north * t, north
        return resume_pos + north * 2.0 + 2.0 * north * (t - 2.0), 2.0 * north, 0.0 * north

    for k in range(80):
        p0, v0, a0 = ref(batch.time_s)
        p1, v1, a1 = resume(batch.time_s - resume_time)
        batch.set_setpoints(both, np.vstack([start[0] + p0, p1]), np.vstack([v0, v1]), np.vstack([a0, a1]))
        if k == 0:
            assert not batch.failsafe_active.any()
        batch.advance(STEPS_PER_SETPOINT)
    np.testing.assert_allclose(batch.vel_ned_mps[1], [5.0, 0.0, 0.0], atol=0.05)
    assert np.linalg.norm(batch.pos_ned_m[1] - batch.reference_pos_ned_m[1]) < 0.1


def test_failsafe_without_motion_holds_in_place() -> None:
    batch = MultirotorBatch(1)
    batch.reset(ORIGIN_NED[None])
    batch.advance(301)
    assert batch.failsafe_active[0]
    batch.advance(300)
    assert batch.reference_phase[0] == ReferencePhase.HOLDING
    np.testing.assert_allclose(batch.pos_ned_m[0], ORIGIN_NED, atol=1e-9)


# ----- wind ---------------------------------------------------------------------------------------------


def test_wind_is_calm_by_default() -> None:
    assert WindParams().model is WindModel.CALM
    batch = MultirotorBatch(2)
    batch.reset(np.tile(ORIGIN_NED, (2, 1)), vel_ned_mps=np.array([[3.0, 0.0, 0.0], [0.0, -2.0, 0.0]]))
    record = FlightRecord(2, 21)
    batch.record_state(record)
    batch.advance(20, record)
    assert not np.any(record.wind_ned_mps)
    np.testing.assert_array_equal(record.horizontal_airspeed_mps(), record.horizontal_speed_mps())


def _windy() -> WindParams:
    return WindParams(model=WindModel.MEAN_AND_GUSTS, mean_north_mps=5.0, mean_east_mps=-2.0)


def test_wind_is_seeded_and_reproducible() -> None:
    def fly(seed, chunks):
        batch = MultirotorBatch(3, wind=_windy(), seed=seed)
        batch.reset(np.tile(ORIGIN_NED, (3, 1)))
        record = FlightRecord(3, 201)
        batch.record_state(record)
        for chunk in chunks:
            batch.advance(chunk, record)
        return record.pos_ned_m.copy(), record.wind_ned_mps.copy()

    pos_a, wind_a = fly(7, [100, 100])
    pos_b, wind_b = fly(7, [10] * 20)
    pos_c, wind_c = fly(8, [200])
    np.testing.assert_array_equal(pos_a, pos_b)
    np.testing.assert_array_equal(wind_a, wind_b)
    assert not np.array_equal(wind_a, wind_c)
    assert np.abs(pos_a - pos_c).max() > 1e-6
    # The gusts differ from vehicle to vehicle.
    assert not np.allclose(wind_a[:, 0], wind_a[:, 1])


def test_gusts_have_their_stated_statistics() -> None:
    """Long-run std per axis and the autocorrelation at one correlation time (exp(-1))."""
    params = WindParams(
        model=WindModel.MEAN_AND_GUSTS,
        mean_north_mps=3.0,
        gust_sigma_horizontal_mps=1.5,
        gust_sigma_vertical_mps=0.6,
        gust_length_horizontal_m=20.0,
        gust_length_vertical_m=10.0,
        gust_advection_speed_mps=10.0,
    )  # tau = 2 s horizontally, 1 s vertically
    dt = 0.01
    field = WindField(200, params, dt, np.random.default_rng(11))
    wind = field.sample(3000)  # 30 s, 200 independent vehicles
    gust = wind - params.mean_ned_mps
    np.testing.assert_allclose(gust.std(axis=(0, 1)), [1.5, 1.5, 0.6], rtol=0.06)
    np.testing.assert_allclose(gust.mean(axis=(0, 1)), 0.0, atol=0.15)
    for axis, tau_s in ((0, 2.0), (1, 2.0), (2, 1.0)):
        lag = round(tau_s / dt)
        x = gust[:, :, axis]
        correlation = (x[:-lag] * x[lag:]).mean() / (x * x).mean()
        assert correlation == pytest.approx(math.exp(-1.0), abs=0.06)


def test_dryden_defaults_at_the_papers_altitude() -> None:
    """MIL-HDBK-1797 low altitude at h = 200 m = 656.2 ft, W20 = 15 kt: L_u = h / (0.177 + 0.000823 h)^1.2
    in feet, L_w = h, sigma_w = 0.1 W20, sigma_u = sigma_w / (0.177 + 0.000823 h)^0.4."""
    h_ft = 200.0 / 0.3048
    w20 = 15.0 * 1852.0 / 3600.0
    model = DrydenLowAltitude.at(200.0, w20)
    assert model.sigma_vertical_mps == pytest.approx(0.1 * w20)
    assert model.sigma_horizontal_mps == pytest.approx(0.1 * w20 / (0.177 + 0.000823 * h_ft) ** 0.4)
    assert model.length_horizontal_m == pytest.approx(h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 * 0.3048)
    assert model.length_vertical_m == pytest.approx(200.0)
    assert WindParams().gust_sigma_horizontal_mps == pytest.approx(model.sigma_horizontal_mps)
    with pytest.raises(ValueError, match="altitude_m"):
        DrydenLowAltitude.at(500.0, w20)


def test_holds_position_in_a_steady_wind() -> None:
    wind = WindParams(
        model=WindModel.MEAN_AND_GUSTS,
        mean_north_mps=6.0,
        gust_sigma_horizontal_mps=0.0,
        gust_sigma_vertical_mps=0.0,
    )
    batch = MultirotorBatch(1, wind=wind)
    batch.reset(ORIGIN_NED[None])
    for _ in range(300):
        batch.set_setpoints(np.ones(1, dtype=bool), ORIGIN_NED[None], np.zeros((1, 3)), np.zeros((1, 3)))
        batch.advance(STEPS_PER_SETPOINT)
    assert np.linalg.norm(batch.pos_ned_m[0] - ORIGIN_NED) < 0.01
    # The thrust's horizontal part balances the drag of 6 m/s of air.
    k = batch.rotorcraft.drag_coefficient_per_m
    thrust_acc = _thrust_acceleration(batch.attitude_rad, batch.thrust_n, batch.rotorcraft.mass_kg)
    # The air moves north at 6 m/s past the vehicle, so the thrust leans south, into the wind.
    np.testing.assert_allclose(thrust_acc[0, :2], [-k * 36.0, 0.0], atol=1e-4)


# ----- records and energy -------------------------------------------------------------------------------


def test_record_integrates_the_propulsion_energy() -> None:
    """Over 1 s of hover the energy is P(0) x 1 s; over 1 s of steady cruise at 10 m/s, P(10) x 1 s."""
    batch = MultirotorBatch(2)
    start = np.tile(ORIGIN_NED, (2, 1))
    vel = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    batch.reset(start, vel)
    record = FlightRecord(2, 101)

    def send():
        batch.set_setpoints(np.ones(2, dtype=bool), start + vel * batch.time_s, vel, np.zeros((2, 3)))

    for _ in range(100):  # 10 s to settle into the cruise (it starts level, so drag first slows it)
        send()
        batch.advance(STEPS_PER_SETPOINT)
    batch.record_state(record)
    for _ in range(10):
        send()
        batch.advance(STEPS_PER_SETPOINT, record)
    assert record.num_samples == 101
    np.testing.assert_allclose(np.diff(record.times_s), batch.physics_dt_s)
    energy = propulsion_energy_j(record.times_s, record.horizontal_speed_mps())
    np.testing.assert_allclose(energy, propulsion_power_w(np.array([0.0, 10.0])) * 1.0, rtol=1e-6)
    np.testing.assert_allclose(record.thrust_n[:, 0], 20.0, rtol=1e-9)
    # Velocity advances by the recorded acceleration (exact for the step's constant acceleration).
    dv = np.diff(record.vel_ned_mps, axis=0)
    np.testing.assert_allclose(dv, record.acc_ned_mps2[:-1] * batch.physics_dt_s, atol=1e-12)
    record.clear()
    assert record.num_samples == 0


def test_record_capacity_and_size_are_checked() -> None:
    batch = MultirotorBatch(2)
    record = FlightRecord(2, 5)
    with pytest.raises(ValueError, match="do not fit"):
        batch.advance(6, record)
    assert batch.step_index == 0  # refused before flying
    with pytest.raises(ValueError, match="FlightRecord for 2 vehicles"):
        batch.advance(1, FlightRecord(3, 5))
    with pytest.raises(ValueError, match="capacity_steps"):
        FlightRecord(2, 0)


# ----- bad inputs ---------------------------------------------------------------------------------------


def test_bad_setpoints_and_states_raise() -> None:
    batch = MultirotorBatch(2)
    ok = np.zeros((2, 3))
    both = np.ones(2, dtype=bool)
    nan_pos = np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"pos_ned_m holds NaN or infinite values in rows \[1\]"):
        batch.set_setpoints(both, nan_pos, ok, ok)
    with pytest.raises(ValueError, match="acc_ned_mps2"):
        batch.set_setpoints(both, ok, ok, np.full((2, 3), np.inf))
    with pytest.raises(ValueError, match=r"vel_ned_mps must have shape \(2, 3\)"):
        batch.set_setpoints(both, ok, np.zeros((3, 3)), ok)
    with pytest.raises(ValueError, match="mask must be a bool array"):
        batch.set_setpoints(np.ones(2), ok, ok, ok)
    with pytest.raises(ValueError, match="mask must be a bool array"):
        batch.set_setpoints(np.ones(3, dtype=bool), ok, ok, ok)
    with pytest.raises(ValueError, match="pos_ned_m"):
        batch.reset(nan_pos)
    with pytest.raises(ValueError, match="pos_ned_m must have shape"):
        batch.reset(np.zeros(3))
    for steps in (-1, 1.5, True):
        with pytest.raises(ValueError, match="num_steps"):
            batch.advance(steps)
    for n in (0, -3, 2.0):
        with pytest.raises(ValueError, match="num_vehicles"):
            MultirotorBatch(n)


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: MultirotorParams(physics_rate_hz=0.0), "physics_rate_hz"),
        (lambda: MultirotorParams(physics_rate_hz=-100.0), "physics_rate_hz"),
        (lambda: MultirotorParams(physics_rate_hz=float("nan")), "physics_rate_hz"),
        (lambda: MultirotorParams(airframe=GuidedModeParams()), "airframe"),
        (lambda: AirframeParams(attitude_time_constant_s=0.0), "attitude_time_constant_s"),
        (lambda: AirframeParams(motor_time_constant_s=-0.01), "motor_time_constant_s"),
        (lambda: RotorcraftPowerParams(mass_kg=0.0), "mass_kg"),
        (lambda: AirframeParams(thrust_to_weight=1.0), "thrust_to_weight"),
        (lambda: AirframeParams(min_thrust_fraction=0.5), "min_thrust_fraction"),
        (lambda: RotorcraftPowerParams(fuselage_drag_ratio=-1.0), "fuselage_drag_ratio"),
        (lambda: MultirotorBatch(1, rotorcraft=AirframeParams()), "rotorcraft"),
        (lambda: PositionControllerParams(tilt_max_rad=math.pi / 2), "tilt_max_rad"),
        (lambda: PositionControllerParams(vel_p_xy=0.0), "vel_p_xy"),
        (lambda: PositionControllerParams(vel_i_xy=-1.0), "vel_i_xy"),
        (lambda: PositionControllerParams(drag_feedforward=1), "drag_feedforward"),
        (lambda: GuidedModeParams(setpoint_timeout_s=0.0), "setpoint_timeout_s"),
        (lambda: GuidedModeParams(brake_accel_mps2=-5.0), "brake_accel_mps2"),
        (lambda: WindParams(model="calm"), "model"),
        (lambda: WindParams(gust_sigma_vertical_mps=-0.1), "gust_sigma_vertical_mps"),
        (lambda: WindParams(gust_advection_speed_mps=0.0), "gust_advection_speed_mps"),
        (lambda: WindParams(mean_east_mps=float("inf")), "mean_east_mps"),
    ],
)
def test_bad_parameters_raise_naming_the_field(factory, field) -> None:
    with pytest.raises(ValueError, match=field):
        factory()


def test_physics_rate_is_a_parameter() -> None:
    """At 400 Hz the physics step is 2.5 ms and the straight profile is tracked as well as at 100 Hz."""
    params = MultirotorParams(physics_rate_hz=400.0)
    assert MultirotorBatch(1, params).physics_dt_s == pytest.approx(0.0025)
    ref, duration = straight_reference()
    record, truth = fly_reference(ref, duration, params, every=40)
    assert horizontal_error_m(record, truth).max() < 0.39


# ----- the controller on its own ----------------------------------------------------------------------


def _controller_on(
    state_rows: dict[int, np.ndarray], n: int, params: PositionControllerParams = DEFAULT_PARAMS.controller
) -> tuple[PositionController, np.ndarray]:
    """A PositionController over a fused state (R, n) filled from {first row: (k, n) block}."""
    state = np.zeros((StateRows.COUNT, n))
    state[StateRows.ONE] = 1.0
    state[StateRows.THRUST] = G0
    for row, block in state_rows.items():
        state[row : row + len(block)] = block
    airframe = AirframeParams()
    controller = PositionController(state, params, airframe, 0.01, drag_row=StateRows.DRAG)
    return controller, state


def test_controller_linear_part_is_the_cascade() -> None:
    """With no limit binding, the matrix product gives what the cascade's formulas give, axis by axis."""
    rng = np.random.default_rng(5)
    n = 6
    r = StateRows
    # Small errors, so that no limit binds (the vertical correction's is 1.5 m/s).
    blocks = {
        r.POS: rng.uniform(-0.2, 0.2, (3, n)),
        r.REF_POS: rng.uniform(-0.2, 0.2, (3, n)),
        r.VEL: rng.uniform(-0.3, 0.3, (3, n)),
        r.REF_VEL: rng.uniform(-0.3, 0.3, (3, n)),
        r.ACC: rng.uniform(-0.5, 0.5, (3, n)),
        r.REF_ACC: rng.uniform(-0.5, 0.5, (3, n)),
        r.INTEGRATOR: rng.uniform(-0.5, 0.5, (3, n)),
        r.DRAG: rng.uniform(-0.2, 0.2, (3, n)),
    }
    p = PositionControllerParams()
    controller, state = _controller_on(blocks, n, p)
    integrator_before = state[r.INTEGRATOR : r.INTEGRATOR + 3].copy()
    controller.update()
    kp = np.array([p.pos_p_xy, p.pos_p_xy, p.pos_p_z])[:, None]
    kv = np.array([p.vel_p_xy, p.vel_p_xy, p.vel_p_z])[:, None]
    ki = np.array([p.vel_i_xy, p.vel_i_xy, p.vel_i_z])[:, None]
    kd = np.array([p.vel_d_xy, p.vel_d_xy, p.vel_d_z])[:, None]
    e_p = blocks[r.REF_POS] - blocks[r.POS]
    e_v = blocks[r.REF_VEL] - blocks[r.VEL]
    e_a = blocks[r.REF_ACC] - blocks[r.ACC]
    error = kp * e_p + e_v
    acc = blocks[r.REF_ACC] + kv * error + integrator_before + kd * (kp * e_v + e_a) + blocks[r.DRAG]
    np.testing.assert_allclose(controller.acc_cmd, acc, atol=1e-12)
    np.testing.assert_allclose(state[r.INTEGRATOR : r.INTEGRATOR + 3], integrator_before + ki * error * 0.01)
    up = G0 - acc[2]
    np.testing.assert_allclose(controller.command[0:2], acc[0:2] / up, atol=1e-12)
    np.testing.assert_allclose(controller.command[3], up, atol=1e-12)  # level: sec(tilt) = 1
    assert not controller.tilt_limited.any()


def test_controller_exact_path_agrees_with_the_fast_path() -> None:
    """When nothing binds, the limiting step (_limit) changes nothing: same command, same integrator."""
    rng = np.random.default_rng(9)
    n = 8
    r = StateRows
    blocks = {r.REF_POS: rng.uniform(-0.5, 0.5, (3, n)), r.REF_VEL: rng.uniform(-1, 1, (3, n))}
    fast, fast_state = _controller_on(blocks, n)
    exact, exact_state = _controller_on(blocks, n)
    fast.update()
    np.dot(exact._gain, exact_state, out=exact._out)
    exact._limit()
    np.testing.assert_allclose(exact.command, fast.command, atol=1e-12)
    np.testing.assert_allclose(exact_state, fast_state, atol=1e-15)


def test_controller_limits_the_correction_and_the_integrator() -> None:
    """A 100 m horizontal error asks for 100 m/s of correction and gets 5 m/s, in its direction; a climb
    error gets 2.5 m/s, a descent 1.5 m/s; an integrator step past IMAX is cut back to IMAX (norm)."""
    p = PositionControllerParams()
    r = StateRows
    # Columns are vehicles; rows north, east, down.
    ref_pos = np.array([[-60.0, 0.0, 0.0, 0.0], [-80.0, -100.0, 0.0, 0.0], [0.0, 0.0, -30.0, 40.0]])
    integrator = np.array([[6.0, 7.0, 0.0, 0.0], [9.0, 9.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    controller, state = _controller_on({r.REF_POS: ref_pos, r.INTEGRATOR: integrator}, 4)
    controller.update()
    assert not controller.tilt_limited.any()
    correction = controller._out[0:3]
    np.testing.assert_allclose(np.hypot(correction[0], correction[1]), [5.0, 5.0, 0.0, 0.0])
    np.testing.assert_allclose(correction[0:2, 0] / 5.0, [-0.6, -0.8])
    np.testing.assert_allclose(correction[2], [0.0, 0.0, -p.pos_correction_max_up_mps, p.pos_correction_max_down_mps])
    new_integrator = state[r.INTEGRATOR : r.INTEGRATOR + 3]
    # Integrator step: I + Ki dt (c + e_v) with e_v = 0, then the norm cut to 10 m/s^2.
    step = p.vel_i_xy * 0.01 * correction[0:2, 0:2]
    expected = integrator[0:2, 0:2] + step
    expected *= p.vel_imax_xy_mps2 / np.hypot(expected[0], expected[1])
    np.testing.assert_allclose(new_integrator[0:2, 0:2], expected, rtol=1e-12)


def test_a_far_setpoint_is_approached_at_the_correction_speeds() -> None:
    """A hold setpoint 150 m north and 30 m up: the vehicle goes there no faster than the correction
    limits (5 m/s horizontally, 2.5 m/s climbing) allow, give or take the loop's overshoot."""
    batch = MultirotorBatch(1)
    batch.reset(ORIGIN_NED[None])
    target = ORIGIN_NED + np.array([150.0, 0.0, -30.0])
    record = FlightRecord(1, 6000)
    for _ in range(600):
        batch.set_setpoints(np.ones(1, dtype=bool), target[None], np.zeros((1, 3)), np.zeros((1, 3)))
        batch.advance(STEPS_PER_SETPOINT, record)
    vel = record.vel_ned_mps[:, 0]
    assert np.hypot(vel[:, 0], vel[:, 1]).max() < 5.0 * 1.05
    assert -vel[:, 2].min() < 2.5 * 1.05
    assert np.hypot(vel[:, 0], vel[:, 1]).max() > 5.0 * 0.95  # the limit is what binds
    assert np.linalg.norm(batch.pos_ned_m[0] - target) < 0.05
