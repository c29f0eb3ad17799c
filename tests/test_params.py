"""SystemParams and its parts: defaults against docs/model.md's tables, refusal of nonsense, derived values."""

from __future__ import annotations

import dataclasses
import math
import re
from contextlib import AbstractContextManager

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mec.params import (
    SPEED_OF_LIGHT_MPS,
    AgentParams,
    Beamformer,
    ChannelParams,
    CollisionCombine,
    ComputeParams,
    PenaltyShape,
    RewardParams,
    ScenarioParams,
    SystemParams,
    TaskParams,
)
from uavflight.energy import RotorcraftPowerParams
from uavflight.guidance.limits import KinematicLimits


def test_table_one_defaults() -> None:
    p = SystemParams()
    assert (p.num_ues, p.num_uavs) == (20, 5)
    assert p.scenario.slot_s == 1.0 and p.scenario.num_slots == 200
    assert p.region_size_m == 1000.0 and p.altitude_m == 200.0
    assert p.tasks.num_types == 5
    assert (p.tasks.size_min_bits, p.tasks.size_max_bits) == (3.5e6, 4.5e6)
    assert p.tasks.complexity_error_cpb == 20.0
    ch = p.channel
    assert ch.csi_error_rel == 0.05
    assert ch.bandwidth_hz == 10e6
    assert ch.ue_tx_power_w == 0.5
    assert ch.noise_power_dbm == -85.0
    assert ch.rician_factor == 10.0
    assert (ch.antennas_x, ch.antennas_y, ch.num_antennas) == (2, 2, 4)
    assert ch.beamformer is Beamformer.MMSE
    assert p.compute.ue_cpu_max_hz == 1e9 and p.compute.uav_cpu_max_hz == 10e9
    assert p.flight.accel_max_mps2 == 5.0 and p.flight.speed_max_mps == 20.0
    pw = p.power
    assert (pw.blade_profile_power_w, pw.induced_power_w) == (59.03, 79.07)
    assert (pw.tip_speed_mps, pw.mean_induced_velocity_mps) == (120.0, 3.6)
    assert (pw.rotor_disc_area_m2, pw.rotor_solidity) == (0.503, 0.05)


def test_fill_in_defaults() -> None:
    p = SystemParams()
    assert (p.power.fuselage_drag_ratio, p.power.air_density_kgpm3) == (0.6, 1.225)
    assert p.compute.switched_capacitance == 1e-28
    assert p.reward.energy_weight == 0.01 and p.reward.uav_energy_weight == 0.01
    assert p.channel.path_gain_ref_db == -30.0 and p.channel.path_loss_exponent == 2.2
    assert p.channel.carrier_freq_hz == 2e9 and p.channel.antenna_spacing_wavelengths == 0.5
    assert p.flight.separation_min_m == 50.0
    assert p.reward.centroid_threshold_m == 100.0
    assert (p.reward.uav_energy_coef, p.reward.uav_distance_coef) == (0.5, 0.5)  # revised fill-in
    assert p.agent.rho_hat_margin == 0.2
    assert p.deadline_s == p.scenario.slot_s == 1.0
    assert p.flight.jerk_max_mps3 == 5.0
    assert p.reward.penalty_shape is PenaltyShape.HINGE
    assert p.reward.collision_combine is CollisionCombine.PRODUCT


def test_derived_values() -> None:
    p = SystemParams()
    # -85 dBm = 10^(-8.5) mW.
    assert math.isclose(p.channel.noise_power_w, 3.1622776601683795e-12, rel_tol=1e-12)
    assert math.isclose(p.channel.path_gain_ref, 1e-3, rel_tol=1e-12)
    assert math.isclose(p.channel.wavelength_m, SPEED_OF_LIGHT_MPS / 2e9, rel_tol=1e-15)
    assert math.isclose(p.channel.wavelength_m, 0.149896229, rel_tol=1e-9)
    np.testing.assert_array_equal(p.tasks.complexity_hat_cpb, [500.0, 750.0, 1000.0, 1250.0, 1500.0])
    assert math.isclose(p.region_diagonal_m, 1414.213562373095, rel_tol=1e-12)
    assert SystemParams(tasks=TaskParams(deadline_s=0.5)).deadline_s == 0.5


def _raises_naming(field: str, value: object) -> AbstractContextManager:
    return pytest.raises(ValueError, match=re.escape(f".{field} = {value!r}"))


@pytest.mark.parametrize(
    ("factory", "field", "value"),
    [
        (ScenarioParams, "num_ues", 0),
        (ScenarioParams, "num_uavs", -1),
        (ScenarioParams, "num_slots", 0),
        (ScenarioParams, "slot_s", 0.0),
        (ScenarioParams, "num_ues", 2.5),
        (TaskParams, "complexity_error_cpb", -1.0),
        (TaskParams, "size_min_bits", -3.5e6),
        (TaskParams, "num_types", 0),
        (TaskParams, "deadline_s", 0.0),
        (ChannelParams, "bandwidth_hz", float("nan")),
        (ChannelParams, "csi_error_rel", 1.0),
        (ChannelParams, "csi_error_rel", -0.01),
        (ChannelParams, "rician_factor", -1.0),
        (ChannelParams, "antennas_x", 0),
        (ChannelParams, "ue_tx_power_w", float("inf")),
        (ChannelParams, "beamformer", "mmse"),
        (ComputeParams, "uav_cpu_max_hz", 0.0),
        (ComputeParams, "switched_capacitance", -1e-28),
        (RewardParams, "energy_weight", -0.01),
        (RewardParams, "centroid_threshold_m", 0.0),
        (RewardParams, "penalty_shape", "hinge"),
        (RewardParams, "collision_combine", "product"),
        (AgentParams, "rho_hat_margin", 1.0),
        (KinematicLimits, "region_size_m", 0.0),
        (KinematicLimits, "separation_min_m", -50.0),
        (KinematicLimits, "altitude_m", float("nan")),
        (RotorcraftPowerParams, "rotor_solidity", 0.0),
    ],
)
def test_nonsense_is_refused_by_field_and_value(factory: type, field: str, value: object) -> None:
    with _raises_naming(field, value):
        factory(**{field: value})


def test_cross_field_checks() -> None:
    with pytest.raises(ValueError, match="complexity_max_cpb"):
        TaskParams(complexity_min_cpb=1500.0, complexity_max_cpb=500.0)
    with pytest.raises(ValueError, match="size_max_bits"):
        TaskParams(size_min_bits=5e6, size_max_bits=4e6)
    with pytest.raises(ValueError, match="complexity_error_cpb"):
        TaskParams(complexity_error_cpb=500.0)


def test_system_params_refuses_a_wrong_part() -> None:
    with pytest.raises(ValueError, match=r"SystemParams\.channel"):
        SystemParams(channel=ScenarioParams())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"SystemParams\.flight"):
        SystemParams(flight={"region_size_m": 10.0})  # type: ignore[arg-type]


def test_params_are_frozen() -> None:
    p = SystemParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.channel.bandwidth_hz = 1.0  # type: ignore[misc]


@given(st.floats(min_value=1e-300, max_value=1e300))
def test_any_positive_bandwidth_is_accepted(bandwidth_hz: float) -> None:
    assert ChannelParams(bandwidth_hz=bandwidth_hz).bandwidth_hz == bandwidth_hz


@given(st.floats(max_value=0.0, allow_nan=False))
def test_no_nonpositive_bandwidth_is_accepted(bandwidth_hz: float) -> None:
    with pytest.raises(ValueError, match="bandwidth_hz"):
        ChannelParams(bandwidth_hz=bandwidth_hz)


@given(st.floats(min_value=0.0, max_value=1.0, exclude_max=True))
def test_csi_error_in_unit_interval_is_accepted(eps: float) -> None:
    assert ChannelParams(csi_error_rel=eps).csi_error_rel == eps


@given(st.integers(min_value=1, max_value=12), st.floats(min_value=1.0, max_value=1e4), st.floats(0.0, 1e4))
def test_complexity_grid_is_evenly_spaced(num_types: int, low: float, width: float) -> None:
    tp = TaskParams(
        num_types=num_types, complexity_min_cpb=low, complexity_max_cpb=low + width, complexity_error_cpb=0.0
    )
    c = tp.complexity_hat_cpb
    assert c.shape == (num_types,)
    assert c[0] == low
    if num_types > 1:
        assert math.isclose(c[-1], low + width, rel_tol=1e-12)
        np.testing.assert_allclose(np.diff(c), width / (num_types - 1), rtol=1e-9, atol=1e-9)
