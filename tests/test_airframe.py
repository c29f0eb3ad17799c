"""One airframe (docs/model.md, "One airframe"): the rotorcraft's mass, fuselage drag and air density, set once
through the trainer's config path, change both the propulsion energy and the simulated vehicle's dynamics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mec.config_io import with_overrides
from rl.config import TrainConfig
from uavflight.energy import (
    REFERENCE_AIR_DENSITY_KGPM3,
    REFERENCE_MASS_KG,
    STANDARD_GRAVITY_MPS2,
    RotorcraftPowerParams,
    propulsion_power_w,
)
from uavflight.fleet.chain import FlightChain
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.fleet.slot_flight import SlotFlight

G0 = STANDARD_GRAVITY_MPS2


def _fly_one_slot(power: RotorcraftPowerParams, fleet_config: FleetConfig) -> tuple[np.ndarray, SlotFlight]:
    """One UAV through the whole RUCKIG chain: 3 s of hover, then one slot accelerating east at 5 m/s^2."""
    limits = TrainConfig().env.params.flight
    chain = FlightChain([1], num_uavs=1, limits=limits, slot_s=1.0, power=power, config=fleet_config)
    chain.reset(np.array([[500.0, 500.0]]), np.random.SeedSequence(0))
    for _ in range(3):
        chain.step(np.zeros((1, 2)))
    hover_thrust_n = chain.vehicles.dynamics.thrust_n.copy()
    flight = chain.step(np.array([[5.0, 0.0]]))
    chain.close()
    return hover_thrust_n, flight


@pytest.mark.slow
@pytest.mark.parametrize(
    ("field", "value"),
    [("mass_kg", 3.0), ("fuselage_drag_ratio", 1.5), ("air_density_kgpm3", 1.0)],
)
def test_one_set_moves_energy_and_dynamics(field: str, value: float) -> None:
    base = TrainConfig().env.with_flight(FlightMode.RUCKIG)
    changed = with_overrides(TrainConfig(env=base), {f"env.params.power.{field}": str(value)}).env
    assert getattr(changed.params.power, field) == value
    hover0, flight0 = _fly_one_slot(base.params.power, base.fleet)
    hover1, flight1 = _fly_one_slot(changed.params.power, changed.fleet)
    # The energy: the slot's propulsion energy is priced by the changed model.
    assert flight1.energy_fly_j[0, 0] != pytest.approx(flight0.energy_fly_j[0, 0], rel=1e-6)
    # The dynamics: the hover thrust is the changed weight; the drag the vehicle flies against moves the flown
    # trajectory (mass and density both enter k = rho S_FP / (2 m)).
    np.testing.assert_allclose(hover1, changed.params.power.weight_n, rtol=1e-3)
    np.testing.assert_allclose(hover0, base.params.power.weight_n, rtol=1e-3)
    flown_gap = np.abs(flight1.flown_vel_xyz_mps - flight0.flown_vel_xyz_mps).max()
    assert flown_gap > 1e-6


def test_the_reference_airframe_gives_table_i_exactly() -> None:
    """At Zeng's 20 N and sea-level air the scale factors are exactly 1: P(0) = P1 + P2 bit for bit."""
    p = RotorcraftPowerParams()
    assert p.mass_kg == REFERENCE_MASS_KG and p.air_density_kgpm3 == REFERENCE_AIR_DENSITY_KGPM3
    assert p.scaled_powers() == (59.03, 79.07, 3.6)
    assert float(propulsion_power_w(0.0, p)) == 59.03 + 79.07
    assert p.weight_n == pytest.approx(20.0, rel=1e-15)
    assert p.fuselage_drag_area_m2 == pytest.approx(0.6 * 0.05 * 0.503, rel=1e-15)


def test_powers_follow_zengs_physics_off_the_reference() -> None:
    """Twice the weight and half the density, against Zeng 2019 eqs. (7)-(8) worked by hand: P1 ~ rho,
    P2 ~ W^1.5 / sqrt(rho), v0 ~ sqrt(W / rho); and the drag coefficient 1/2 rho S_FP / m."""
    p = RotorcraftPowerParams(mass_kg=2 * REFERENCE_MASS_KG, air_density_kgpm3=REFERENCE_AIR_DENSITY_KGPM3 / 2)
    p1, p2, v0 = p.scaled_powers()
    assert p1 == pytest.approx(59.03 / 2, rel=1e-12)
    assert p2 == pytest.approx(79.07 * 2**1.5 * math.sqrt(2), rel=1e-12)
    assert v0 == pytest.approx(3.6 * 2, rel=1e-12)
    assert float(propulsion_power_w(0.0, p)) == pytest.approx(p1 + p2, rel=1e-12)
    k = 0.5 * (1.225 / 2) * (0.6 * 0.05 * 0.503) / (2 * 20.0 / G0)
    assert p.drag_coefficient_per_m == pytest.approx(k, rel=1e-12)
