"""mec.partition: rho* by hand, and against a dense grid and scipy on random (in)feasible instances."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from mec.computing import DEADLINE_RTOL, service_cost
from mec.params import SystemParams
from mec.partition import optimal_partition

P = SystemParams()  # T = 1 s, f_max = 1 GHz, kappa = 1e-28, p = 0.5 W, omega = 0.01


def _solve(d: float, c: float, rate: float, f_u: float) -> tuple[float, bool]:
    rho, feasible = optimal_partition(
        np.array([[d]]), np.array([[c]]), np.array([[rate]]), np.array([[f_u]]), P
    )
    return float(rho[0, 0]), bool(feasible[0, 0])


def _cost(d: np.ndarray, c: np.ndarray, rate: np.ndarray, f_u: np.ndarray, rho: np.ndarray) -> tuple:
    """(planned weighted energy, worst-case delay) from mec.computing, arrays broadcast to rho's shape."""
    shape = rho.shape
    d, c, rate, f_u = (np.broadcast_to(x, shape) for x in (d, c, rate, f_u))
    cost = service_cost(d, rho, c, c, rate, f_u, P)
    energy = (
        cost.local_energy_j + cost.transmission_energy_j + P.reward.energy_weight * cost.uav_compute_energy_j
    )
    return energy, cost.delay_s


def test_interior_optimum_by_hand() -> None:
    # d = 2 Mbit, c = 1000: lo = 1 - 1e9 / 2e9 = 0.5; R = 4 Mbit/s, f_u = 10 GHz: a = 3.5e-7 s/bit, hi = 1.
    # A = 1e-28 1e9 8e18 = 0.8; G = 0.5 * 2e6 / 4e6 + 0.01 * 1e-28 * 1e3 * 2e6 * 1e20 = 0.25 + 0.2.
    rho, feasible = _solve(2e6, 1000.0, 4e6, 1e10)
    assert feasible
    assert math.isclose(rho, 1.0 - math.sqrt(0.45 / 2.4), rel_tol=1e-12)


def test_upper_bound_active_by_hand() -> None:
    # d = 4 Mbit, c = 1000, R = 10 Mbit/s, f_u = 5 GHz: a = 3e-7, [lo, hi] = [0.75, 1/1.2]; rho_s = 0.875.
    rho, feasible = _solve(4e6, 1000.0, 1e7, 5e9)
    assert feasible
    assert math.isclose(rho, 1.0 / 1.2, rel_tol=1e-12)


def test_lower_bound_active_by_hand() -> None:
    # A huge UAV clock makes its energy dominate: rho_s < 0, so rho* = lo = 0.5.
    rho, feasible = _solve(2e6, 1000.0, 4e6, 1e11)
    assert feasible
    assert math.isclose(rho, 0.5, rel_tol=1e-12)


def test_local_only_when_nothing_can_be_offloaded() -> None:
    assert _solve(0.5e6, 1000.0, 0.0, 1e10) == (0.0, True)  # 0.5 s locally: fine
    assert _solve(0.5e6, 1000.0, 1e7, 0.0) == (0.0, True)
    assert _solve(4e6, 1000.0, 0.0, 1e10) == (0.0, False)  # 4 s locally: the least violation is still 0
    assert _solve(4e6, 1000.0, 1e7, 0.0) == (0.0, False)


def test_infeasible_least_delay_by_hand() -> None:
    # a = 5e-7 + 1e-7 = 6e-7, c / f_max = 1e-6: the lines cross at rho = 1e-6 / 1.6e-6 = 0.625, 1.5 s.
    rho, feasible = _solve(4e6, 1000.0, 2e6, 1e10)
    assert not feasible
    assert math.isclose(rho, 0.625, rel_tol=1e-12)
    _, delay = _cost(np.array(4e6), np.array(1000.0), np.array(2e6), np.array(1e10), np.array([[rho]]))
    assert math.isclose(delay[0, 0], 1.5, rel_tol=1e-12)


def _random_instances(seed: int, n: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    d = rng.uniform(1e5, 6e6, n)
    c = rng.uniform(200.0, 2000.0, n)
    rate = rng.uniform(0.0, 6e7, n) * (rng.uniform(size=n) > 0.1)  # a tenth with R = 0
    f_u = rng.uniform(0.0, 2e10, n) * (rng.uniform(size=n) > 0.1)  # a tenth with f_u = 0
    return d, c, rate, f_u


def test_against_a_dense_grid_and_scipy() -> None:
    n, grid_n = 200, 20_001
    d, c, rate, f_u = _random_instances(0, n)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rho, feasible = optimal_partition(d[None], c[None], rate[None], f_u[None], P)
    rho, feasible = rho[0], feasible[0]
    assert np.all((rho >= 0) & (rho <= 1))
    assert 30 < feasible.sum() < n - 30, "the instances must hold both feasible and infeasible cases"
    grid = np.linspace(0.0, 1.0, grid_n)
    energy, delay = _cost(
        d[:, None], c[:, None], rate[:, None], f_u[:, None], np.broadcast_to(grid, (n, grid_n))
    )
    e_star, t_star = _cost(d, c, rate, f_u, rho)
    limit = P.deadline_s * (1 + DEADLINE_RTOL)
    grid_ok = delay <= limit
    # Feasibility agrees: a feasible grid point means feasible; claimed feasible means rho* meets it.
    assert np.all(feasible[grid_ok.any(axis=1)])
    assert np.all(t_star[feasible] <= limit)
    for i in range(n):
        if feasible[i]:
            best_grid = energy[i, grid_ok[i]].min() if grid_ok[i].any() else np.inf
            assert e_star[i] <= best_grid * (1 + 1e-12)
            ok = np.flatnonzero(grid_ok[i])
            if ok.size >= 2:  # refine inside the grid's feasible interval with scipy
                res = minimize_scalar(
                    lambda r, i=i: float(_cost(d[i], c[i], rate[i], f_u[i], np.array([[r]]))[0][0, 0]),
                    bounds=(grid[ok[0]], grid[ok[-1]]),
                    method="bounded",
                    options={"xatol": 1e-10},
                )
                assert e_star[i] <= res.fun * (1 + 1e-9)
                # The grid's interval is narrower by at most a step at each end, and E is convex.
                assert abs(rho[i] - res.x) <= 2.0 / (grid_n - 1) + 1e-6
        else:
            assert t_star[i] <= delay[i].min() * (1 + 1e-12)
            res = minimize_scalar(
                lambda r, i=i: float(_cost(d[i], c[i], rate[i], f_u[i], np.array([[r]]))[1][0, 0]),
                bounds=(0.0, 1.0 - 1e-12),
                method="bounded",
                options={"xatol": 1e-12},
            )
            if np.isfinite(res.fun):
                assert t_star[i] <= res.fun * (1 + 1e-9)


def test_no_offload_path_gives_zero() -> None:
    d, c, rate, f_u = _random_instances(1, 200)
    rho, _ = optimal_partition(d[None], c[None], rate[None], f_u[None], P)
    stopped = (rate == 0) | (f_u == 0)
    assert stopped.any()
    np.testing.assert_array_equal(rho[0, stopped], 0.0)


def test_bad_input_is_refused() -> None:
    one = np.ones((1, 1))
    with pytest.raises(ValueError, match="size_bits"):
        optimal_partition(0 * one, one, one, one, P)
    with pytest.raises(ValueError, match="complexity_wc_cpb"):
        optimal_partition(one, np.full((1, 1), np.nan), one, one, P)
    with pytest.raises(ValueError, match="rate_wc_bps"):
        optimal_partition(one, one, -one, one, P)
    with pytest.raises(ValueError, match="uav_freq_hz"):
        optimal_partition(one, one, one, np.full((1, 1), np.inf), P)
    with pytest.raises(ValueError, match="rate_wc_bps"):
        optimal_partition(one, one, np.ones((1, 2)), one, P)
