"""The geofence keeps the UAVs in the service region, in both flight modes, and reports what they tried."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.fleet.fleet import Fleet
from uavflight.guidance.fence import FenceMode, FenceParams, fence_command, fence_ideal, intended_position
from uavflight.guidance.limits import KinematicLimits

LIMITS = KinematicLimits()


def test_ideal_fence_by_hand():
    pos, vel, fenced = fence_ideal(
        np.array([[1012.5, 500.0], [500.0, -3.0], [10.0, 10.0]]),
        np.array([[20.0, 1.0], [0.0, -5.0], [-5.0, 0.0]]),
        1000.0,
    )
    assert pos.tolist() == [[1000.0, 500.0], [500.0, 0.0], [10.0, 10.0]]
    assert vel.tolist() == [[0.0, 1.0], [0.0, 0.0], [-5.0, 0.0]]
    assert fenced.tolist() == [True, True, False]


def test_command_fence_holds_the_target_to_the_stopping_speed():
    params = FenceParams(brake_accel_frac=0.5, margin_m=10.0)  # the arithmetic below is for a 10 m margin
    zero = np.zeros((1, 2))
    # 50 m from the east wall: stop 10 m short at 2.5 m/s^2 -> at most sqrt(2 * 2.5 * 40) = 14.1 m/s east.
    cmd, fenced = fence_command(
        np.array([[950.0, 500.0]]), np.array([[12.0, 0.0]]), zero, np.array([[5.0, 0.0]]), 1.0, 1000.0, 5.0, 5.0, params
    )
    assert fenced[0]
    assert 12.0 + cmd[0, 0] == pytest.approx(np.sqrt(2 * 2.5 * 40.0))
    # Accelerating east at 5 m/s^2 it still covers 12 * 1 + 5 / 2 = 14.5 m before the jerk limit (5 m/s^3)
    # has brought the acceleration to zero: 25.5 m of room left.
    cmd, _ = fence_command(
        np.array([[950.0, 500.0]]),
        np.array([[12.0, 0.0]]),
        np.array([[5.0, 0.0]]),
        np.array([[5.0, 0.0]]),
        1.0,
        1000.0,
        5.0,
        5.0,
        params,
    )
    assert 12.0 + cmd[0, 0] == pytest.approx(np.sqrt(2 * 2.5 * 25.5))
    # Far from every wall nothing changes.
    cmd, fenced = fence_command(
        np.array([[500.0, 500.0]]), np.array([[12.0, 0.0]]), zero, np.array([[3.0, 4.0]]), 1.0, 1000.0, 5.0, 5.0, params
    )
    assert not fenced[0] and cmd.tolist() == [[3.0, 4.0]]
    # A command that would have to brake harder than a_max is scaled back to a_max.
    cmd, fenced = fence_command(
        np.array([[985.0, 500.0]]), np.array([[20.0, 0.0]]), zero, np.array([[5.0, 0.0]]), 1.0, 1000.0, 5.0, 5.0, params
    )
    assert fenced[0] and np.linalg.norm(cmd[0]) == pytest.approx(5.0)


def test_intended_position_is_the_papers_kinematics():
    assert intended_position(np.array([[1.0, 2.0]]), np.array([[3.0, 4.0]]), np.array([[2.0, 2.0]]), 2.0).tolist() == [
        [11.0, 14.0]
    ]


@pytest.mark.parametrize("mode", [FlightMode.IDEAL, FlightMode.RUCKIG])
def test_full_thrust_at_a_wall_stays_inside_and_is_reported(mode):
    fleet = Fleet(1, 1, limits=LIMITS, config=FleetConfig(mode=mode))
    fleet.reset(np.array([[[700.0, 500.0]]]), seed=0)
    east = np.array([[[5.0, 0.0]]])
    xs, fenced, intended = [], [], []
    for _ in range(30):
        flight = fleet.step(east)
        xs.append(flight.flown_pos_xyz_m[0, 0, :, 0].max())
        fenced.append(flight.fenced[0, 0])
        intended.append(flight.intended_xy_m[0, 0, 0])
    assert max(xs) <= LIMITS.region_size_m
    assert any(fenced) and not all(fenced)
    if mode is FlightMode.IDEAL:
        # Clipped at the wall, the UAV keeps asking to go on: the reward's P_o scores that.
        assert max(intended) > LIMITS.region_size_m
    else:
        # The fence brakes the reference early (from 20 m/s at a quarter of a_max: ~170 m out), so even
        # the command's own one-slot reach stays inside.
        assert max(intended) <= LIMITS.region_size_m
    fleet.close()


def test_without_the_fence_the_uav_leaves():
    config = FleetConfig(mode=FlightMode.IDEAL, fence=FenceParams(mode=FenceMode.NONE))
    fleet = Fleet(1, 1, limits=LIMITS, config=config)
    fleet.reset(np.array([[[900.0, 500.0]]]))
    for _ in range(10):
        flight = fleet.step(np.array([[[5.0, 0.0]]]))
    assert flight.pos_xyz_m[0, 0, 0] > 1000.0 and not flight.fenced.any()


@pytest.mark.slow  # 25 RUCKIG episodes of 25 slots
@settings(max_examples=25, deadline=None)
@given(
    start=st.tuples(st.floats(20.0, 980.0), st.floats(20.0, 980.0)),
    headings=st.lists(st.floats(0.0, 2 * np.pi), min_size=25, max_size=25),
)
def test_ruckig_reference_never_leaves_the_region(start, headings):
    fleet = Fleet(1, 1, limits=LIMITS, config=FleetConfig(mode=FlightMode.RUCKIG))
    fleet.reset(np.array([[start]]), seed=0)
    dense = np.linspace(0.0, 1.0, 51)
    for h in headings:
        flight = fleet.step(5.0 * np.array([[[np.cos(h), np.sin(h)]]]))
        p, _, _ = flight.reference.sample(dense)
        assert p.min() >= 0.0 and p.max() <= LIMITS.region_size_m, (p.min(), p.max())
        assert flight.flown_pos_xyz_m[..., :2].min() > -1.0
        assert flight.flown_pos_xyz_m[..., :2].max() < LIMITS.region_size_m + 1.0
    fleet.close()


def test_a_uav_held_against_each_wall_stays_six_fix_sigmas_inside():
    """The margin is sized for what the validator reads, fixes with the GNSS noise: the reference and the flown
    track of a UAV pressed against a wall at a_max for a minute keep 6 sigma of that noise inside the region."""
    from uavflight.vehicle.params import MultirotorParams

    sigma = MultirotorParams().gnss.horizontal_sigma_m
    x_max = LIMITS.region_size_m
    starts = np.array([[[500.0, 100.0], [500.0, 900.0], [100.0, 500.0], [900.0, 500.0]]])
    pushes = np.array([[[0.0, -5.0], [0.0, 5.0], [-5.0, 0.0], [5.0, 0.0]]])  # each UAV towards its wall
    wall_axis = np.array([1, 1, 0, 0])
    fleet = Fleet(1, 4, limits=LIMITS, config=FleetConfig(mode=FlightMode.RUCKIG))
    fleet.reset(starts, seed=0)
    dense = np.linspace(0.0, 1.0, 51)
    nearest_reference, nearest_flown = np.inf, np.inf
    for _ in range(60):
        flight = fleet.step(pushes)
        ref, _, _ = flight.reference.sample(dense)
        for uav, axis in enumerate(wall_axis):
            r = ref[..., uav, axis]
            f = flight.flown_pos_xyz_m[0, uav, :, axis]
            nearest_reference = min(nearest_reference, r.min(), x_max - r.max())
            nearest_flown = min(nearest_flown, f.min(), x_max - f.max())
    fleet.close()
    assert nearest_reference >= 6 * sigma + LIMITS.tracking_tolerance_m, nearest_reference
    assert nearest_flown >= 6 * sigma, nearest_flown
