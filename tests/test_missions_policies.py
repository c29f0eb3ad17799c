"""The export policies: the centroid pilot by hand, its limits as properties, and its flight in the core."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mec.action_codec import ActionCodec
from mec.core import EnvConfig, MecCore
from mec.episode import run_episode
from mec.heuristic import served_centroids
from mec.params import ScenarioParams, SystemParams
from missions.policies import (
    CentroidHeuristicController,
    CentroidPilotParams,
    centroid_accel_mps2,
)
from rl.baselines import HeuristicController
from uavflight.fleet.config import FleetConfig, FlightMode

A_MAX, D_MIN = 5.0, 50.0
PILOT = CentroidPilotParams()


def accel(q, v, c, **kw):
    return centroid_accel_mps2(
        np.array([q], dtype=float),
        np.array([v], dtype=float),
        np.array([c], dtype=float),
        accel_max_mps2=A_MAX,
        separation_min_m=D_MIN,
        **kw,
    )[0]


def test_served_centroids_by_hand():
    ue = np.array([[[0.0, 0.0], [2.0, 0.0], [10.0, 10.0]]])
    centroid, counts = served_centroids(ue, np.array([[0, 0, 1]]), 3)
    assert counts.tolist() == [[2, 1, 0]]
    assert np.allclose(centroid[0, :2], [[1.0, 0.0], [10.0, 10.0]])
    assert np.all(np.isnan(centroid[0, 2]))
    with pytest.raises(ValueError, match="do not fit"):
        served_centroids(ue, np.array([[0, 0]]), 3)


def test_far_centroid_cruises_at_the_least_power_speed():
    # 1 km east, at rest: v_des = 9.7 m/s east, a = 9.7 / tau(2 s) = 4.85 m/s^2 east.
    a = accel([[100.0, 500.0]], [[0.0, 0.0]], [[1100.0, 500.0]])
    assert np.allclose(a, [[4.85, 0.0]])


def test_near_centroid_uses_the_linear_approach_and_brakes():
    # 10 m north: min(9.7, 0.2 * 10 = 2, sqrt(2 * 1 * 10) = 4.47) = 2 m/s; at rest a = 2 / 2 = 1 m/s^2.
    assert np.allclose(accel([[0.0, 0.0]], [[0.0, 0.0]], [[0.0, 10.0]]), [[0.0, 1.0]])
    # arriving at 9.7 m/s: a = (2 - 9.7) / 2 = -3.85 m/s^2 (braking)
    assert np.allclose(accel([[0.0, 0.0]], [[0.0, 9.7]], [[0.0, 10.0]]), [[0.0, -3.85]])
    # 40 m east: min(9.7, 0.2 * 40 = 8, sqrt(2 * 1 * 40) = 8.94) = 8 m/s, a = 8 / 2 = 4 m/s^2
    assert np.allclose(accel([[0.0, 0.0]], [[0.0, 0.0]], [[40.0, 0.0]]), [[4.0, 0.0]])


def test_a_uav_serving_nobody_brakes_and_holds():
    # no centroid: v_des = 0, a = -v / tau = -(3, 4) / 2
    assert np.allclose(accel([[0.0, 0.0]], [[3.0, 4.0]], [[np.nan, np.nan]]), [[-1.5, -2.0]])
    assert np.allclose(accel([[0.0, 0.0]], [[0.0, 0.0]], [[np.nan, np.nan]]), [[0.0, 0.0]])


def test_the_command_never_exceeds_a_max():
    # at v_max away from the target: (9.7 + 20) / 2 = 14.85 m/s^2 asked, 5 given, straight back
    a = accel([[0.0, 0.0]], [[-20.0, 0.0]], [[1000.0, 0.0]])
    assert np.allclose(a, [[5.0, 0.0]])


def test_uavs_inside_the_buffer_are_pushed_apart():
    # 60 m apart, each at its own target: strength (100 - 60) / (100 - 50) = 0.8 of 9.7 m/s, apart along x
    q = [[500.0, 500.0], [560.0, 500.0]]
    a = accel(q, [[0.0, 0.0], [0.0, 0.0]], q)
    assert np.allclose(a, [[-0.8 * 9.7 / 2.0, 0.0], [0.8 * 9.7 / 2.0, 0.0]])
    # beyond the buffer (2 d_min = 100 m) nothing pushes
    q = [[500.0, 500.0], [601.0, 500.0]]
    assert np.allclose(accel(q, [[0.0, 0.0], [0.0, 0.0]], q), 0.0)
    # coincident UAVs still separate, along x by index
    q = [[500.0, 500.0], [500.0, 500.0]]
    a = accel(q, [[0.0, 0.0], [0.0, 0.0]], q)
    assert a[0, 0] < 0 < a[1, 0] and np.allclose(a[:, 1], 0.0)


finite = st.floats(-2000.0, 2000.0, allow_nan=False)


@given(
    st.lists(st.tuples(finite, finite, st.floats(-20, 20), st.floats(-20, 20), finite, finite), min_size=1, max_size=5),
    st.booleans(),
)
def test_property_commands_are_finite_and_within_a_max(rows, idle):
    arr = np.array(rows, dtype=float)
    centroid = arr[:, 4:6].copy()
    if idle:
        centroid[0] = np.nan
    a = centroid_accel_mps2(
        arr[None, :, 0:2], arr[None, :, 2:4], centroid[None], accel_max_mps2=A_MAX, separation_min_m=D_MIN
    )
    assert np.all(np.isfinite(a))
    assert np.all(np.linalg.norm(a, axis=-1) <= A_MAX * (1 + 1e-12))


def test_pilot_params_are_validated():
    with pytest.raises(ValueError, match="cruise_speed_mps"):
        CentroidPilotParams(cruise_speed_mps=0.0)
    with pytest.raises(ValueError, match="separation_buffer_factor"):
        CentroidPilotParams(separation_buffer_factor=1.0)


def small_core(mode: FlightMode) -> MecCore:
    params = dataclasses.replace(SystemParams(), scenario=ScenarioParams(num_ues=6, num_uavs=2, num_slots=60))
    return MecCore(EnvConfig(params=params, fleet=FleetConfig(mode=mode)), num_worlds=2)


class CheckedPilot:
    """The centroid pilot, checked at every decision against the hover heuristic whose decisions it shares."""

    def __init__(self) -> None:
        self.pilot, self.reference = CentroidHeuristicController(), HeuristicController()

    def reset(self, view):
        self.pilot.reset(view)
        self.reference.reset(view)

    def ue_actions(self, observations, view):
        ue = self.pilot.ue_actions(observations, view)
        assert np.array_equal(ue, self.reference.ue_actions(observations, view))  # mec.heuristic's UE part
        return ue

    def uav_actions(self, observations, view):
        uav = self.pilot.uav_actions(observations, view)
        codec = ActionCodec.of(view.params)
        assert np.all((uav >= 0.0) & (uav <= 1.0))
        assert np.all(uav[..., codec.uav_cpu_share] == 1.0) and np.all(uav[..., codec.uav_split] == 1.0)
        return uav


def test_the_heuristic_flies_lloyd_to_the_centroids_in_ideal_mode():
    core = small_core(FlightMode.IDEAL)
    slots = []
    run_episode(core, CheckedPilot(), 3, on_slot=slots.append)
    assert len(slots) == 60
    result = slots[-1].result
    centroid, counts = served_centroids(core.ue_xy_m, result.info.ue_association, 2)
    serving = counts > 0
    dist = np.linalg.norm(centroid - core.fleet.true_xy_m(), axis=-1)
    assert np.all(dist[serving] < 1.0)  # settled on the centroid of its cell
    assert result.episode.collisions.sum() == 0 and result.episode.region_exits.sum() == 0
