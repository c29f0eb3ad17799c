"""Whole episodes in RUCKIG mode through the uavflight validator: the reference within the limits, the
flight within the tracking tolerance, and separation losses reported and paid for (with the separation guard
off; tests/test_separation.py flies the same course with it on)."""

import numpy as np
import pytest

from mec.core import EnvConfig, MecCore
from mec.params import ScenarioParams, SystemParams
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.guidance.limits import REFERENCE_CHECKS, Quantity, validate_trajectory
from uavflight.guidance.separation import SeparationMode, SeparationParams

PARAMS = SystemParams(scenario=ScenarioParams(num_ues=4, num_uavs=3, num_slots=25))
DENSE = np.linspace(0.0, 1.0, 101)[:-1]  # 100 Hz within each slot


def fly(uav_actions, seed=0, start_xy=None, separation=SeparationMode.PAIRS):
    """Run one episode with the given UAV action function; collect reference and flight samples."""
    fleet = FleetConfig(mode=FlightMode.RUCKIG, separation=SeparationParams(mode=separation))
    core = MecCore(EnvConfig(params=PARAMS, fleet=fleet))
    core.reset(seed)
    if start_xy is not None:
        core.fleet.reset(start_xy[None], seed=seed)
    rng = np.random.default_rng(seed)
    ref_t, ref_p, ref_v, ref_a = [], [], [], []
    fl_t, fl_p, fl_ref, collision_penalty = [], [], [], []
    for n in range(PARAMS.scenario.num_slots):
        core.act_ues(rng.uniform(size=(1, 4, 4)))
        result = core.act_uavs(uav_actions(n, rng))
        flight = core.last_flight
        p, v, a = flight.reference.sample(DENSE)
        ref_t.append(flight.slot_start_s + DENSE)
        ref_p.append(p)
        ref_v.append(v)
        ref_a.append(a)
        fl_t.append(flight.times_s[1:])
        fl_p.append(flight.flown_pos_xyz_m[0, :, 1:])
        fl_ref.append(flight.reference.sample(flight.times_s[1:] - flight.slot_start_s)[0])
        collision_penalty.append(result.info.uav_collision_penalty[0])
    core.close()

    def stack(parts):
        return np.concatenate(parts, axis=1).transpose(1, 0, 2)

    reference = (np.concatenate(ref_t), stack(ref_p), stack(ref_v), stack(ref_a))
    flown = (np.concatenate(fl_t), stack(fl_p), stack(fl_ref))
    return reference, flown, np.array(collision_penalty)


def random_uavs(n, rng):
    return rng.uniform(size=(1, 3, 7))


def bang_bang_uavs(n, rng):
    """Full acceleration, heading flipped every slot (and every UAV a different axis)."""
    a = np.ones((1, 3, 7))
    a[0, :, 1] = (np.arange(3) * 0.25 + 0.5 * (n % 2)) % 1.0
    return a


@pytest.mark.parametrize("policy", [random_uavs, bang_bang_uavs])
def test_reference_and_flight_are_valid(policy):
    (t, p, v, a), (ft, fp, fref), _ = fly(policy)
    report = validate_trajectory(t, p, PARAMS.flight, vel_xyz_mps=v, accel_xyz_mps2=a, checks=REFERENCE_CHECKS)
    assert report.ok, report.summary()
    # Positions alone, differentiated, tell the same story for speed and acceleration.
    report = validate_trajectory(t, p, PARAMS.flight, checks=frozenset({Quantity.SPEED, Quantity.ACCELERATION}))
    assert report.ok, report.summary()
    report = validate_trajectory(
        ft, fp, PARAMS.flight, checks=frozenset({Quantity.TRACKING, Quantity.ALTITUDE}), reference_xyz_m=fref
    )
    assert report.ok, report.summary()
    assert report.extremes[Quantity.TRACKING] < PARAMS.flight.tracking_tolerance_m


def head_on(n, rng):
    """UAVs 0 and 1 (200 m apart on the x axis) fly at each other for 3 slots; UAV 2 stays away."""
    a = np.zeros((1, 3, 7))
    a[..., 2:] = 1.0
    if n < 3:
        a[0, 0, :2] = (1.0, 0.0)  # east at a_max
        a[0, 1, :2] = (1.0, 0.5)  # west at a_max
    return a


HEAD_ON_START = np.array([[400.0, 500.0], [600.0, 500.0], [100.0, 100.0]])


def test_a_collision_course_is_reported_and_penalised():
    # Without the separation guard the pair passes through each other.
    _, (ft, fp, _), penalty = fly(head_on, start_xy=HEAD_ON_START, separation=SeparationMode.NONE)
    report = validate_trajectory(ft, fp, PARAMS.flight, checks=frozenset({Quantity.SEPARATION}))
    close = report.of(Quantity.SEPARATION)
    assert close, "the head-on pass was not reported"
    assert {(v.uav, v.other_uav) for v in close} == {(0, 1)}
    assert close[0].value < PARAMS.flight.separation_min_m
    # The reward paid for it: the collision factor of UAVs 0 and 1 exceeded 1 in some slot, UAV 2's never.
    assert penalty[:, 0].max() > 1.0 and penalty[:, 1].max() > 1.0
    assert np.all(penalty[:, 2] == 1.0)
