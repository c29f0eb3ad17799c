"""uavflight.energy: the rotary-wing power model P(V) and its integral over a flown speed profile."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from uavflight.energy import RotorcraftPowerParams, propulsion_energy_j, propulsion_power_w

P = RotorcraftPowerParams()


def _textbook_power_w(v: float) -> float:
    """Zeng et al. eq. (12) written out as the paper prints it (fine at moderate speeds)."""
    induced = math.sqrt(
        math.sqrt(1.0 + v**4 / (4.0 * P.mean_induced_velocity_mps**4))
        - v**2 / (2.0 * P.mean_induced_velocity_mps**2)
    )
    return (
        P.blade_profile_power_w * (1.0 + 3.0 * v**2 / P.tip_speed_mps**2)
        + P.induced_power_w * induced
        + 0.5 * P.fuselage_drag_ratio * P.air_density_kgpm3 * P.rotor_solidity * P.rotor_disc_area_m2 * v**3
    )


def test_hover_power_is_p1_plus_p2() -> None:
    assert math.isclose(float(propulsion_power_w(0.0)), 59.03 + 79.07, rel_tol=1e-12)
    assert math.isclose(float(propulsion_power_w(0.0)), 138.1, rel_tol=1e-12)


def test_power_at_the_speed_limit() -> None:
    assert math.isclose(float(propulsion_power_w(20.0)), 152.1, abs_tol=0.05)


def test_minimum_power_speed_by_scipy_and_a_dense_grid() -> None:
    res = minimize_scalar(
        lambda v: float(propulsion_power_w(v)), bounds=(0.0, 30.0), method="bounded", options={"xatol": 1e-9}
    )
    assert math.isclose(res.x, 9.74, abs_tol=0.01)
    assert math.isclose(res.fun, 97.7, abs_tol=0.01)
    grid = np.linspace(0.0, 30.0, 300_001)
    power = propulsion_power_w(grid)
    assert abs(grid[np.argmin(power)] - res.x) < 1e-3
    assert power.min() >= res.fun - 1e-9


@pytest.mark.parametrize("v", [0.0, 1.0, 3.6, 9.74, 15.0, 20.0, 30.0])
def test_matches_the_formula_as_printed(v: float) -> None:
    assert math.isclose(float(propulsion_power_w(v)), _textbook_power_w(v), rel_tol=1e-10)


def test_stable_at_high_speed() -> None:
    # At 1000 m/s the printed form cancels catastrophically; the model's form must stay positive and grow.
    p = propulsion_power_w(np.array([100.0, 1000.0]))
    assert np.all(np.isfinite(p)) and p[1] > p[0] > 0


def test_shape_is_kept() -> None:
    v = np.full((2, 3, 4), 5.0)
    assert propulsion_power_w(v).shape == (2, 3, 4)


@given(st.floats(0.0, 30.0), st.floats(0.1, 100.0), st.integers(2, 50))
def test_constant_speed_integral_is_power_times_duration(v: float, duration_s: float, samples: int) -> None:
    t = np.linspace(0.0, duration_s, samples)
    e = propulsion_energy_j(t, np.full(samples, v))
    assert math.isclose(float(e), float(propulsion_power_w(v)) * duration_s, rel_tol=1e-12)


def test_integral_of_a_ramp_converges_to_quadrature() -> None:
    from scipy.integrate import quad

    exact, _ = quad(lambda s: float(propulsion_power_w(2.0 * s)), 0.0, 10.0)
    t = np.linspace(0.0, 10.0, 20_001)
    assert math.isclose(float(propulsion_energy_j(t, 2.0 * t)), exact, rel_tol=1e-7)


def test_batched_integral() -> None:
    t = np.linspace(0.0, 2.0, 5)
    speeds = np.stack([np.zeros(5), np.full(5, 10.0)])[None]  # (1, 2, 5)
    e = propulsion_energy_j(t, speeds)
    assert e.shape == (1, 2)
    np.testing.assert_allclose(e[0], 2.0 * propulsion_power_w([0.0, 10.0]), rtol=1e-12)


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), [0.0, -0.5]])
def test_bad_speeds_raise(bad: object) -> None:
    with pytest.raises(ValueError, match="speed_mps"):
        propulsion_power_w(bad)


def test_bad_times_raise() -> None:
    with pytest.raises(ValueError, match="at least 2"):
        propulsion_energy_j([0.0], [1.0])
    with pytest.raises(ValueError, match="strictly increasing"):
        propulsion_energy_j([0.0, 1.0, 1.0], [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="samples on its last axis"):
        propulsion_energy_j([0.0, 1.0, 2.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="1-D"):
        propulsion_energy_j([[0.0, 1.0]], [1.0, 1.0])


def test_bad_parameters_raise() -> None:
    with pytest.raises(ValueError, match=r"tip_speed_mps = 0\.0"):
        RotorcraftPowerParams(tip_speed_mps=0.0)
