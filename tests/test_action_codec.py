"""mec.action_codec: hand-worked actions, round trips both ways, and the core reading the encoded actions."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mec.action_codec import ActionCodec, UavDecisions, UeDecisions
from mec.core import EnvConfig, MecCore
from mec.params import ScenarioParams, SystemParams
from uavflight.fleet.config import FleetConfig, FlightMode

PARAMS = SystemParams(scenario=ScenarioParams(num_ues=3, num_uavs=2, num_slots=4))
CODEC = ActionCodec.of(PARAMS)  # epsilon 0.2, a_max 5 m/s^2
EPS, A_MAX = PARAMS.agent.rho_hat_margin, PARAMS.flight.accel_max_mps2


def test_the_fields_are_named_where_the_core_reads_them():
    assert (EPS, A_MAX) == (0.2, 5.0)
    assert CODEC.ue_scores == slice(0, 2) and CODEC.ue_rho == 2
    assert (CODEC.uav_accel_magnitude, CODEC.uav_heading, CODEC.uav_cpu_share) == (0, 1, 2)
    assert CODEC.uav_split == slice(3, 6)


def test_ue_actions_by_hand():
    decisions = UeDecisions(np.array([[1, 0, 1]]), np.array([[0.5, 0.0, 1.0]]))
    actions = CODEC.encode_ue(decisions)
    # x = (rho + 0.2) / 1.2: 0.7 / 1.2 for rho = 0.5, 1 for rho = 1; rho = 0 is the box's bottom.
    assert actions.tolist() == [[[0.0, 1.0, 0.7 / 1.2], [1.0, 0.0, 0.0], [0.0, 1.0, 1.0]]]
    back = CODEC.decode_ue(actions)
    assert back.association.tolist() == [[1, 0, 1]]
    assert back.rho == pytest.approx(np.array([[0.5, 0.0, 1.0]]), abs=1e-15)
    # Every x up to 0.2 / 1.2 = 1/6 is "compute locally"; the scores' argmax, ties to the lower index.
    local = CODEC.decode_ue(np.array([[[0.3, 0.3, 1 / 6], [0.1, 0.9, 0.1], [0.5, 0.2, 0.0]]]))
    assert local.association.tolist() == [[0, 1, 0]] and local.rho.tolist() == [[0.0, 0.0, 0.0]]


def test_uav_actions_by_hand():
    # 3 m/s^2 north-west at 3-4-5: ||a|| = 5 = a_max; heading atan2(4, -3) = 126.87 deg
    decisions = UavDecisions(
        np.array([[[-3.0, 4.0], [0.0, 0.0]]]), np.array([[0.5, 1.0]]), np.array([[[1.0, 0.0, 0.5], [1.0, 1.0, 1.0]]])
    )
    actions = CODEC.encode_uav(decisions)
    heading = np.degrees(np.arctan2(4.0, -3.0)) / 360.0
    assert actions[0, 0] == pytest.approx([1.0, heading, 0.5, 1.0, 0.0, 0.5])
    assert actions[0, 1].tolist() == [0.0, 0.0, 1.0, 1.0, 1.0, 1.0]  # the heading of no command is 0
    back = CODEC.decode_uav(actions)
    assert back.accel_xy_mps2 == pytest.approx(decisions.accel_xy_mps2, abs=1e-12)
    assert np.array_equal(back.cpu_share, decisions.cpu_share) and np.array_equal(back.cpu_split, decisions.cpu_split)


def test_bad_decisions_are_refused_by_name():
    ok_assoc, ok_rho = np.array([[0, 1, 1]]), np.array([[0.1, 0.2, 0.3]])
    with pytest.raises(ValueError, match="UAV indices"):
        CODEC.encode_ue(UeDecisions(np.array([[0, 2, 1]]), ok_rho))
    with pytest.raises(ValueError, match="association"):
        CODEC.encode_ue(UeDecisions(ok_assoc.astype(float), ok_rho))
    with pytest.raises(ValueError, match="rho"):
        CODEC.encode_ue(UeDecisions(ok_assoc, np.array([[0.1, 1.5, 0.3]])))
    with pytest.raises(ValueError, match="rho"):
        CODEC.encode_ue(UeDecisions(ok_assoc, np.array([[0.1, np.nan, 0.3]])))
    share, split = np.ones((1, 2)), np.ones((1, 2, 3))
    with pytest.raises(ValueError, match="a_max"):
        CODEC.encode_uav(UavDecisions(np.array([[[5.1, 0.0], [0.0, 0.0]]]), share, split))
    with pytest.raises(ValueError, match="accel_xy_mps2"):
        CODEC.encode_uav(UavDecisions(np.zeros((1, 3, 2)), share, split))
    with pytest.raises(ValueError, match="cpu_share"):
        CODEC.encode_uav(UavDecisions(np.zeros((1, 2, 2)), -share, split))
    with pytest.raises(ValueError, match="cpu_split"):
        CODEC.encode_uav(UavDecisions(np.zeros((1, 2, 2)), share, np.ones((1, 2, 2))))


unit = st.floats(0.0, 1.0)


@given(st.lists(st.tuples(st.integers(0, 1), unit), min_size=3, max_size=3))
def test_property_ue_decisions_round_trip(rows):
    decisions = UeDecisions(np.array([[a for a, _ in rows]]), np.array([[r for _, r in rows]]))
    actions = CODEC.encode_ue(decisions)
    assert np.all((actions >= 0.0) & (actions <= 1.0))
    back = CODEC.decode_ue(actions)
    assert np.array_equal(back.association, decisions.association)
    assert back.rho == pytest.approx(decisions.rho, abs=1e-12)
    assert np.all(back.rho[decisions.rho == 0.0] == 0.0)  # "local" exactly, whatever the rounding


@given(st.lists(st.tuples(unit, unit, unit), min_size=3, max_size=3))
def test_property_ue_actions_round_trip_to_the_same_decisions(rows):
    actions = np.array([rows])  # (1, 3, M + 1): two scores and x
    decisions = CODEC.decode_ue(actions)
    again = CODEC.encode_ue(decisions)
    assert np.array_equal(CODEC.decode_ue(again).association, decisions.association)
    assert CODEC.decode_ue(again).rho == pytest.approx(decisions.rho, abs=1e-12)
    # x above 1/6 comes back as it was; at or below it is "local", the box's bottom
    x = actions[..., CODEC.ue_rho]
    assert again[..., CODEC.ue_rho] == pytest.approx(np.where(decisions.rho > 0.0, x, 0.0), abs=1e-12)


uav_rows = st.tuples(st.floats(0.0, A_MAX), st.floats(0.0, 2 * np.pi, exclude_max=True), unit, unit, unit, unit)


@given(st.lists(uav_rows, min_size=2, max_size=2))
def test_property_uav_decisions_round_trip(rows):
    arr = np.array(rows)
    accel = np.stack((arr[:, 0] * np.cos(arr[:, 1]), arr[:, 0] * np.sin(arr[:, 1])), axis=-1)[None]
    decisions = UavDecisions(accel, arr[None, :, 2], arr[None, :, 3:])
    actions = CODEC.encode_uav(decisions)
    assert np.all((actions >= 0.0) & (actions <= 1.0))
    back = CODEC.decode_uav(actions)
    assert back.accel_xy_mps2 == pytest.approx(accel, abs=1e-9)
    assert np.array_equal(back.cpu_share, decisions.cpu_share) and np.array_equal(back.cpu_split, decisions.cpu_split)


@given(
    st.lists(
        st.tuples(st.floats(1e-6, 1.0), st.floats(0.0, 1.0, exclude_max=True), unit, unit, unit, unit),
        min_size=2,
        max_size=2,
    )
)
def test_property_uav_actions_round_trip(rows):
    # A command of some size (the heading of none is 0) and a heading below one turn come back as they were.
    actions = np.array([rows])
    again = CODEC.encode_uav(CODEC.decode_uav(actions))
    assert again[..., :2] == pytest.approx(actions[..., :2], abs=1e-9)
    assert np.array_equal(again[..., 2:], actions[..., 2:])


def core_of(mode: FlightMode) -> MecCore:
    return MecCore(EnvConfig(params=PARAMS, fleet=FleetConfig(mode=mode)), num_worlds=2)


def test_the_core_reads_encoded_actions_as_the_decisions():
    core = core_of(FlightMode.IDEAL)
    core.reset(5)
    slot_s = PARAMS.scenario.slot_s
    ue = UeDecisions(np.array([[1, 0, 1], [0, 0, 0]]), np.array([[0.25, 0.0, 1.0], [0.5, 0.75, 0.0]]))
    core.act_ues(CODEC.encode_ue(ue))
    assert np.array_equal(core.association, ue.association)
    assert core.rho == pytest.approx(ue.rho, abs=1e-15)
    # The UAVs observe each served UE's rho (column 3 of its block), float32.
    blocks = core.uav_observations()[..., 3 * 2 + 2 :].reshape(2, 2, 3, 5 + PARAMS.tasks.num_types)
    served_rho = blocks[..., 3].sum(axis=1)
    assert served_rho == pytest.approx(ue.rho, abs=1e-7)
    start = core.fleet.true_xy_m()
    accel = np.array([[[3.0, -4.0], [0.0, 1.0]], [[-1.0, 0.0], [0.0, 0.0]]])
    uav = UavDecisions(accel, np.full((2, 2), 0.5), np.ones((2, 2, 3)))
    result = core.act_uavs(CODEC.encode_uav(uav))
    # From rest, the commands alone would move the UAVs by a delta^2 / 2.
    assert core.last_flight.intended_xy_m == pytest.approx(start + accel * slot_s**2 / 2, abs=1e-9)
    assert np.array_equal(result.info.ue_association, ue.association)


def test_the_codec_follows_the_parameters():
    params = dataclasses.replace(PARAMS, agent=dataclasses.replace(PARAMS.agent, rho_hat_margin=0.5))
    codec = ActionCodec.of(params)
    x = codec.encode_ue(UeDecisions(np.array([[0, 0, 0]]), np.array([[0.25, 0.0, 1.0]])))[..., codec.ue_rho]
    assert x == pytest.approx(np.array([[0.75 / 1.5, 0.0, 1.0]]))
