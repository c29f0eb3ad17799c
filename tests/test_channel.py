"""mec.channel: geometry by hand, the worst case against adversaries, beamformers, the CSI error draw."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats

import mec.channel
from mec.channel import (
    ChannelDraws,
    ChannelState,
    associated_beamformers,
    associated_sinr,
    associated_sinr_pair,
    beamformers,
    channel_state_from_draws,
    channel_vectors,
    draw_channel_randoms,
    draw_channel_state,
    draw_csi_error,
    draw_fading,
    link_norms,
    path_gain,
    rate_bps,
    realised_sinr,
    upa_response,
    worst_case_sinr,
)
from mec.params import Beamformer, SystemParams
from mec.scenario import draw_positions

PARAMS = SystemParams()
UAV = np.array([[[500.0, 500.0]]])  # (1, 1, 2)


def _params(k: int, m: int, **channel: object) -> SystemParams:
    return dataclasses.replace(
        PARAMS,
        scenario=dataclasses.replace(PARAMS.scenario, num_ues=k, num_uavs=m),
        channel=dataclasses.replace(PARAMS.channel, **channel),
    )


def _world(seed: int, b: int = 1, k: int = 6, m: int = 2, **channel: object) -> tuple:
    params = _params(k, m, **channel)
    rng = np.random.default_rng(seed)
    ue, uav = draw_positions(rng, b, params)
    state = draw_channel_state(params, ue, uav, uav, rng)
    tx = rng.uniform(size=(b, k)) < 0.7
    return params, ue, uav, state, tx


# --- geometry, by hand ---------------------------------------------------------------------------


def _sin_elev(horizontal_m: float) -> float:
    return 200.0 / math.hypot(horizontal_m, 200.0)


def test_steering_vector_of_a_ue_due_east() -> None:
    # UAV minus UE = (-300, 0): cos(phi) = 0, sin(phi) = 1, so only the a_y phase turns.
    h = upa_response(np.array([[[800.0, 500.0]]]), UAV, PARAMS)[0, 0, 0]
    psi = -math.pi * _sin_elev(300.0)  # 2 pi (b / lambda) = pi for half-wavelength spacing
    np.testing.assert_allclose(h, [1.0, np.exp(1j * psi), 1.0, np.exp(1j * psi)], atol=1e-14)


def test_steering_vector_of_a_ue_due_north_and_due_south() -> None:
    north = upa_response(np.array([[[500.0, 800.0]]]), UAV, PARAMS)[0, 0, 0]  # cos(phi) = -1
    south = upa_response(np.array([[[500.0, 200.0]]]), UAV, PARAMS)[0, 0, 0]  # cos(phi) = +1
    psi = math.pi * _sin_elev(300.0)
    np.testing.assert_allclose(north, [1.0, 1.0, np.exp(1j * psi), np.exp(1j * psi)], atol=1e-14)
    np.testing.assert_allclose(south, [1.0, 1.0, np.exp(-1j * psi), np.exp(-1j * psi)], atol=1e-14)


def test_steering_vector_of_a_ue_directly_below() -> None:
    # sin(omega_bar) = 1 and phi is taken as 0 (the limit from due south): phases 0, 0, -pi, -pi.
    below = upa_response(np.array([[[500.0, 500.0]]]), UAV, PARAMS)[0, 0, 0]
    np.testing.assert_allclose(below, [1.0, 1.0, -1.0, -1.0], atol=1e-14)
    from_south = upa_response(np.array([[[500.0, 500.0 - 1e-9]]]), UAV, PARAMS)[0, 0, 0]
    np.testing.assert_allclose(below, from_south, atol=1e-9)


def test_paper_azimuth_does_not_tell_east_from_west() -> None:
    east = upa_response(np.array([[[800.0, 650.0]]]), UAV, PARAMS)
    west = upa_response(np.array([[[200.0, 650.0]]]), UAV, PARAMS)
    np.testing.assert_allclose(east, west, atol=1e-14)


def test_steering_vector_matches_the_kronecker_formula_of_model_md() -> None:
    params = _params(3, 2, antennas_x=3, antennas_y=2)
    ue = np.array([[[120.0, 930.0], [640.0, 80.0], [455.0, 505.0]]])
    uav = np.array([[[300.0, 700.0], [900.0, 100.0]]])
    h = upa_response(ue, uav, params)
    assert h.shape == (1, 3, 2, 6)
    for k in range(3):
        for m in range(2):
            dx, dy = uav[0, m] - ue[0, k]
            r = math.hypot(dx, dy)
            omega = math.asin(200.0 / math.hypot(r, 200.0))
            phi = math.acos(dy / r)
            c = 2 * math.pi * 0.5 * math.sin(omega)
            ax = np.exp(-1j * c * np.arange(3) * math.cos(phi))
            ay = np.exp(-1j * c * np.arange(2) * math.sin(phi))
            np.testing.assert_allclose(h[0, k, m], np.kron(ax, ay), atol=1e-13)


def test_path_gain_by_hand() -> None:
    ue = np.array([[[800.0, 500.0], [500.0, 500.0]]])
    g = path_gain(ue, UAV, PARAMS)[0, :, 0]
    assert math.isclose(g[0], 1e-3 * math.hypot(300.0, 200.0) ** -2.2, rel_tol=1e-12)
    assert math.isclose(g[1], 1e-3 * 200.0**-2.2, rel_tol=1e-12)
    assert math.isclose(10 * math.log10(g[1]), -30.0 - 22.0 * math.log10(200.0), rel_tol=1e-12)


def test_channel_vectors_compose_los_and_fading() -> None:
    rng = np.random.default_rng(3)
    ue = np.array([[[800.0, 500.0], [100.0, 900.0]]])
    los = upa_response(ue, UAV, PARAMS)
    gain = path_gain(ue, UAV, PARAMS)[..., None]
    fading = draw_fading(rng, (1, 2, 1), PARAMS)
    h = channel_vectors(ue, UAV, fading, PARAMS)
    expected = np.sqrt(gain) * (math.sqrt(10 / 11) * los + math.sqrt(1 / 11) * fading)
    np.testing.assert_allclose(h, expected, rtol=1e-13)
    pure_los = channel_vectors(ue, UAV, np.zeros_like(fading), _params(2, 1, rician_factor=1e12))
    np.testing.assert_allclose(pure_los, np.sqrt(gain) * los, rtol=1e-6)
    rayleigh = channel_vectors(ue, UAV, fading, _params(2, 1, rician_factor=0.0))
    np.testing.assert_allclose(rayleigh, np.sqrt(gain) * fading, rtol=1e-13)


def test_fading_is_unit_circular_gaussian() -> None:
    h = draw_fading(np.random.default_rng(0), (50, 20, 10), PARAMS)
    assert h.shape == (50, 20, 10, 4)
    assert abs(np.mean(h)) < 0.01
    assert math.isclose(np.mean(np.abs(h) ** 2), 1.0, abs_tol=0.01)
    assert math.isclose(np.var(h.real), 0.5, abs_tol=0.01)
    assert abs(np.mean(h.real * h.imag)) < 0.01


# --- the CSI error draw --------------------------------------------------------------------------


def test_csi_error_stays_in_the_ball_and_fills_it() -> None:
    rng = np.random.default_rng(1)
    h_hat = np.broadcast_to(np.array([1.0 + 2.0j, -0.5j, 0.3, 2.0]), (4000, 1, 1, 4)).copy()
    dh = draw_csi_error(rng, h_hat, PARAMS)
    ratio = (link_norms(dh) / (0.05 * link_norms(h_hat))).ravel()
    assert ratio.max() <= 1.0 + 1e-12
    # Uniform in a 2A = 8 dimensional ball: P(ratio <= t) = t^8.
    assert stats.kstest(ratio**8, "uniform").pvalue > 1e-3
    # Direction uniform: mean zero, covariance a multiple of I in R^8.
    real = np.concatenate([dh.real, dh.imag], axis=-1).reshape(-1, 8) / (
        0.05 * link_norms(h_hat).reshape(-1, 1)
    )
    assert np.abs(real.mean(axis=0)).max() < 0.03
    cov = np.cov(real.T)
    np.testing.assert_allclose(cov, np.eye(8) * np.trace(cov) / 8, atol=0.01)


def test_csi_error_fills_the_ball_of_a_three_antenna_array() -> None:
    # A = 3 (a 3 x 1 array): uniform in the 2A = 6 dimensional ball, P(ratio <= t) = t^6.
    params = _params(1, 1, antennas_x=3, antennas_y=1)
    rng = np.random.default_rng(4)
    h_hat = np.broadcast_to(np.array([1.0 + 2.0j, -0.5j, 0.3]), (4000, 1, 1, 3)).copy()
    dh = draw_csi_error(rng, h_hat, params)
    ratio = (link_norms(dh) / (0.05 * link_norms(h_hat))).ravel()
    assert ratio.max() <= 1.0 + 1e-12
    assert stats.kstest(ratio**6, "uniform").pvalue > 1e-3


def test_channel_state_with_a_perfect_estimate() -> None:
    _, _, _, state, _ = _world(5, b=3, k=5, m=3)
    assert isinstance(state, ChannelState)
    np.testing.assert_allclose(state.eps_abs, 0.05 * link_norms(state.h_hat), rtol=1e-14)
    err = link_norms(state.h_true - state.h_hat)
    assert np.all(err <= state.eps_abs * (1 + 1e-9))
    assert np.all(err > 0)


def test_channel_state_draws_fading_then_error_and_uses_the_true_positions() -> None:
    params = _params(4, 2)
    ue = np.array([[[100.0, 100.0], [900.0, 200.0], [400.0, 800.0], [600.0, 600.0]]])
    est = np.array([[[300.0, 300.0], [700.0, 700.0]]])
    true = est + np.array([[[30.0, -20.0], [-15.0, 40.0]]])
    state = draw_channel_state(params, ue, est, true, np.random.default_rng(9))
    rng = np.random.default_rng(9)
    fading = draw_fading(rng, (1, 4, 2), params)
    h_hat = channel_vectors(ue, est, fading, params)
    dh = draw_csi_error(rng, h_hat, params)
    np.testing.assert_allclose(state.h_hat, h_hat, rtol=1e-13)
    np.testing.assert_allclose(state.h_true, channel_vectors(ue, true, fading, params) + dh, rtol=1e-12)
    # The physical part of the error can leave the planned ball.
    assert np.any(link_norms(state.h_true - state.h_hat) > state.eps_abs)


def test_zero_csi_error_means_a_perfect_channel() -> None:
    params, _, _, state, tx = _world(2, b=2, k=6, m=3, csi_error_rel=0.0)
    np.testing.assert_array_equal(state.h_true, state.h_hat)
    w = beamformers(state.h_hat, tx, params)
    wc = worst_case_sinr(w, state.h_hat, state.eps_abs, tx, params)
    np.testing.assert_allclose(wc, realised_sinr(w, state.h_true, tx, params), rtol=1e-12)
    np.testing.assert_allclose(wc, realised_sinr(w, state.h_hat, tx, params), rtol=1e-12)


# --- the worst case against adversaries ----------------------------------------------------------


def _nominal_sinr_by_loop(
    w: np.ndarray, h: np.ndarray, tx: np.ndarray, k: int, m: int, p: SystemParams
) -> float:
    ch = p.channel
    signal = ch.ue_tx_power_w * abs(np.vdot(w, h[k, m])) ** 2
    interference = sum(
        ch.ue_tx_power_w * abs(np.vdot(w, h[i, m])) ** 2 for i in range(h.shape[0]) if i != k and tx[i]
    )
    return signal / (interference + ch.noise_power_w)


def _worst_errors(w: np.ndarray, h_hat: np.ndarray, eps: np.ndarray, k: int, m: int) -> np.ndarray:
    """The error the closed form predicts at UAV m for target k: shrink k's gain, grow every other one."""
    h = h_hat.copy()
    for i in range(h.shape[0]):
        g = np.vdot(w, h_hat[i, m])
        phase = g / abs(g)
        if i != k:
            h[i, m] += eps[i, m] * w * phase
        elif abs(g) >= eps[k, m]:
            h[k, m] -= eps[k, m] * w * phase
        else:
            h[k, m] -= g * w  # the ball reaches past zero: null the signal
    return h


@pytest.mark.parametrize("eps_rel", [0.05, 0.3, 0.9])
@pytest.mark.parametrize("beamformer", [Beamformer.MMSE, Beamformer.MRC])
def test_worst_case_is_attained_by_the_predicted_error(eps_rel: float, beamformer: Beamformer) -> None:
    params, _, _, state, tx = _world(11, b=1, k=6, m=2, csi_error_rel=eps_rel, beamformer=beamformer)
    w = beamformers(state.h_hat, tx, params)
    wc = worst_case_sinr(w, state.h_hat, state.eps_abs, tx, params)[0]
    for k in range(6):
        for m in range(2):
            h_adv = _worst_errors(w[0, k, m], state.h_hat[0], state.eps_abs[0], k, m)
            assert np.all(link_norms(h_adv - state.h_hat[0]) <= state.eps_abs[0] * (1 + 1e-12))
            attained = realised_sinr(w, h_adv[None], tx, params)[0, k, m]
            by_loop = _nominal_sinr_by_loop(w[0, k, m], h_adv, tx[0], k, m, params)
            # A nulled signal rounds to ~1e-33 rather than 0, hence the absolute tolerance.
            assert math.isclose(attained, wc[k, m], rel_tol=1e-9, abs_tol=1e-20)
            assert math.isclose(attained, by_loop, rel_tol=1e-9, abs_tol=1e-20)


@given(st.integers(0, 10_000), st.sampled_from([0.05, 0.2, 0.6]))
def test_no_error_in_the_balls_beats_the_closed_form(seed: int, eps_rel: float) -> None:
    params, _, _, state, tx = _world(seed, b=1, k=5, m=2, csi_error_rel=eps_rel)
    w = beamformers(state.h_hat, tx, params)
    wc = worst_case_sinr(w, state.h_hat, state.eps_abs, tx, params)
    rng = np.random.default_rng(seed + 1)
    trials = 200
    h_hat = np.broadcast_to(state.h_hat, (trials, *state.h_hat.shape[1:]))
    interior = draw_csi_error(rng, h_hat, params)
    surface = interior / link_norms(interior)[..., None] * (eps_rel * link_norms(h_hat))[..., None]
    for dh in (interior, surface):
        found = realised_sinr(
            np.broadcast_to(w, h_hat.shape), h_hat + dh, np.broadcast_to(tx, (trials, 5)), params
        )
        assert np.all(found >= wc * (1 - 1e-9))
    # Aimed adversaries: the predicted worst error plus a random push back into the balls.
    for k in range(5):
        for m in range(2):
            h_adv = _worst_errors(w[0, k, m], state.h_hat[0], state.eps_abs[0], k, m)
            for scale in (0.999, 0.9, 0.5):
                rest = _params(5, 2, csi_error_rel=eps_rel * (1 - scale))  # what the aimed part leaves
                push = (
                    state.h_hat[0]
                    + scale * (h_adv - state.h_hat[0])
                    + draw_csi_error(rng, state.h_hat, rest)[0]
                )
                assert np.all(link_norms(push - state.h_hat[0]) <= state.eps_abs[0] * (1 + 1e-9))
                got = realised_sinr(w, push[None], tx, params)[0, k, m]
                assert got >= wc[0, k, m] * (1 - 1e-9)


@given(st.integers(0, 10_000))
def test_realised_sinr_never_below_worst_case(seed: int) -> None:
    params, _, _, state, tx = _world(seed, b=2, k=6, m=3)
    w = beamformers(state.h_hat, tx, params)
    wc = worst_case_sinr(w, state.h_hat, state.eps_abs, tx, params)
    assert np.all(realised_sinr(w, state.h_true, tx, params) >= wc * (1 - 1e-12))


# --- beamformers ---------------------------------------------------------------------------------


@given(st.integers(0, 10_000))
def test_mmse_beats_mrc_and_attains_the_optimum(seed: int) -> None:
    params, _, _, state, tx = _world(seed, b=1, k=6, m=2, csi_error_rel=0.0)
    w_mmse = beamformers(state.h_hat, tx, params)
    w_mrc = beamformers(state.h_hat, tx, _params(6, 2, csi_error_rel=0.0, beamformer=Beamformer.MRC))
    np.testing.assert_allclose(np.linalg.norm(w_mmse, axis=-1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(w_mrc, state.h_hat / link_norms(state.h_hat)[..., None], rtol=1e-12)
    s_mmse = realised_sinr(w_mmse, state.h_hat, tx, params)
    s_mrc = realised_sinr(w_mrc, state.h_hat, tx, params)
    assert np.all(s_mmse >= s_mrc * (1 - 1e-9))
    # The best SINR of any unit w is p h^H R_{-k}^-1 h (a generalised Rayleigh quotient).
    ch = params.channel
    h = state.h_hat[0]
    for k in range(6):
        for m in range(2):
            others = [i for i in range(6) if i != k and tx[0, i]]
            r = ch.noise_power_w * np.eye(4, dtype=complex)
            for i in others:
                r += ch.ue_tx_power_w * np.outer(h[i, m], h[i, m].conj())
            best = ch.ue_tx_power_w * np.real(h[k, m].conj() @ np.linalg.solve(r, h[k, m]))
            assert math.isclose(s_mmse[0, k, m], best, rel_tol=1e-7)


def test_mmse_ignores_silent_ues() -> None:
    params, _, _, state, tx = _world(4, b=1, k=5, m=2)
    tx = np.array([[True, False, True, False, True]])
    w = beamformers(state.h_hat, tx, params)
    silent_changed = state.h_hat.copy()
    silent_changed[0, 1] *= 7.0
    silent_changed[0, 3] = 0.1 * silent_changed[0, 0]
    w2 = beamformers(silent_changed, tx, params)
    for k in (0, 2, 4):
        np.testing.assert_allclose(w2[0, k], w[0, k], rtol=1e-9)


def test_associated_versions_equal_the_full_ones() -> None:
    params, _, _, state, tx = _world(8, b=3, k=7, m=3)
    assoc = np.random.default_rng(0).integers(0, 3, size=(3, 7))
    w = beamformers(state.h_hat, tx, params)
    w_own = associated_beamformers(state.h_hat, tx, assoc, params)
    b_idx, k_idx = np.indices(assoc.shape)
    np.testing.assert_allclose(w_own, w[b_idx, k_idx, assoc], rtol=1e-12)
    wc = worst_case_sinr(w, state.h_hat, state.eps_abs, tx, params)[b_idx, k_idx, assoc]
    real = realised_sinr(w, state.h_true, tx, params)[b_idx, k_idx, assoc]
    np.testing.assert_allclose(
        associated_sinr(w_own, state.h_hat, assoc, tx, params, eps_abs=state.eps_abs), wc, rtol=1e-10
    )
    np.testing.assert_allclose(associated_sinr(w_own, state.h_true, assoc, tx, params), real, rtol=1e-10)


@given(st.integers(0, 10_000), st.integers(1, 4), st.integers(1, 8), st.integers(1, 4), st.sampled_from([2, 3, 4]))
def test_the_csi_error_radius_is_the_root_of_the_uniform(seed: int, b: int, k: int, m: int, ax: int) -> None:
    # The radius eps (1 - U)^(1 / (2A)) by repeated square roots (2A a power of two) or exp(log(.) / (2A)),
    # against numpy's general power: the same to rounding, at every batch size.
    params = _params(k, m, antennas_x=ax, antennas_y=2)
    a = params.channel.num_antennas
    draws = draw_channel_randoms(np.random.default_rng(seed), (b, k, m), params)
    eps = np.random.default_rng(seed + 1).uniform(0.1, 2.0, size=(b, k, m))
    dh = mec.channel._csi_error_from_draws(eps, draws.error_normals, draws.error_uniforms)
    radius = eps * np.power(1.0 - draws.error_uniforms, 1.0 / (2 * a))
    np.testing.assert_allclose(link_norms(dh), radius, rtol=1e-14)
    direction = draws.error_normals[..., 0] + 1j * draws.error_normals[..., 1]
    np.testing.assert_allclose(dh * link_norms(direction)[..., None], direction * radius[..., None], rtol=1e-13)


def test_many_worlds_match_the_full_versions() -> None:
    b = 24
    params, _, _, state, tx = _world(5, b=b, k=7, m=3)
    assoc = np.random.default_rng(5).integers(0, 3, size=(b, 7))
    w = beamformers(state.h_hat, tx, params)
    at = (*np.indices(assoc.shape), assoc)
    np.testing.assert_allclose(associated_beamformers(state.h_hat, tx, assoc, params), w[at], rtol=0, atol=1e-10)
    worst, realised = associated_sinr_pair(state, tx, assoc, params)
    np.testing.assert_allclose(worst, worst_case_sinr(w, state.h_hat, state.eps_abs, tx, params)[at], rtol=1e-10)
    np.testing.assert_allclose(realised, realised_sinr(w, state.h_true, tx, params)[at], rtol=1e-10)


def test_batch_independence() -> None:
    params, _, _, state, tx = _world(21, b=4, k=6, m=3)
    assoc = np.random.default_rng(1).integers(0, 3, size=(4, 6))
    w_all = beamformers(state.h_hat, tx, params)
    wc_all = worst_case_sinr(w_all, state.h_hat, state.eps_abs, tx, params)
    own_all = associated_sinr(
        associated_beamformers(state.h_hat, tx, assoc, params), state.h_true, assoc, tx, params
    )
    for b in range(4):
        one = slice(b, b + 1)
        w = beamformers(state.h_hat[one], tx[one], params)
        np.testing.assert_allclose(w, w_all[one], rtol=1e-12, atol=0)
        wc = worst_case_sinr(w, state.h_hat[one], state.eps_abs[one], tx[one], params)
        np.testing.assert_allclose(wc, wc_all[one], rtol=1e-12)
        own = associated_sinr(
            associated_beamformers(state.h_hat[one], tx[one], assoc[one], params),
            state.h_true[one],
            assoc[one],
            tx[one],
            params,
        )
        np.testing.assert_allclose(own, own_all[one], rtol=1e-12)
    # Changing world 0 leaves the others' results alone.
    moved = state.h_hat.copy()
    moved[0] *= 3.0
    w_moved = beamformers(moved, tx, params)
    np.testing.assert_array_equal(w_moved[1:], w_all[1:])


def test_sinr_terms_by_hand() -> None:
    # Two UEs on one antenna: gains known exactly.
    params = _params(2, 1, antennas_x=1, antennas_y=1)
    h = np.array([[[[2e-5 + 0j]], [[1e-5j]]]])  # (1, 2, 1, 1)
    eps = np.array([[[0.5e-5], [0.2e-5]]])
    w = np.ones((1, 2, 1, 1), dtype=complex)
    tx = np.array([[True, True]])
    p, n = 0.5, params.channel.noise_power_w
    wc = worst_case_sinr(w, h, eps, tx, params)[0, :, 0]
    assert math.isclose(wc[0], p * 1.5e-5**2 / (p * 1.2e-5**2 + n), rel_tol=1e-12)
    assert math.isclose(wc[1], p * 0.8e-5**2 / (p * 2.5e-5**2 + n), rel_tol=1e-12)
    silent = worst_case_sinr(w, h, eps, np.array([[True, False]]), params)[0, :, 0]
    assert math.isclose(silent[0], p * 1.5e-5**2 / n, rel_tol=1e-12)
    assert math.isclose(silent[1], p * 0.8e-5**2 / (p * 2.5e-5**2 + n), rel_tol=1e-12)
    nulled = worst_case_sinr(w, h, np.array([[[3e-5], [0.0]]]), tx, params)[0, 0, 0]
    assert nulled == 0.0


def test_rate_by_hand() -> None:
    np.testing.assert_allclose(
        rate_bps(np.array([0.0, 1.0, 3.0, 15.0]), PARAMS), [0.0, 10e6, 20e6, 40e6], rtol=1e-15
    )
    with pytest.raises(ValueError, match="sinr"):
        rate_bps(np.array([-1.0]), PARAMS)
    with pytest.raises(ValueError, match="sinr"):
        rate_bps(np.array([np.nan]), PARAMS)


def test_bad_inputs_are_refused() -> None:
    params, ue, uav, state, tx = _world(0, b=1, k=4, m=2)
    with pytest.raises(ValueError, match="uav_xy_m"):
        upa_response(ue, uav[..., :1], params)
    with pytest.raises(ValueError, match="NaN"):
        path_gain(np.full_like(ue, np.nan), uav, params)
    with pytest.raises(ValueError, match="worlds"):
        path_gain(np.concatenate([ue, ue]), uav, params)
    with pytest.raises(ValueError, match="transmitting"):
        beamformers(state.h_hat, tx.astype(int), params)
    with pytest.raises(ValueError, match="transmitting"):
        beamformers(state.h_hat, tx[:, :2], params)
    with pytest.raises(ValueError, match="h_hat"):
        beamformers(state.h_hat[..., :2], tx, params)
    with pytest.raises(ValueError, match="eps_abs"):
        worst_case_sinr(state.h_hat, state.h_hat, -state.eps_abs, tx, params)
    with pytest.raises(ValueError, match="association"):
        associated_beamformers(state.h_hat, tx, np.full((1, 4), 2), params)
    with pytest.raises(ValueError, match="zero link"):
        beamformers(np.zeros_like(state.h_hat), tx, params)
    with pytest.raises(ValueError, match="fading"):
        channel_vectors(ue, uav, np.zeros((1, 4, 2, 3)), params)
    with pytest.raises(ValueError, match="uav_xy_true_m"):
        draw_channel_state(params, ue, uav, uav[:, :1], np.random.default_rng(0))
    with pytest.raises(ValueError, match="shape"):
        draw_fading(np.random.default_rng(0), (1, 0, 2), params)
    with pytest.raises(ValueError, match="eps_abs"):
        ChannelState(state.h_hat, state.h_true, state.eps_abs[..., :1])


@given(st.integers(0, 10_000))
def test_fewer_transmitters_raise_the_nominal_sinr_and_the_fixed_w_worst_case(seed: int) -> None:
    params, _, _, state, tx = _world(seed, b=2, k=6, m=2)
    everyone = np.ones_like(tx)
    w_all = beamformers(state.h_hat, everyone, params)
    w_sub = beamformers(state.h_hat, tx, params)
    nominal_all = realised_sinr(w_all, state.h_hat, everyone, params)
    assert np.all(realised_sinr(w_sub, state.h_hat, tx, params) >= nominal_all * (1 - 1e-9))
    wc_all = worst_case_sinr(w_all, state.h_hat, state.eps_abs, everyone, params)
    assert np.all(worst_case_sinr(w_all, state.h_hat, state.eps_abs, tx, params) >= wc_all * (1 - 1e-12))


# --- the channel built from randoms drawn ahead, and the fused SINR of a slot ----------------------


@pytest.mark.parametrize("offset_m", [0.0, 12.5])
def test_channels_from_randoms_drawn_ahead_are_the_drawn_channels(offset_m: float) -> None:
    params = _params(6, 3)
    rng = np.random.default_rng(31)
    ue, est = draw_positions(rng, 3, params)
    true = est + offset_m
    drawn = draw_channel_state(params, ue, est, true, np.random.default_rng(5))
    rng = np.random.default_rng(5)
    draws = draw_channel_randoms(rng, (3, 6, 3), params)
    built = channel_state_from_draws(params, ue, est, true, draws)
    for name in ("h_hat", "h_true", "eps_abs"):
        np.testing.assert_array_equal(getattr(built, name), getattr(drawn, name))
    # The same stream afterwards: draw_channel_state took exactly these randoms.
    rng_after = np.random.default_rng(5)
    draw_channel_state(params, ue, est, true, rng_after)
    assert rng.uniform() == rng_after.uniform()


def test_channel_draws_are_checked() -> None:
    params = _params(4, 2)
    ue, uav = draw_positions(np.random.default_rng(0), 1, params)
    good = draw_channel_randoms(np.random.default_rng(0), (1, 4, 2), params)
    with pytest.raises(ValueError, match="fading_normals"):
        ChannelDraws(good.fading_normals[..., :1], good.error_normals, good.error_uniforms)
    with pytest.raises(ValueError, match="error_uniforms"):
        ChannelDraws(good.fading_normals, good.error_normals, good.error_uniforms[0])
    with pytest.raises(ValueError, match="one shape"):
        ChannelDraws(good.fading_normals, good.error_normals[..., :2, :], good.error_uniforms)
    other = draw_channel_randoms(np.random.default_rng(0), (1, 4, 3), params)
    with pytest.raises(ValueError, match="draws"):
        channel_state_from_draws(params, ue, uav, uav, other)
    with pytest.raises(ValueError, match="shape"):
        draw_channel_randoms(np.random.default_rng(0), (1, 4), params)


def test_channel_state_layouts_are_its_arrays_rearranged() -> None:
    _, _, _, state, _ = _world(12, b=2, k=5, m=3)
    np.testing.assert_array_equal(state.h_hat_by_uav, np.moveaxis(state.h_hat, 1, -1))
    assert state.h_hat_by_uav.flags.c_contiguous
    np.testing.assert_array_equal(state.eps_by_uav, np.swapaxes(state.eps_abs, 1, 2))
    np.testing.assert_allclose(state.h_hat_norms, np.linalg.norm(state.h_hat, axis=-1), rtol=1e-14)
    # A state made by hand gets the same layouts, made when first read.
    by_hand = ChannelState(state.h_hat.copy(), state.h_true.copy(), state.eps_abs.copy())
    np.testing.assert_array_equal(by_hand.h_hat_by_uav, state.h_hat_by_uav)
    np.testing.assert_array_equal(by_hand.h_hat_norms, state.h_hat_norms)


@given(st.integers(0, 10_000), st.sampled_from(list(Beamformer)))
def test_the_sinr_pair_is_the_two_associated_sinrs(seed: int, beamformer: Beamformer) -> None:
    params, _, _, state, tx = _world(seed, b=3, k=6, m=3, beamformer=beamformer)
    assoc = np.random.default_rng(seed).integers(0, 3, size=(3, 6))
    w_own = associated_beamformers(state.h_hat, tx, assoc, params)
    worst, realised = associated_sinr_pair(state, tx, assoc, params)
    np.testing.assert_array_equal(
        worst, associated_sinr(w_own, state.h_hat, assoc, tx, params, eps_abs=state.eps_abs)
    )
    np.testing.assert_array_equal(realised, associated_sinr(w_own, state.h_true, assoc, tx, params))


def test_the_sinr_pair_refuses_bad_decisions() -> None:
    params, _, _, state, tx = _world(3, b=1, k=4, m=2)
    with pytest.raises(ValueError, match="association"):
        associated_sinr_pair(state, tx, np.full((1, 4), 2), params)
    with pytest.raises(ValueError, match="transmitting"):
        associated_sinr_pair(state, tx.astype(float), np.zeros((1, 4), np.int64), params)
    bad = ChannelState(state.h_hat, state.h_true, -state.eps_abs)
    with pytest.raises(ValueError, match="eps_abs"):
        associated_sinr_pair(bad, tx, np.zeros((1, 4), np.int64), params)
