"""The ground-side position estimator: convergence, the two backends, the filter's algebra, inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import solve_discrete_are

from uavflight.ground.estimator import (
    POSITION_INDEX,
    VELOCITY_INDEX,
    EstimatorBackend,
    EstimatorParams,
    PositionEstimator,
    transition_and_noise,
)
from uavflight.vehicle.sensors import PositionFixNoise, draw_position_fix_noise

FIX_DT_S = 0.1
BOTH = (EstimatorBackend.BATCHED, EstimatorBackend.FILTERPY)


def _constant_velocity_truth(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    start = np.column_stack([rng.uniform(0, 1000, (n, 2)), np.full(n, -200.0)])
    vel = np.column_stack([rng.uniform(-15, 15, (n, 2)), rng.uniform(-0.5, 0.5, n)])
    return start, vel


def test_fix_noise_has_the_stated_sigmas_and_cep() -> None:
    noise = PositionFixNoise()
    draws = draw_position_fix_noise(np.random.default_rng(0), 200_000, noise)
    assert draws.shape == (200_000, 3)
    np.testing.assert_allclose(draws.std(axis=0), noise.sigma_ned_m, rtol=0.01)
    np.testing.assert_allclose(draws.mean(axis=0), 0.0, atol=0.02)
    # The horizontal default comes from a 2.5 m CEP: half of the fixes fall within 2.5 m.
    assert np.median(np.hypot(draws[:, 0], draws[:, 1])) == pytest.approx(2.5, rel=0.01)
    assert noise.vertical_sigma_m == 0.5
    assert draw_position_fix_noise(np.random.default_rng(0), 0).shape == (0, 3)


@pytest.mark.parametrize("backend", BOTH)
def test_converges_to_the_truth_with_noisy_fixes(backend) -> None:
    """Constant-velocity flight, 10 Hz fixes with GNSS-size noise, 40 s: after the first 10 s the position
    error is well below the fix noise, the velocity is estimated, and the filter's own sigma is honest."""
    n = 4 if backend is EstimatorBackend.FILTERPY else 16
    start, vel = _constant_velocity_truth(n, seed=1)
    params = EstimatorParams(backend=backend)
    rng = np.random.default_rng(2)
    estimator = PositionEstimator(n, params)
    estimator.reset(start + draw_position_fix_noise(rng, n))
    every = np.ones(n, dtype=bool)
    pos_err, vel_err, stated = [], [], []
    for k in range(1, 401):
        t = k * FIX_DT_S
        truth = start + vel * t
        estimator.update(t, every, truth + draw_position_fix_noise(rng, n))
        if t > 10.0:
            pos_err.append(estimator.pos_ned_m - truth)
            vel_err.append(estimator.vel_ned_mps - vel)
            stated.append(estimator.pos_sigma_m)
    pos_rms = np.sqrt(np.mean(np.square(pos_err), axis=(0, 1)))
    vel_rms = np.sqrt(np.mean(np.square(vel_err), axis=(0, 1)))
    sigma = estimator.fix_noise.sigma_ned_m
    assert np.all(pos_rms < 0.5 * sigma)  # measured about 0.35 sigma
    assert np.all(vel_rms[:2] < 0.6) and vel_rms[2] < 0.2  # m/s; measured 0.43 and 0.11
    assert np.all(np.abs(np.mean(vel_err, axis=(0, 1))) < 0.2)
    # The truth does not manoeuvre, so the actual error is within the filter's stated sigma.
    assert np.all(pos_rms < 1.2 * np.mean(stated, axis=(0, 1)))


@settings(max_examples=8)
@given(seed=st.integers(0, 2**31 - 1), irregular=st.booleans())
def test_batched_backend_matches_filterpy(seed, irregular) -> None:
    """Random fix sequences, fixes missing for different vehicles at different times, regular or
    irregular fix times: both backends give the same state and covariance to 1e-9."""
    rng = np.random.default_rng(seed)
    n = 5
    start, vel = _constant_velocity_truth(n, seed)
    estimators = [PositionEstimator(n, EstimatorParams(backend=b)) for b in BOTH]
    first_fix = start + draw_position_fix_noise(rng, n)
    for estimator in estimators:
        estimator.reset(first_fix, time_s=1.0)
    t = 1.0
    for _ in range(60):
        t += rng.uniform(0.02, 0.5) if irregular else FIX_DT_S
        mask = rng.random(n) < 0.7
        fixes = start + vel * t + draw_position_fix_noise(rng, n) + rng.normal(0, 3, (n, 3))
        fixes[~mask] = np.nan  # rows without a fix are ignored, whatever they hold
        for estimator in estimators:
            estimator.update(t, mask, fixes)
        if rng.random() < 0.2:
            t += 0.05
            for estimator in estimators:
                estimator.predict_to(t)
    batched, reference = estimators
    np.testing.assert_allclose(batched.pos_ned_m, reference.pos_ned_m, rtol=0, atol=1e-9)
    np.testing.assert_allclose(batched.vel_ned_mps, reference.vel_ned_mps, rtol=0, atol=1e-9)
    np.testing.assert_allclose(batched.covariance, reference.covariance, rtol=0, atol=1e-9)
    assert batched.time_s == reference.time_s


def test_steady_state_covariance_is_the_riccati_solution() -> None:
    """With a fix every 0.1 s the covariance settles where the discrete algebraic Riccati equation puts it
    (scipy), axis by axis."""
    params = EstimatorParams()
    estimator = PositionEstimator(2, params)
    estimator.reset(np.zeros((2, 3)))
    for k in range(1, 1001):
        estimator.update(k * FIX_DT_S, np.ones(2, dtype=bool), np.zeros((2, 3)))
    f, q = transition_and_noise(FIX_DT_S, params.accel_sigma_horizontal_mps2, params.accel_sigma_vertical_mps2)
    h = np.array([[1.0, 0.0]])
    for axis, sigma in enumerate(estimator.fix_noise.sigma_ned_m):
        block = slice(2 * axis, 2 * axis + 2)
        r = np.array([[sigma**2]])
        predicted = solve_discrete_are(f[block, block].T, h.T, q[block, block], r)
        gain = predicted @ h.T / (h @ predicted @ h.T + r)
        posterior = predicted - gain @ h @ predicted
        np.testing.assert_allclose(estimator.covariance[0][block, block], posterior, rtol=1e-9)


def test_prediction_grows_the_covariance_as_the_model_says() -> None:
    """One prediction over dt from the initial covariance diag(s_p^2, s_v^2) per axis:
    P = [[s_p^2 + dt^2 s_v^2 + q dt^4 / 4, dt s_v^2 + q dt^3 / 2], [., s_v^2 + q dt^2]], q = sigma_a^2."""
    params = EstimatorParams()
    for backend in BOTH:
        estimator = PositionEstimator(1, EstimatorParams(backend=backend))
        estimator.reset(np.array([[10.0, 20.0, -200.0]]), np.array([[1.0, -2.0, 0.5]]), time_s=3.0)
        dt = 0.4
        estimator.predict_to(3.0 + dt)
        np.testing.assert_allclose(estimator.pos_ned_m, [[10.4, 19.2, -199.8]])
        np.testing.assert_allclose(estimator.vel_ned_mps, [[1.0, -2.0, 0.5]])
        sp2, sv2 = params.initial_pos_sigma_m**2, params.initial_vel_sigma_mps**2
        cov = estimator.covariance[0]
        for axis, sa in enumerate((2.5, 2.5, 0.5)):
            p, v = 2 * axis, 2 * axis + 1
            assert cov[p, p] == pytest.approx(sp2 + dt**2 * sv2 + sa**2 * dt**4 / 4)
            assert cov[p, v] == pytest.approx(dt * sv2 + sa**2 * dt**3 / 2)
            assert cov[v, v] == pytest.approx(sv2 + sa**2 * dt**2)
        # Axes stay uncoupled.
        assert cov[0, 2] == 0.0 and cov[1, 4] == 0.0


def test_vehicles_without_fixes_only_predict() -> None:
    estimator = PositionEstimator(3)
    start, vel = _constant_velocity_truth(3, seed=4)
    estimator.reset(start, vel)
    mask = np.array([True, True, False])
    for k in range(1, 51):
        estimator.update(k * FIX_DT_S, mask, start + vel * k * FIX_DT_S)
    sigma = estimator.pos_sigma_m
    assert np.all(sigma[2] > 5.0)  # grew from 5 m
    assert np.all(sigma[:2] < 1.0)
    # The one without fixes dead-reckons with its reset velocity.
    np.testing.assert_allclose(estimator.pos_ned_m[2], start[2] + vel[2] * 5.0, atol=1e-9)


def test_transition_and_noise_are_filterpys_constant_velocity_model() -> None:
    f, q = transition_and_noise(0.25, 2.0, 0.5)
    expected_f = np.eye(6)
    expected_f[POSITION_INDEX, VELOCITY_INDEX] = 0.25
    np.testing.assert_array_equal(f, expected_f)
    dt = 0.25
    for axis, sigma in enumerate((2.0, 2.0, 0.5)):
        block = q[2 * axis : 2 * axis + 2, 2 * axis : 2 * axis + 2]
        np.testing.assert_allclose(block, sigma**2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]]))
    assert not f.flags.writeable


def test_bad_inputs_raise() -> None:
    estimator = PositionEstimator(2)
    ok = np.zeros((2, 3))
    both = np.ones(2, dtype=bool)
    estimator.update(1.0, both, ok)
    with pytest.raises(ValueError, match="before the filter's time"):
        estimator.update(0.5, both, ok)
    with pytest.raises(ValueError, match=r"fix_pos_ned_m holds NaN or infinite values in rows \[0\]"):
        estimator.update(2.0, both, np.array([[np.nan, 0, 0], [0, 0, 0]]))
    assert estimator.time_s == 1.0  # a refused update changes nothing
    with pytest.raises(ValueError, match=r"fix_pos_ned_m must have shape \(2, 3\)"):
        estimator.update(2.0, both, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="mask must be a bool array"):
        estimator.update(2.0, np.ones(2), ok)
    for bad_time in (float("nan"), float("inf"), "1.0", True):
        with pytest.raises(ValueError, match="time_s"):
            estimator.predict_to(bad_time)
    with pytest.raises(ValueError, match="pos_ned_m"):
        estimator.reset(np.full((2, 3), np.inf))
    for n in (0, -1, 1.5):
        with pytest.raises(ValueError, match="num_vehicles"):
            PositionEstimator(n)
    with pytest.raises(ValueError, match=r"n = -1"):
        draw_position_fix_noise(np.random.default_rng(0), -1)


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: PositionFixNoise(horizontal_sigma_m=0.0), "horizontal_sigma_m"),
        (lambda: PositionFixNoise(vertical_sigma_m=-1.0), "vertical_sigma_m"),
        (lambda: EstimatorParams(accel_sigma_horizontal_mps2=0.0), "accel_sigma_horizontal_mps2"),
        (lambda: EstimatorParams(initial_pos_sigma_m=float("nan")), "initial_pos_sigma_m"),
        (lambda: EstimatorParams(backend="batched"), "backend"),
        (lambda: PositionEstimator(2, EstimatorParams(), fix_noise=2.0), "fix_noise"),
    ],
)
def test_bad_parameters_raise_naming_the_field(factory, field) -> None:
    with pytest.raises(ValueError, match=field):
        factory()


def test_default_noise_is_one_place() -> None:
    """The filter's measurement noise is the vehicle's GNSS noise, the one the telemetry draws."""
    from uavflight.vehicle.params import MultirotorParams

    assert PositionEstimator(1).fix_noise == PositionFixNoise() == MultirotorParams().gnss
    assert MultirotorParams().gnss.horizontal_sigma_m == pytest.approx(2.5 / math.sqrt(2.0 * math.log(2.0)))
