"""The fleet in both modes: the paper's kinematics by hand, and the whole RUCKIG chain end to end."""

import numpy as np
import pytest

from uavflight.energy import propulsion_power_w
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.fleet.fleet import Fleet
from uavflight.guidance.limits import REFERENCE_CHECKS, KinematicLimits, Quantity, validate_trajectory

LIMITS = KinematicLimits()


def ideal_fleet(b=1, m=2):
    return Fleet(b, m, limits=LIMITS, config=FleetConfig(mode=FlightMode.IDEAL))


def ruckig_fleet(b=1, m=2, **config):
    return Fleet(b, m, limits=LIMITS, config=FleetConfig(mode=FlightMode.RUCKIG, **config))


def test_ideal_kinematics_by_hand():
    fleet = ideal_fleet()
    fleet.reset(np.array([[[100.0, 100.0], [500.0, 500.0]]]))
    a = np.array([[[3.0, 4.0], [0.0, 0.0]]])  # |a| = 5 = a_max
    first = fleet.step(a)
    # q1 = q0 + v0 + a/2, v1 = a; E = P(|v0|) * 1 s = P(0) = P1 + P2.
    assert np.allclose(first.pos_xyz_m[0, 0], [101.5, 102.0, 200.0])
    assert np.allclose(first.vel_xyz_mps[0, 0], [3.0, 4.0, 0.0])
    assert np.allclose(first.energy_fly_j, 59.03 + 79.07)
    for _ in range(4):
        flight = fleet.step(a)
    # After 5 slots: v = 5 * a = 25 m/s along (0.6, 0.8), clipped to 20; the 5th slot started at |v| = 20.
    assert np.allclose(flight.vel_xyz_mps[0, 0, :2], [12.0, 16.0])
    assert np.allclose(flight.energy_fly_j[0, 0], propulsion_power_w(20.0))
    assert np.allclose(flight.pos_xyz_m[0, 1], [500.0, 500.0, 200.0])
    assert np.array_equal(fleet.known_xy_m(), fleet.true_xy_m())


@pytest.mark.parametrize("mode", [FlightMode.IDEAL, FlightMode.RUCKIG])
def test_bad_commands_are_refused(mode):
    fleet = Fleet(1, 2, limits=LIMITS, config=FleetConfig(mode=mode))
    fleet.reset(np.array([[[100.0, 100.0], [500.0, 500.0]]]))
    with pytest.raises(ValueError, match=r"\[0, 1\] has norm"):
        fleet.step(np.array([[[0.0, 0.0], [4.0, 4.0]]]))
    with pytest.raises(ValueError, match="NaN"):
        fleet.step(np.array([[[np.nan, 0.0], [0.0, 0.0]]]))
    with pytest.raises(ValueError, match="shape"):
        fleet.step(np.zeros((1, 3, 2)))
    with pytest.raises(ValueError, match="uav_xy_m"):
        fleet.reset(np.zeros((2, 2, 2)))
    fleet.close()


def test_ruckig_hover_costs_the_hover_power():
    fleet = ruckig_fleet()
    start = np.array([[[300.0, 300.0], [700.0, 700.0]]])
    fleet.reset(start, seed=0)
    for _ in range(3):
        flight = fleet.step(np.zeros((1, 2, 2)))
    assert np.allclose(flight.pos_xyz_m[..., :2], start, atol=0.05)
    assert np.allclose(flight.pos_xyz_m[..., 2], LIMITS.altitude_m, atol=0.05)
    assert np.allclose(flight.energy_fly_j, propulsion_power_w(0.0), rtol=1e-3)
    counts = fleet.link_counts()
    assert np.all(counts["setpoints_accepted"] == 30)  # 10 Hz for 3 s, every one accepted
    assert np.all(counts["fixes"] == 13)  # LOCAL_POSITION_NED at 4 Hz for 3 s, and the one at t = 0
    assert np.all(counts["uplink_bad_frames"] == 0) and np.all(counts["downlink_bad_frames"] == 0)
    fleet.close()


def test_ruckig_tracks_its_reference_and_pays_for_what_it_flew():
    fleet = ruckig_fleet()
    fleet.reset(np.array([[[100.0, 100.0], [900.0, 900.0]]]), seed=3)
    a = np.array([[[5.0, 0.0], [0.0, -5.0]]])
    energies, refs, flights = [], [], []
    for _ in range(6):
        flight = fleet.step(a)
        flights.append(flight)
        refs.append(flight.reference)
        energies.append(flight.energy_fly_j)
    assert max(f.tracking_error_max_m.max() for f in flights) < LIMITS.tracking_tolerance_m
    # The reference reaches v_max and holds it there.
    speed = np.linalg.norm(refs[-1].end_vel_xy_mps, axis=-1)
    assert np.allclose(speed, LIMITS.speed_max_mps, atol=1e-6)
    # Flown energy = P integrated over the flown speed: over the run, close to P over the reference's
    # speed (the autopilot overshoots v_max by a few tenths of a m/s for a moment as it levels off).
    ref_energy = 0.0
    for flight, ref in zip(flights, refs, strict=True):
        t = flight.times_s - flight.slot_start_s
        _, ref_vel, _ = ref.sample(t)
        ref_energy += np.trapezoid(propulsion_power_w(np.linalg.norm(ref_vel, axis=-1)), t, axis=1)
    assert np.allclose(sum(energies).reshape(-1), ref_energy, rtol=0.005)
    last = flights[-1]
    # The filter's estimate is within a few fix sigmas of the truth.
    error = np.linalg.norm(last.pos_est_xyz_m[..., :2] - last.pos_xyz_m[..., :2], axis=-1)
    assert np.all(error < 3 * 2.0 * np.sqrt(2))
    fleet.close()


def test_ruckig_reference_and_flight_pass_the_validator():
    fleet = ruckig_fleet(b=2, m=2)
    rng = np.random.default_rng(5)
    fleet.reset(np.array([[[200.0, 200.0], [800.0, 800.0]], [[300.0, 700.0], [700.0, 300.0]]]), seed=1)
    ref_t, ref_p, ref_v, ref_a, flown_t, flown_p, ref_at_flown = [], [], [], [], [], [], []
    for n in range(8):
        heading = rng.uniform(0, 2 * np.pi, (2, 2))
        a = 5.0 * np.stack((np.cos(heading), np.sin(heading)), -1) * (n % 2 * 2 - 1)
        flight = fleet.step(a)
        dense = np.linspace(0.0, 1.0, 201)[:-1]
        p, v, acc = flight.reference.sample(dense)
        ref_t.append(flight.slot_start_s + dense)
        ref_p.append(p)
        ref_v.append(v)
        ref_a.append(acc)
        flown_t.append(flight.times_s[1:])
        flown_p.append(flight.flown_pos_xyz_m.reshape(4, -1, 3)[:, 1:])
        ref_at_flown.append(flight.reference.sample(flight.times_s[1:] - flight.slot_start_s)[0])
    t = np.concatenate(ref_t)
    p = np.concatenate(ref_p, axis=1).transpose(1, 0, 2)
    v = np.concatenate(ref_v, axis=1).transpose(1, 0, 2)
    acc = np.concatenate(ref_a, axis=1).transpose(1, 0, 2)
    report = validate_trajectory(t, p, LIMITS, vel_xyz_mps=v, accel_xyz_mps2=acc, checks=REFERENCE_CHECKS)
    assert report.ok, report.summary()
    flown = np.concatenate(flown_p, axis=1).transpose(1, 0, 2)
    ref_xy = np.concatenate(ref_at_flown, axis=1).transpose(1, 0, 2)
    report = validate_trajectory(
        np.concatenate(flown_t),
        flown,
        LIMITS,
        checks=frozenset({Quantity.TRACKING, Quantity.ALTITUDE}),
        reference_xyz_m=ref_xy,
    )
    assert report.ok, report.summary()
    fleet.close()


def test_same_seed_same_flight_and_two_workers_fly_the_same_physics():
    start = np.array([[[200.0, 200.0], [800.0, 800.0]], [[300.0, 700.0], [700.0, 300.0]]])
    a = np.array([[[3.0, 4.0], [-5.0, 0.0]], [[0.0, 5.0], [0.0, 0.0]]])
    runs = []
    for workers in (1, 1, 2):
        fleet = ruckig_fleet(b=2, m=2, workers=workers)
        fleet.reset(start, seed=7)
        flights = [fleet.step(a) for _ in range(2)]
        runs.append(flights[-1])
        fleet.close()
    one, again, two = runs
    assert np.array_equal(one.pos_est_xyz_m, again.pos_est_xyz_m)
    # Without wind the flight itself draws nothing random: split over processes it is the same.
    assert np.allclose(one.pos_xyz_m, two.pos_xyz_m, atol=1e-9)
    assert np.allclose(one.energy_fly_j, two.energy_fly_j)
    assert two.reference.pos_xy_m.shape == (4, 10, 2)
