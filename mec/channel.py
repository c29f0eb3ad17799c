"""The uplink of docs/model.md "Channel": Rician UPA channels, bounded CSI error, receive beamformers, SINR.

Shapes: B worlds, K UEs, M UAVs, A = antennas_x * antennas_y antennas. A channel array is (B, K, M, A):
entry [b, k, m] is UE k's channel to UAV m's array in world b. Every UE transmits at p_k,max on the one
shared band (Table I), so the interference at UAV m is the sum over all transmitting UEs' channels to m
(errata: h_{i,m}, not h_{i,j}).

Geometry (docs/model.md, the paper's eq. for the AoDs, implemented as written):
    sin(omega_bar) = H / d3,  cos(phi) = (y_m - y_k) / r,
with r the horizontal and d3 the 3-D distance. phi = arccos(.) lies in [0, pi], so sin(phi) = |x_m - x_k| / r
>= 0: the paper's azimuth does not tell a UE east of the UAV from its mirror image west of it. A UE
exactly below a UAV (r = 0) has no azimuth; it gets phi = 0, the limit of a UE approaching from due south.

The CSI error is relative (errata): ||dh|| <= eps_rel * ||h_hat||, drawn uniformly in that ball of the
2A-dimensional real space. Beamformers are unit norm, so the worst case over the error balls is exact:
    Gamma_wc = p max(|w^H h_hat_k| - eps_k, 0)^2 / (sum_{i != k, transmitting} p (|w^H h_hat_i| + eps_i)^2
                                                   + sigma^2).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mec.params import Beamformer, SystemParams
from mec.streams import WorldRngs, fill_normal, fill_uniform


def _check_xy(name: str, xy_m: NDArray, count: int | None = None) -> NDArray[np.float64]:
    a = np.asarray(xy_m, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] != 2 or (count is not None and a.shape[1] != count):
        want = f"(B, {count}, 2)" if count is not None else "(B, N, 2)"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} holds NaN or infinite values")
    return a


def _geometry(ue_xy_m: NDArray, uav_xy_m: NDArray, params: SystemParams) -> tuple[NDArray, ...]:
    """(dx, dy, r, d3), each (B, K, M): UAV minus UE offsets, horizontal and 3-D distances in metres."""
    ue = _check_xy("ue_xy_m", ue_xy_m)
    uav = _check_xy("uav_xy_m", uav_xy_m)
    if ue.shape[0] != uav.shape[0]:
        raise ValueError(f"ue_xy_m has {ue.shape[0]} worlds, uav_xy_m has {uav.shape[0]}")
    return _offsets(ue, uav, params)


def _offsets(ue: NDArray, uav: NDArray, params: SystemParams) -> tuple[NDArray, ...]:
    """_geometry of checked positions."""
    dx = uav[:, None, :, 0] - ue[:, :, None, 0]
    dy = uav[:, None, :, 1] - ue[:, :, None, 1]
    r2 = dx * dx + dy * dy
    r = np.sqrt(r2)
    d3 = np.sqrt(r2 + params.altitude_m**2)
    return dx, dy, r, d3


def _axis_phasors(phase_step: NDArray, count: int) -> NDArray[np.complex128]:
    """exp(j n phase_step) for n = 0 .. count - 1: (..., count) from (...)."""
    out = np.empty((*phase_step.shape, count), dtype=np.complex128)
    out[..., 0] = 1.0
    if count > 1:
        phase = phase_step[..., None] * np.arange(1, count, dtype=np.float64)
        np.cos(phase, out=out.real[..., 1:])
        np.sin(phase, out=out.imag[..., 1:])
    return out


def _upa_from_geometry(dx: NDArray, dy: NDArray, r: NDArray, d3: NDArray, params: SystemParams) -> NDArray:
    ch = params.channel
    sin_elev = params.altitude_m / d3
    below = r == 0.0
    if below.any():
        safe_r = np.where(below, 1.0, r)
        cos_phi = np.where(below, 1.0, dy / safe_r)
        sin_phi = np.where(below, 0.0, np.abs(dx) / safe_r)
    else:  # the common case, without three selection passes
        cos_phi = dy / r
        sin_phi = np.abs(dx) / r
    # 2 pi b f_c / c with b = spacing * lambda and lambda = c / f_c (c the speed of light, errata).
    step = -2.0 * math.pi * ch.antenna_spacing_wavelengths * sin_elev
    along_x = _axis_phasors(step * cos_phi, ch.antennas_x)
    along_y = _axis_phasors(step * sin_phi, ch.antennas_y)
    # The Kronecker product along_x (x) along_y. Both start with exactly 1 + 0j, and (1 + 0j) z = z in
    # complex arithmetic, so the first row and column are copies and only the rest are products (one
    # per link for a 2 x 2 array instead of four, and no broadcast over axes of length 2).
    los = np.empty((*r.shape, ch.antennas_x, ch.antennas_y), dtype=np.complex128)
    los[..., 0, :] = along_y
    los[..., 1:, 0] = along_x[..., 1:]
    np.multiply(along_x[..., 1:, None], along_y[..., None, 1:], out=los[..., 1:, 1:])
    return los.reshape(*r.shape, ch.num_antennas)


def upa_response(ue_xy_m: NDArray, uav_xy_m: NDArray, params: SystemParams) -> NDArray[np.complex128]:
    """LoS steering vectors h^L: (B, K, M, A) complex, entries of modulus 1.

    ue_xy_m: (B, K, 2), uav_xy_m: (B, M, 2), metres. Element (a_x, a_y) (zero-based) sits at index
    a_x * antennas_y + a_y (the Kronecker product a_x-vector (x) a_y-vector of docs/model.md) and has phase
    -2 pi (b / lambda) sin(omega_bar) (a_x cos(phi) + a_y sin(phi)).
    """
    return _upa_from_geometry(*_geometry(ue_xy_m, uav_xy_m, params), params)


def _gain_from_distance(d3: NDArray, params: SystemParams) -> NDArray[np.float64]:
    # beta0 d^-beta as beta0 exp(-beta log d): the same number, without the slow general power.
    gain = np.log(d3)
    gain *= -params.channel.path_loss_exponent
    np.exp(gain, out=gain)
    gain *= params.channel.path_gain_ref
    return gain


def path_gain(ue_xy_m: NDArray, uav_xy_m: NDArray, params: SystemParams) -> NDArray[np.float64]:
    """Large-scale power gain beta0 * d3^-beta, linear: (B, K, M), d3 the 3-D UE-UAV distance."""
    return _gain_from_distance(_geometry(ue_xy_m, uav_xy_m, params)[3], params)


def _check_link_shape(shape: tuple[int, int, int]) -> None:
    if len(shape) != 3 or any(
        isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1 for n in shape
    ):
        raise ValueError(f"shape must be three positive integers (B, K, M), got {shape!r}")


def _fading_from_normals(real_imag: NDArray) -> NDArray[np.complex128]:
    """h^N from standard normals (..., A, 2) (real and imaginary parts side by side): (..., A) complex."""
    pairs = np.ascontiguousarray(real_imag, dtype=np.float64)
    return pairs.view(np.complex128)[..., 0] * math.sqrt(0.5)


def draw_fading(
    rng: np.random.Generator, shape: tuple[int, int, int], params: SystemParams
) -> NDArray[np.complex128]:
    """The NLoS part h^N ~ CN(0, I): (*shape, A) complex, shape = (B, K, M), unit variance per entry."""
    _check_link_shape(shape)
    return _fading_from_normals(rng.standard_normal((*shape, params.channel.num_antennas, 2)))


def channel_vectors(
    ue_xy_m: NDArray, uav_xy_m: NDArray, fading: NDArray, params: SystemParams
) -> NDArray[np.complex128]:
    """h = sqrt(beta0 d^-beta) (sqrt(s/(s+1)) h^L + sqrt(1/(s+1)) h^N): (B, K, M, A) complex.

    fading: h^N, (B, K, M, A), from draw_fading; s is the Rician factor.
    """
    geometry = _geometry(ue_xy_m, uav_xy_m, params)
    want = (*geometry[0].shape, params.channel.num_antennas)
    if np.shape(fading) != want:
        raise ValueError(f"fading must have shape {want}, got {np.shape(fading)}")
    return _channel_from_geometry(geometry, fading, params)


def _channel_from_geometry(
    geometry: tuple[NDArray, ...], fading: NDArray, params: SystemParams, *, fading_is_scratch: bool = False
) -> NDArray[np.complex128]:
    """h (B, K, M, A) from _geometry's arrays and h^N; fading_is_scratch: h^N's array may be written to."""
    dx, dy, r, d3 = geometry
    los = _upa_from_geometry(dx, dy, r, d3, params)
    s = params.channel.rician_factor
    amplitude = np.sqrt(_gain_from_distance(d3, params))[..., None]
    # A real factor per link scales the real and imaginary parts alike: done on the float pairs, which
    # gives the numbers of the complex product and skips its broadcast.
    los_pairs = _pairs(los)
    los_pairs *= amplitude * math.sqrt(s / (s + 1.0))
    nlos_scale = amplitude * math.sqrt(1.0 / (s + 1.0))
    if fading_is_scratch:
        fading_pairs = _pairs(fading)
        fading_pairs *= nlos_scale
        los += fading
    else:
        los += nlos_scale * fading
    return los


def _pairs(h: NDArray[np.complex128]) -> NDArray[np.float64]:
    """A C-contiguous complex (..., A) array as the float view (..., 2A) of its real and imaginary parts."""
    return h.view(np.float64)


def link_norms(h: NDArray[np.complex128]) -> NDArray[np.float64]:
    """||h|| over the antenna axis: (..., A) complex -> (...) real."""
    h = np.asarray(h, dtype=np.complex128)
    if h.flags.c_contiguous:
        pairs = h.view(np.float64)  # (..., 2A): real and imaginary parts side by side
        return np.sqrt(np.einsum("...a,...a->...", pairs, pairs))
    return np.sqrt(np.einsum("...a,...a->...", h.real, h.real) + np.einsum("...a,...a->...", h.imag, h.imag))


def draw_csi_error(rng: np.random.Generator, h_hat: NDArray, params: SystemParams) -> NDArray[np.complex128]:
    """CSI error dh, uniform in the ball ||dh|| <= eps_rel ||h_hat|| of each link: (B, K, M, A) complex.

    Uniform in the 2A-dimensional real ball: a uniformly random direction (a normalised Gaussian vector)
    times the radius eps_rel ||h_hat|| U^(1 / (2A)), U ~ U[0, 1].
    """
    h_hat = np.asarray(h_hat)
    a = params.channel.num_antennas
    if h_hat.ndim != 4 or h_hat.shape[-1] != a:
        raise ValueError(f"h_hat must be (B, K, M, A = {a}), got shape {h_hat.shape}")
    return _csi_error(rng, params.channel.csi_error_rel * link_norms(h_hat), a)


def _csi_error(rng: np.random.Generator, eps_abs: NDArray[np.float64], a: int) -> NDArray[np.complex128]:
    """Uniform draws in the balls of radii eps_abs (B, K, M) of C^a: (B, K, M, a)."""
    direction = rng.standard_normal((*eps_abs.shape, a, 2))
    return _csi_error_from_draws(eps_abs, direction, rng.uniform(size=eps_abs.shape))


def _csi_error_from_draws(
    eps_abs: NDArray[np.float64], direction: NDArray[np.float64], uniforms: NDArray[np.float64]
) -> NDArray[np.complex128]:
    """The errors of radii eps_abs (B, K, M) from normals (B, K, M, a, 2) and U[0, 1) draws (B, K, M)."""
    a = direction.shape[-2]
    direction = np.ascontiguousarray(direction, dtype=np.float64)
    length = np.einsum("...ac,...ac->...", direction, direction)
    np.sqrt(length, out=length)
    # A Gaussian vector is exactly 0 with probability 0; the guard keeps a freak draw from making a NaN.
    if not length.all():
        length[length == 0.0] = 1.0
    # U^(1/(2A)) with U = 1 - uniform[0, 1) in (0, 1], without the slow general power: for 2A a power of
    # two (A = 4: the eighth root) repeated square roots, each correctly rounded and 7x cheaper than a log
    # or an exp here, else exp(log(U) / (2A)). Worked in one array: radius, then radius / length.
    scale = np.subtract(1.0, uniforms)
    if (2 * a) & (2 * a - 1) == 0:
        for _ in range((2 * a).bit_length() - 1):
            np.sqrt(scale, out=scale)
    else:
        np.log(scale, out=scale)
        scale /= 2 * a
        np.exp(scale, out=scale)
    scale *= eps_abs
    scale /= length
    # The real scale times both parts of each component: the numbers of the complex product.
    return (direction * scale[..., None, None]).view(np.complex128)[..., 0]


@dataclass(frozen=True)
class ChannelDraws:
    """The random numbers of one slot's channels, apart from the arithmetic that turns them into channels.

    fading_normals: (B, K, M, A, 2) standard normals, the real and imaginary parts of sqrt(2) h^N;
    error_normals: (B, K, M, A, 2) standard normals, the CSI errors' directions before normalising;
    error_uniforms: (B, K, M) in [0, 1), which set the errors' radii. draw_channel_randoms draws them in
    the order draw_channel_state does, so that channel_state_from_draws gives the same numbers: drawing
    them ahead (even in another thread) while the last slot is still being evaluated changes nothing.
    """

    fading_normals: NDArray[np.float64]
    error_normals: NDArray[np.float64]
    error_uniforms: NDArray[np.float64]

    def __post_init__(self) -> None:
        shape = np.shape(self.error_uniforms)
        if len(shape) != 3:
            raise ValueError(f"ChannelDraws.error_uniforms must be (B, K, M), got shape {shape}")
        for name in ("fading_normals", "error_normals"):
            got = np.shape(getattr(self, name))
            if len(got) != 5 or got[:3] != shape or got[4] != 2:
                raise ValueError(f"ChannelDraws.{name} must be (B, K, M, A, 2) with (B, K, M) = {shape}, got {got}")
        if np.shape(self.fading_normals) != np.shape(self.error_normals):
            raise ValueError(
                f"ChannelDraws.fading_normals {np.shape(self.fading_normals)} and error_normals "
                f"{np.shape(self.error_normals)} must have one shape"
            )


def draw_channel_randoms(rng: WorldRngs, shape: tuple[int, int, int], params: SystemParams) -> ChannelDraws:
    """One slot's channel randoms for links of shape (B, K, M): fading, then the errors' directions and radii.

    rng: world i's own generator for each world, or one for all (mec.streams); world i draws its K M A 2
    fading normals, its K M A 2 direction normals and its K M radius uniforms, in that order.
    """
    _check_link_shape(shape)
    a = params.channel.num_antennas
    fading = fill_normal(rng, np.empty((*shape, a, 2)))
    direction = fill_normal(rng, np.empty((*shape, a, 2)))
    return ChannelDraws(fading, direction, fill_uniform(rng, np.empty(shape)))


@dataclass(frozen=True)
class ChannelState:
    """The channels of one slot. h_hat, h_true: (B, K, M, A) complex; eps_abs: (B, K, M) real.

    h_hat is the estimated CSI, from the estimated UAV positions; h_true the realised channel (the same
    fading, the true UAV positions, plus the drawn CSI error); eps_abs = eps_rel ||h_hat||, the error
    radius the robust design plans for. The arrays are read, never written: the per-UAV layouts below
    are made from them once, by whoever needs them first (the core's worker thread, for the core).
    """

    h_hat: NDArray[np.complex128]
    h_true: NDArray[np.complex128]
    eps_abs: NDArray[np.float64]

    def __post_init__(self) -> None:
        shape = np.shape(self.h_hat)
        if len(shape) != 4:
            raise ValueError(f"ChannelState.h_hat must be (B, K, M, A), got shape {shape}")
        if np.shape(self.h_true) != shape:
            raise ValueError(
                f"ChannelState.h_true must have the shape of h_hat {shape}, got {np.shape(self.h_true)}"
            )
        if np.shape(self.eps_abs) != shape[:3]:
            raise ValueError(
                f"ChannelState.eps_abs must be (B, K, M) = {shape[:3]}, got {np.shape(self.eps_abs)}"
            )

    @functools.cached_property
    def h_hat_by_uav(self) -> NDArray[np.complex128]:
        """h_hat laid out (B, M, A, K), C-contiguous: column k of [b, m] is h_hat_k,m."""
        return _by_uav(self.h_hat)

    @functools.cached_property
    def h_hat_norms(self) -> NDArray[np.float64]:
        """||h_hat|| of every link: (B, K, M)."""
        return link_norms(self.h_hat)

    @functools.cached_property
    def eps_by_uav(self) -> NDArray[np.float64]:
        """eps_abs laid out (B, M, K), C-contiguous: row [b, m] holds every UE's error radius at UAV m."""
        return np.ascontiguousarray(np.swapaxes(self.eps_abs, 1, 2), dtype=np.float64)


@dataclass(frozen=True)
class EstimatedCsi:
    """What a planner knows of a slot's channels: ChannelState's h_hat (B, K, M, A) and eps_abs (B, K, M),
    without the realised channel."""

    h_hat: NDArray[np.complex128]
    eps_abs: NDArray[np.float64]


def _by_uav(h_hat: NDArray) -> NDArray[np.complex128]:
    """(B, K, M, A) -> (B, M, A, K), C-contiguous: column k of [b, m] is h_hat_k,m (matmul is 2x faster on it)."""
    return np.ascontiguousarray(np.moveaxis(h_hat, 1, -1))


def draw_channel_state(
    params: SystemParams,
    ue_xy_m: NDArray,
    uav_xy_est_m: NDArray,
    uav_xy_true_m: NDArray,
    rng: np.random.Generator,
) -> ChannelState:
    """Draw one slot's channels: fading first, then the CSI error (that order fixes the random stream).

    ue_xy_m: (B, K, 2); uav_xy_est_m, uav_xy_true_m: (B, M, 2), metres. With the estimate equal to the
    truth, h_true = h_hat + dh exactly; with them apart, the error h_true - h_hat also holds the physical
    difference of the two geometries and may leave the planned ball.
    """
    ue, est, true = _check_positions(params, ue_xy_m, uav_xy_est_m, uav_xy_true_m)
    draws = draw_channel_randoms(rng, (ue.shape[0], params.num_ues, params.num_uavs), params)
    return _channel_state(params, ue, est, true, draws)


def channel_state_from_draws(
    params: SystemParams,
    ue_xy_m: NDArray,
    uav_xy_est_m: NDArray,
    uav_xy_true_m: NDArray,
    draws: ChannelDraws,
) -> ChannelState:
    """draw_channel_state with the randoms already drawn (by draw_channel_randoms): the same channels."""
    ue, est, true = _check_positions(params, ue_xy_m, uav_xy_est_m, uav_xy_true_m)
    want = (ue.shape[0], params.num_ues, params.num_uavs, params.channel.num_antennas, 2)
    if not isinstance(draws, ChannelDraws) or np.shape(draws.fading_normals) != want:
        got = np.shape(draws.fading_normals) if isinstance(draws, ChannelDraws) else type(draws).__name__
        raise ValueError(f"draws must be ChannelDraws of (B, K, M, A, 2) = {want}, got {got}")
    return _channel_state(params, ue, est, true, draws)


def _check_positions(
    params: SystemParams, ue_xy_m: NDArray, uav_xy_est_m: NDArray, uav_xy_true_m: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    ue = _check_xy("ue_xy_m", ue_xy_m, params.num_ues)
    est = _check_xy("uav_xy_est_m", uav_xy_est_m, params.num_uavs)
    true = _check_xy("uav_xy_true_m", uav_xy_true_m, params.num_uavs)
    if not ue.shape[0] == est.shape[0] == true.shape[0]:
        raise ValueError(
            f"ue_xy_m, uav_xy_est_m, uav_xy_true_m have {ue.shape[0]}, {est.shape[0]}, {true.shape[0]} worlds"
        )
    return ue, est, true


def _channel_state(
    params: SystemParams, ue: NDArray, est: NDArray, true: NDArray, draws: ChannelDraws
) -> ChannelState:
    fading = _fading_from_normals(draws.fading_normals)  # a new array: the last use may write to it
    if np.array_equal(est, true):
        h_hat = _channel_from_geometry(_offsets(ue, est, params), fading, params, fading_is_scratch=True)
        h_physical = h_hat
    else:
        h_hat = _channel_from_geometry(_offsets(ue, est, params), fading, params)
        h_physical = _channel_from_geometry(_offsets(ue, true, params), fading, params, fading_is_scratch=True)
    norms = link_norms(h_hat)
    eps_abs = params.channel.csi_error_rel * norms
    h_true = _csi_error_from_draws(eps_abs, draws.error_normals, draws.error_uniforms)
    h_true += h_physical  # h_physical + dh, in dh's array
    state = ChannelState(h_hat=h_hat, h_true=h_true, eps_abs=eps_abs)
    state.__dict__["h_hat_norms"] = norms  # h_hat_norms' cache (functools.cached_property keeps it there)
    return state


def _check_transmitting(transmitting: NDArray, b: int, k: int) -> NDArray[np.bool_]:
    tx = np.asarray(transmitting)
    if tx.shape != (b, k) or tx.dtype != np.bool_:
        raise ValueError(f"transmitting must be a bool array of shape {(b, k)}, got {tx.dtype} {tx.shape}")
    return tx


def _check_channel(name: str, h: NDArray, params: SystemParams) -> NDArray[np.complex128]:
    h = np.asarray(h)
    if h.ndim != 4 or h.shape[-1] != params.channel.num_antennas:
        raise ValueError(f"{name} must be (B, K, M, A = {params.channel.num_antennas}), got shape {h.shape}")
    return h


def _beamformer_directions(h_cols: NDArray, tx: NDArray, params: SystemParams) -> NDArray[np.complex128]:
    """Unnormalised beamformers laid out (B, M, A, K) from h_hat laid out so (_by_uav): column k of [b, m]
    is parallel to w_k,m. MRC returns h_cols itself (read it, do not write to it)."""
    if params.channel.beamformer is Beamformer.MRC:
        return h_cols
    ch = params.channel
    # R / sigma^2 keeps the matrix near the identity's scale instead of ~1e-12 W.
    weighted = h_cols * np.sqrt((ch.ue_tx_power_w / ch.noise_power_w) * tx)[:, None, None, :]
    # weighted @ weighted^H with the conjugate made in its own layout: BLAS reads the transpose as is.
    cov = np.matmul(weighted, np.swapaxes(np.conj(weighted), -1, -2))
    cov += np.eye(h_cols.shape[2])
    # One batched inversion of each (world, UAV)'s A x A matrix, then a matrix product for the K
    # right-hand sides: for A = 4 it is twice as fast as numpy's solve with K right-hand sides, and
    # I + SNR H H^H is Hermitian positive definite with a condition number ~1e5, far from trouble.
    return np.matmul(np.linalg.inv(cov), h_cols)


def _unit(x: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """x / ||x|| over the last axis; a zero vector is refused (it has no direction)."""
    norm = link_norms(x)
    if not (norm > 0.0).all():
        raise ValueError("h_hat has a zero link (||h_hat|| = 0): no beamformer can point at it")
    return x * (1.0 / norm)[..., None]


def beamformers(h_hat: NDArray, transmitting: NDArray, params: SystemParams) -> NDArray[np.complex128]:
    """Unit-norm receive beamformers w (B, K, M, A) computed on the estimated CSI h_hat (B, K, M, A).

    MMSE (default): w_k,m ∝ R_m^-1 h_hat_k,m with R_m = sum over transmitting i of p h_i,m h_i,m^H +
    sigma^2 I, one batched inversion per (world, UAV). It maximises the nominal SINR of every k,
    transmitting or not (for a transmitting k, R_m^-1 h_k is parallel to R_{m,-k}^-1 h_k).
    MRC (params.channel.beamformer is Beamformer.MRC): w = h_hat / ||h_hat||.
    transmitting: (B, K) bool, the UEs that send this slot.
    """
    h_hat = _check_channel("h_hat", h_hat, params)
    tx = _check_transmitting(transmitting, h_hat.shape[0], h_hat.shape[1])
    directions = _beamformer_directions(_by_uav(h_hat), tx, params)
    return _unit(np.ascontiguousarray(np.transpose(directions, (0, 3, 1, 2))))


def _check_association(association: NDArray, b: int, k: int, m: int) -> NDArray[np.int64]:
    assoc = np.asarray(association)
    if assoc.shape != (b, k) or not np.issubdtype(assoc.dtype, np.integer):
        raise ValueError(
            f"association must be an integer array of shape {(b, k)}, got {assoc.dtype} {assoc.shape}"
        )
    if assoc.size and (assoc.min() < 0 or assoc.max() >= m):
        raise ValueError(f"association must lie in [0, M = {m})")
    return assoc


def associated_beamformers(
    h_hat: NDArray, transmitting: NDArray, association: NDArray, params: SystemParams
) -> NDArray[np.complex128]:
    """w_k,m_k of beamformers() at each UE's associated UAV m_k = association[b, k]: (B, K, A).

    The columns of beamformers()' inversion at the associated UAVs (_own_directions), unit-normed the
    same way: beamformers()' numbers there.
    """
    h_hat = _check_channel("h_hat", h_hat, params)
    b, k, m, _ = h_hat.shape
    tx = _check_transmitting(transmitting, b, k)
    assoc = _check_association(association, b, k, m)
    return _unit(_own_directions(h_hat, _by_uav(h_hat), tx, assoc, params))


def _own_directions(
    h_hat: NDArray, h_cols: NDArray, tx: NDArray, assoc: NDArray, params: SystemParams
) -> NDArray[np.complex128]:
    """Unnormalised beamformers (B, K, A) of each UE at its own UAV: R_m_k^-1 h_hat_k,m_k (MMSE) or
    h_hat_k,m_k (MRC), from h_hat (B, K, M, A) and its per-UAV layout h_cols (B, M, A, K).

    The columns of beamformers()' inversion, picked. Solving for the associated columns only (a Cholesky
    factor of each R and two triangular solves vectorised across the batch) was tried: at B = 256 it is
    2.8 ms a slot against 3.6 ms, but at the batch sizes training uses (n_envs 1 to 8) its ~40 array
    operations cost 118 us against 58 us at B = 1 and 141 against 84 at B = 4 (2-core development
    machine), and one path for every batch size keeps a world's numbers independent of its batch.
    """
    b, k, m, a = h_hat.shape
    directions = _beamformer_directions(h_cols, tx, params)  # (B, M, A, K)
    # Column k of block (b, m_k): element [b, m_k, a, k] of directions, for every a.
    own_uav = np.arange(b)[:, None] * m + assoc
    picks = (own_uav * (a * k) + np.arange(k))[..., None] + k * np.arange(a)
    return directions.reshape(-1).take(picks)


def _sinr(
    gains: NDArray,
    eps_own: NDArray | None,
    eps_other: NDArray | None,
    others: NDArray,
    params: SystemParams,
) -> NDArray[np.float64]:
    """SINR (..., K) of row k from |w_k^H h_i| (..., K, K) [k, i], over the interferers `others` (..., K, K).

    eps_own (..., K): the radius of k's own link; eps_other (broadcasting to gains): the radius of i's
    link at k's UAV. None for both: no error terms.
    """
    ch = params.channel
    own = np.diagonal(gains, axis1=-2, axis2=-1)
    if eps_own is None:
        signal_amp, interferer_amp = own, gains
    else:
        signal_amp = np.maximum(own - eps_own, 0.0)
        interferer_amp = gains + eps_other
    # Masked by a product, not a selection: the same terms (a gain is finite and >= 0, so x * 0 = +0).
    power = interferer_amp * interferer_amp
    power *= others
    interference = ch.ue_tx_power_w * power.sum(axis=-1)
    return ch.ue_tx_power_w * signal_amp * signal_amp / (interference + ch.noise_power_w)


def _realised_sinr(
    products: NDArray[np.complex128], others: NDArray, params: SystemParams
) -> NDArray[np.float64]:
    """_sinr without error terms from the products w_k^H h_i (B, K, K), through their squared magnitudes,
    which skips a hypot and a square root per entry (as fast as np.abs at B = 1 to 8, 17 % faster at 256)."""
    return _sinr_without_error(_squared_magnitudes(products), others, params)


def _sinr_without_error(power: NDArray, others: NDArray, params: SystemParams) -> NDArray[np.float64]:
    """SINR (..., K) of row k from |w_k^H h_i|^2 (..., K, K) [k, i] (no error terms), over `others`."""
    ch = params.channel
    signal = np.diagonal(power, axis1=-2, axis2=-1)
    interference = ch.ue_tx_power_w * (power * others).sum(axis=-1)
    return ch.ue_tx_power_w * signal / (interference + ch.noise_power_w)


def _squared_magnitudes(z: NDArray[np.complex128]) -> NDArray[np.float64]:
    """|z|^2 as re^2 + im^2: twice as fast as squaring np.abs (a hypot) and without its square root."""
    power = np.square(z.real)
    power += np.square(z.imag)
    return power


def _interferers(tx: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """(B, 1, K, K) mask [b, 0, k, i]: i transmits and i != k."""
    return tx[:, None, None, :] & _off_diagonal(tx.shape[1])


@functools.cache
def _off_diagonal(k: int) -> NDArray[np.bool_]:
    """(K, K) True off the diagonal, made once and never written to."""
    mask = ~np.eye(k, dtype=bool)
    mask.flags.writeable = False
    return mask


def _check_w_and_eps(
    w: NDArray, h: NDArray, eps_abs: NDArray | None, w_shape: tuple
) -> tuple[NDArray, NDArray | None]:
    w = np.asarray(w)
    if w.shape != w_shape:
        raise ValueError(f"w must have shape {w_shape}, got {w.shape}")
    if eps_abs is None:
        return w, None
    return w, _check_eps(eps_abs, h.shape[:3])


def _check_eps(eps_abs: NDArray, shape: tuple[int, ...]) -> NDArray[np.float64]:
    eps = np.asarray(eps_abs, dtype=np.float64)
    # One pass: NaN fails both comparisons, +inf the second.
    if eps.shape != shape or not ((eps >= 0.0) & (eps < np.inf)).all():
        raise ValueError(f"eps_abs must be finite, >= 0, of shape {shape}, got shape {eps.shape}")
    return eps


def _full_sinr(
    w: NDArray, h: NDArray, eps_abs: NDArray | None, transmitting: NDArray, params: SystemParams
) -> NDArray:
    h = _check_channel("h", h, params)
    w, eps = _check_w_and_eps(w, h, eps_abs, h.shape)
    tx = _check_transmitting(transmitting, h.shape[0], h.shape[1])
    gains = np.abs(np.matmul(np.conj(np.moveaxis(w, 2, 1)), np.moveaxis(h, 1, -1)))  # (B, M, K, K) [k, i]
    eps_m = None if eps is None else np.swapaxes(eps, 1, 2)  # (B, M, K)
    eps_other = None if eps_m is None else eps_m[:, :, None, :]
    return np.swapaxes(_sinr(gains, eps_m, eps_other, _interferers(tx), params), 1, 2)


def worst_case_sinr(
    w: NDArray, h_hat: NDArray, eps_abs: NDArray, transmitting: NDArray, params: SystemParams
) -> NDArray[np.float64]:
    """Exact worst-case SINR over the error balls: (B, K, M), linear (see the module docstring).

    w, h_hat: (B, K, M, A); eps_abs: (B, K, M) absolute error radii; transmitting: (B, K) bool. Entry
    [b, k, m] is UE k's SINR at UAV m with beamformer w_k,m against every transmitting i != k.
    """
    return _full_sinr(w, h_hat, eps_abs, transmitting, params)


def realised_sinr(w: NDArray, h: NDArray, transmitting: NDArray, params: SystemParams) -> NDArray[np.float64]:
    """SINR (B, K, M) with beamformers w over the channel h (B, K, M, A) as given, no error terms."""
    return _full_sinr(w, h, None, transmitting, params)


def associated_sinr(
    w_own: NDArray,
    h: NDArray,
    association: NDArray,
    transmitting: NDArray,
    params: SystemParams,
    eps_abs: NDArray | None = None,
) -> NDArray[np.float64]:
    """SINR (B, K) of each UE at its associated UAV, computed there only (the rest is never formed).

    w_own: (B, K, A) from associated_beamformers; h: (B, K, M, A); association: (B, K) int. With eps_abs
    (B, K, M) it is worst_case_sinr at [b, k, association[b, k]]; without, realised_sinr there.
    """
    h = _check_channel("h", h, params)
    b, k, m, a = h.shape
    w, eps = _check_w_and_eps(w_own, h, eps_abs, (b, k, a))
    tx = _check_transmitting(transmitting, b, k)
    assoc = _check_association(association, b, k, m)
    products = _associated_products(_placed_conjugates(w, assoc, m), h)
    others = _interferers(tx)[:, 0]
    if eps is None:
        return _realised_sinr(products, others, params)
    eps_own, eps_other = _radii_at_association(eps, assoc)
    return _sinr(np.abs(products), eps_own, eps_other, others, params)


def associated_sinr_pair(
    channel: ChannelState, transmitting: NDArray, association: NDArray, params: SystemParams
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(worst-case SINR, realised SINR), each (B, K), of every UE at its associated UAV.

    The beamformers are associated_beamformers(channel.h_hat, transmitting, association); the worst
    case is associated_sinr on h_hat with eps_abs, the realised one associated_sinr on h_true. The same
    numbers as those calls, with the checks and the beamformers' layout done once.
    """
    h_hat = _check_channel("channel.h_hat", channel.h_hat, params)
    b, k, m, _ = h_hat.shape
    h_true = np.asarray(channel.h_true)
    _check_eps(channel.eps_abs, h_hat.shape[:3])
    tx = _check_transmitting(transmitting, b, k)
    assoc = _check_association(association, b, k, m)
    w = _unit(_own_directions(h_hat, channel.h_hat_by_uav, tx, assoc, params))
    # Flat row of each UE's (world, UAV) in the (B M) per-UAV layouts.
    own_uav = np.arange(b)[:, None] * m + assoc
    placed = _placed_conjugates(w, assoc, m)
    others = _interferers(tx)[:, 0]
    eps_other = channel.eps_by_uav.reshape(b * m, k).take(own_uav.ravel(), axis=0).reshape(b, k, k)
    eps_own = np.diagonal(eps_other, axis1=1, axis2=2)
    worst = _sinr(np.abs(_associated_products(placed, h_hat)), eps_own, eps_other, others, params)
    realised = _realised_sinr(_associated_products(placed, h_true), others, params)
    return worst, realised


def _placed_conjugates(w: NDArray, assoc: NDArray, m: int) -> NDArray[np.complex128]:
    """(B, K, M A): row k holds conj(w_k) in the block of its UAV and zeros elsewhere."""
    b, k, a = w.shape
    placed = np.zeros((b, k, m * a), dtype=np.complex128)
    # Flat position of element a of row (b, k)'s block m_k.
    at = ((np.arange(b * k).reshape(b, k) * m + assoc) * a)[..., None] + np.arange(a)
    placed.reshape(-1)[at] = np.conj(w)
    return placed


def _associated_products(placed: NDArray, h: NDArray) -> NDArray[np.complex128]:
    """w_k^H h_i,m_k (B, K, K) [b, k, i] from _placed_conjugates' rows and h (B, K, M, A).

    All (k, i) of a world as ONE (K x MA) (MA x K) product: h reshaped (K, MA) holds every UE's channel
    to every UAV. B products of 20 x 20 x 20 beat B K products of 20 x 4 x 1 and need no gather of h.
    """
    b, k, m, a = h.shape
    h_flat = np.ascontiguousarray(h).reshape(b, k, m * a)
    return np.matmul(placed, np.swapaxes(h_flat, 1, 2))


def _radii_at_association(eps: NDArray, assoc: NDArray) -> tuple[NDArray, NDArray]:
    """(eps_own (B, K): eps_k,m_k; eps_other (B, K, K): [b, k, i] = eps_i,m_k)."""
    b, k = assoc.shape
    eps_other = np.swapaxes(eps, 1, 2)[np.arange(b)[:, None], assoc]
    return eps_other[:, np.arange(k), np.arange(k)], eps_other


def rate_bps(sinr: NDArray, params: SystemParams) -> NDArray[np.float64]:
    """Shannon rate B log2(1 + SINR) in bit/s, same shape as sinr (linear, >= 0)."""
    s = np.asarray(sinr, dtype=np.float64)
    if not (s >= 0).all():  # NaN fails the comparison too
        raise ValueError("sinr must be >= 0 and not NaN (it is a linear power ratio)")
    return params.channel.bandwidth_hz * np.log2(1.0 + s)
