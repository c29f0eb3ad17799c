"""Policy heads over the [0, 1]^n action boxes: Beta (b-MAPPO) and Gaussian (Pure-MAPPO).

Beta: per action dimension alpha, beta = softplus(.) + 1 in the plain form, so both exceed 1 and the density is
unimodal and vanishes at the box's edges, or softplus(s .) + c with a BetaShape (below 1, c lets the density rise
to an edge); samples lie in [0, 1] and need no clipping. A stored action may round to exactly 0 or 1 in float32
(often, for a concentration well below 1), where the Beta's log-density is infinite, so actions are clamped
``BETA_EDGE`` inside the support before log-probabilities are taken, at rollout and update time alike.

Gaussian: a state-dependent mean and a learned, state-independent log standard deviation. Its samples
are not bounded; the environment clips them into the box (and counts it), which is the boundary effect
the paper's Beta policy removes. Log-probabilities are of the unclipped sample.

The heads' ``mode`` is their per-component mean, the Beta's alpha / (alpha + beta) and the Gaussian's mean:
the ``--action mean`` of rl.policy_action (its name is the MAPPO reference's). The deterministic decision
(``--action decision``, rl.decision) is built from median, mode and argmax_probabilities below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import ClassVar

import numpy as np
import torch
from scipy import special
from torch import nn
from torch.distributions import Beta, Categorical, Distribution, Independent, Normal

#: How far inside (0, 1) stored Beta actions are clamped before their log-probability is taken.
BETA_EDGE = 1e-6


class PolicyDistribution(Enum):
    """The action distribution of an actor."""

    BETA = "beta"
    GAUSSIAN = "gaussian"


@dataclass(frozen=True)
class BetaShape:
    """How a network's raw outputs (r_alpha, r_beta) become a Beta's concentrations:
    alpha = softplus(raw_scale * r_alpha) + min_concentration, and beta the same.

    raw_scale multiplies the outputs before the softplus. The output layers start with gain 0.01 and zero bias,
    so the initial policy hardly depends on it (alpha = beta = ln 2 + min_concentration within a few hundredths
    at a scale of 5); what it changes is how far one optimiser step moves the Beta: a unit of raw output moves a
    plain Beta's mean by about 0.15 where it moves a Gaussian's by 1 (docs/results.md, "The advantages' noise"),
    and under Adam, whose steps do not grow with the gradient, a scale s moves it about s times as far.

    min_concentration is the least alpha and beta can be. At 1 (the plain softplus + 1 of Chou et al.'s Beta
    policy) the density is unimodal and vanishes at both edges, so the policy can come near an edge of the box
    but never put its mass there; below 1 the density may rise to an edge (J-shaped, or U-shaped with both
    below 1), which lets it choose "wholly local" or "a full share" the way a clipped Gaussian's atom at the
    edge does (docs/results.md, "b-MAPPO against Pure-MAPPO").
    """

    raw_scale: float
    min_concentration: float

    def __post_init__(self) -> None:
        for name in ("raw_scale", "min_concentration"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < math.inf:
                raise ValueError(f"BetaShape.{name} = {value!r}: must be a finite number > 0")

    def distribution(self, raw_alpha: torch.Tensor, raw_beta: torch.Tensor, validate_args: bool | None = None) -> Beta:
        """The Beta of raw outputs (broadcast elementwise)."""
        softplus = nn.functional.softplus
        if self.raw_scale != 1.0:
            raw_alpha, raw_beta = self.raw_scale * raw_alpha, self.raw_scale * raw_beta
        floor = self.min_concentration
        return Beta(softplus(raw_alpha) + floor, softplus(raw_beta) + floor, validate_args=validate_args)


#: The Beta of the paper's b-MAPPO as the MAPPO-with-Beta references write it: softplus + 1, unscaled.
PLAIN_BETA = BetaShape(raw_scale=1.0, min_concentration=1.0)


class BetaHead(nn.Module):
    """Linear layer -> (alpha, beta) per action dimension, by a BetaShape (the plain softplus + 1 by default)."""

    def __init__(self, hidden_dim: int, action_dim: int, shape: BetaShape = PLAIN_BETA) -> None:
        super().__init__()
        if not isinstance(shape, BetaShape):
            raise ValueError(f"shape = {shape!r}: must be a BetaShape")
        self.linear = nn.Linear(hidden_dim, 2 * action_dim)
        self.action_dim = action_dim
        self.shape = shape

    def forward(self, features: torch.Tensor) -> Distribution:
        raw = self.linear(features)
        return Independent(self.shape.distribution(raw[..., : self.action_dim], raw[..., self.action_dim :]), 1)

    @staticmethod
    def prepare(actions: torch.Tensor) -> torch.Tensor:
        """Actions as the log-probability sees them: clamped inside the support."""
        return actions.clamp(BETA_EDGE, 1.0 - BETA_EDGE)

    @staticmethod
    def mode(dist: Distribution) -> torch.Tensor:
        return dist.mean


class GaussianHead(nn.Module):
    """Linear layer -> mean; a learned log-std per action dimension (state-independent)."""

    def __init__(self, hidden_dim: int, action_dim: int, init_std: float) -> None:
        super().__init__()
        if not init_std > 0:
            raise ValueError(f"init_std = {init_std!r}: must be > 0")
        self.linear = nn.Linear(hidden_dim, action_dim)
        self.log_std = nn.Parameter(torch.full((action_dim,), math.log(init_std)))

    def forward(self, features: torch.Tensor) -> Distribution:
        mean = self.linear(features)
        return Independent(Normal(mean, self.log_std.exp().expand_as(mean)), 1)

    @staticmethod
    def prepare(actions: torch.Tensor) -> torch.Tensor:
        return actions

    @staticmethod
    def mode(dist: Distribution) -> torch.Tensor:
        return dist.mean


def beta_median(concentration1: torch.Tensor, concentration0: torch.Tensor) -> torch.Tensor:
    """The median of Beta(alpha = concentration1, beta = concentration0), elementwise (broadcast).

    Neither torch nor the Beta has it in closed form; it is the root of I_x(alpha, beta) = 1/2, the
    regularised incomplete beta function, which scipy.special.betaincinv inverts to float64 accuracy. Computed
    on the CPU in float64, returned in concentration1's dtype and device, without a gradient (what it serves
    is a deterministic action). Why a median rather than the mean: rho = max(rho_hat, 0) is a monotone map
    of the action, so the median action decodes to the median decision (the mean does not: a Beta whose mass
    lies mostly below the local threshold can have its mean above it).
    """
    a, b = (t.detach().to("cpu", torch.float64).numpy() for t in (concentration1, concentration0))
    if not (np.all(a > 0) and np.all(b > 0)):  # NaN fails too
        raise ValueError("beta_median: every concentration must be > 0 (and not NaN)")
    median = special.betaincinv(a, b, 0.5)
    return torch.from_numpy(np.asarray(median)).to(dtype=concentration1.dtype, device=concentration1.device)


def median(dist: Beta | Normal) -> torch.Tensor:
    """The median of each of a Beta's or a Normal's components: beta_median, or the Normal's mean. For a
    Normal whose draws the environment clips into [0, 1], clip(median) is the median of the clipped draw."""
    if isinstance(dist, Beta):
        return beta_median(dist.concentration1, dist.concentration0)
    if isinstance(dist, Normal):
        return dist.mean
    raise ValueError(f"median: a Beta or a Normal, got {type(dist).__name__}")


#: Equal cells of [0, 1] over which argmax_probabilities integrates (midpoint rule); its tests hold it to Monte
#: Carlo counts within 4 standard errors. 1024 cells resolve a Beta whose standard deviation is 0.01 (alpha +
#: beta near 2,500) with 10 cells per standard deviation.
QUADRATURE_CELLS = 1024
#: Batch rows integrated at once: (rows, M, cells) float64 arrays of some 40 MB at M = 5.
_QUADRATURE_ROWS = 1024


def _edge_cell_factor(concentration: torch.Tensor) -> torch.Tensor:
    """The edge cell's exact mass over its midpoint rule's for the density x^(c - 1) near its edge (c < 1),
    1 from c = 1 up (_clipped_cells)."""
    c = concentration.clamp(max=1.0)
    return torch.exp2(c - 1.0) / c


def _clipped_cells(dist: Beta | Normal, cells: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The law of clip(X, 0, 1) on `cells` equal cells of (0, 1), float64, each (..., cells) or (...):
    (mass of each cell, CDF at each cell's midpoint, the atom at 0, the atom at 1).

    A Beta has no atoms; its cells' masses are the midpoint rule's, normalised to sum to 1 (the CDF at a
    midpoint is the masses below it plus half its own). A Normal's masses are differences of its exact CDF,
    which the clipping turns into atoms at 0 and 1 (what the environment does with its draws)."""
    edges = torch.linspace(0.0, 1.0, cells + 1, dtype=torch.float64)
    mid = 0.5 * (edges[1:] + edges[:-1])
    if isinstance(dist, Beta):
        a, b = (t.detach().to(torch.float64)[..., None] for t in (dist.concentration1, dist.concentration0))
        # The log-density up to its constant, which the normalisation removes (Beta.log_prob's lgammas per
        # cell would cost most of the time); less its largest value, so that exp cannot overflow.
        log_density = (a - 1.0) * mid.log() + (b - 1.0) * (-mid).log1p()
        mass = (log_density - log_density.amax(-1, keepdim=True)).exp()
        # Below 1 a concentration makes the density singular at its edge, where the midpoint rule misses most
        # of the edge cell's mass: x^(a - 1) integrates to h^a / a over (0, h) against h (h / 2)^(a - 1) at the
        # midpoint, a factor 2^(a - 1) / a (5.3 at a = 0.1; 1 at a = 1, so the rule is unchanged from 1 up).
        mass[..., 0] *= _edge_cell_factor(a[..., 0])
        mass[..., -1] *= _edge_cell_factor(b[..., 0])
        mass = mass / mass.sum(-1, keepdim=True)
        zero = torch.zeros(mass.shape[:-1], dtype=torch.float64)
        return mass, mass.cumsum(-1) - 0.5 * mass, zero, zero
    if isinstance(dist, Normal):
        loc, scale = (t.detach().to(torch.float64)[..., None] for t in (dist.loc, dist.scale))
        law = Normal(loc, scale, validate_args=False)
        cdf = law.cdf(edges)
        return cdf.diff(dim=-1), law.cdf(mid), cdf[..., 0], 1.0 - cdf[..., -1]
    raise ValueError(f"a Beta or a Normal, got {type(dist).__name__}")


def _rows(dist: Beta | Normal, rows: slice) -> Beta | Normal:
    """The distribution of the batch rows `rows` of dist with its batch flattened to (rows, M)."""
    if isinstance(dist, Beta):
        a, b = (t.reshape(-1, t.shape[-1])[rows] for t in (dist.concentration1, dist.concentration0))
        return Beta(a, b, validate_args=False)
    loc, scale = (t.reshape(-1, t.shape[-1])[rows] for t in (dist.loc, dist.scale))
    return Normal(loc, scale, validate_args=False)


def argmax_probabilities(scores: Beta | Normal, cells: int = QUADRATURE_CELLS) -> torch.Tensor:
    """P(the environment picks m) (..., M), float64, for M independent scores (batch (..., M)): the
    probability that clip(X_m, 0, 1) is the first largest of the M clipped scores (mec.action_codec's argmax,
    ties to the lower index), by numerical integration:

        P_m = integral over (0, 1) of f_m(x) prod_{j != m} F_j(x) dx          (ties have probability 0 there)
              + P(X_m >= 1) prod_{j < m} P(X_j < 1)                           (the clip's atom at 1)
              + [m = 0] prod_j P(X_j <= 0)                                    (every score at 0: the first wins)

    F_j the CDF of clip(X_j); a Beta's atoms are empty. The most probable association is its argmax, which
    is not the argmax of the scores' means (a broad score with a lower mean can win more often).
    """
    require_cells(cells)
    batch = scores.batch_shape
    if len(batch) < 1:
        raise ValueError("argmax_probabilities: the scores need a batch shape (..., M)")
    flat = int(np.prod(batch[:-1], dtype=np.int64))
    out = torch.empty((flat, batch[-1]), dtype=torch.float64)
    for start in range(0, flat, _QUADRATURE_ROWS):
        rows = slice(start, min(start + _QUADRATURE_ROWS, flat))
        mass, cdf, at0, at1 = _clipped_cells(_rows(scores, rows), cells)  # (r, M, G), (r, M)
        ones = torch.ones_like(cdf[:, :1])
        before = torch.cat((ones, cdf[:, :-1]), dim=1).cumprod(dim=1)  # prod_{j < m} F_j
        after = torch.cat((cdf[:, 1:], ones), dim=1).flip(1).cumprod(dim=1).flip(1)  # prod_{j > m} F_j
        p = (mass * before * after).sum(-1)
        below_one = torch.cat((torch.ones_like(at1[:, :1]), 1.0 - at1[:, :-1]), dim=1).cumprod(dim=1)
        p += at1 * below_one
        p[:, 0] += at0.prod(dim=1)
        out[rows] = p
    return out.reshape(batch)


def mode(dist: Beta | Normal) -> torch.Tensor:
    """The mode of each of a Beta's or a Normal's components, in the dtype of its parameters: (alpha - 1) /
    (alpha + beta - 2) for a Beta with alpha, beta >= 1, not both 1 (0.5 for the flat Beta(1, 1), whose every
    point is a mode); the mean for a Normal. A Beta with a concentration below 1 (BetaShape.min_concentration
    < 1) has its density rise without bound at that edge: the mode is that edge, 0 for alpha < 1 and 1 for
    beta < 1; with both below 1 it is the edge of the smaller one (the steeper rise), 0 on a tie.

    For an angle 2 pi x (the UAV heading) the Beta's mode is the mode of the angle's density on the circle: the
    density vanishes at x = 0 and x = 1 (or, below 1, rises at them), which are one direction, so wrapping the
    interval onto the circle leaves the Beta's density unchanged. The linear mean and median are no such thing:
    a broad Beta near alpha = beta has its mean and median near 0.5 (due west) whatever its shape, where its
    mode still follows it."""
    if isinstance(dist, Beta):
        a, b = dist.concentration1, dist.concentration0
        if not (bool((a > 0.0).all()) and bool((b > 0.0).all())):  # NaN fails too
            raise ValueError("mode: a Beta with alpha, beta > 0")
        excess = a + b - 2.0
        interior = torch.where(excess > 0.0, (a - 1.0) / excess.clamp(min=torch.finfo(a.dtype).tiny), 0.5)
        edge = torch.where(a <= b, 0.0, 1.0).to(a.dtype)
        return torch.where((a < 1.0) | (b < 1.0), edge, interior)
    if isinstance(dist, Normal):
        return dist.mean
    raise ValueError(f"mode: a Beta or a Normal, got {type(dist).__name__}")


def require_cells(cells: int) -> None:
    """ValueError unless cells is a whole number >= 2 (a quadrature grid's)."""
    if isinstance(cells, bool) or not isinstance(cells, int) or cells < 2:
        raise ValueError(f"cells = {cells!r}: must be a whole number >= 2")


_NO_SHAPE = torch.Size()


class AssociationThenPartition(Distribution):
    """The UE action (M association scores, then rho_hat) with rho_hat drawn after the association.

    The scores are independent per UAV (Beta or Normal, as the head's distribution); the UAV they pick is
    their argmax, taken after clamping to [0, 1] exactly as the environment clips and picks (ties go to
    the lower index in both). rho_hat is then drawn from the distribution of THAT UAV's branch: rho_dist
    holds one per UAV (batch (..., M)) and the action's argmax selects it. So the partition can depend on
    the UAV the sampled scores chose (its distance, say), which independent action dimensions cannot.

    log_prob(a) = sum_m log p_m(a_m) + log q_{argmax a}(a_M): exact, since the argmax is a function of the
    stored scores. entropy() = sum_m H(p_m) + mean_m H(q_m): the scores' entropy is exact; the partition's
    is its average over the UAVs (the exact term would weigh them by the argmax's probabilities, which
    have no closed form), a regulariser like the other heads' entropy bonus.
    """

    arg_constraints: ClassVar[dict] = {}
    has_rsample = False

    def __init__(self, score_dist: Beta | Normal, rho_dist: Beta | Normal) -> None:
        if score_dist.batch_shape != rho_dist.batch_shape:
            raise ValueError(
                f"score and rho distributions must have one batch shape (..., M): "
                f"{tuple(score_dist.batch_shape)} != {tuple(rho_dist.batch_shape)}"
            )
        self.score_dist, self.rho_dist = score_dist, rho_dist
        m = score_dist.batch_shape[-1]
        super().__init__(score_dist.batch_shape[:-1], torch.Size((m + 1,)), validate_args=False)

    def chosen(self, scores: torch.Tensor) -> torch.Tensor:
        """The UAV index (...,) that scores (..., M) pick in the environment."""
        return scores.clamp(0.0, 1.0).argmax(dim=-1)

    def rho_at(self, index: torch.Tensor) -> Beta | Normal:
        """The partition's distribution of the UAV branch `index` (...,)."""
        d = self.rho_dist

        def pick(t: torch.Tensor) -> torch.Tensor:
            return t.gather(-1, index.unsqueeze(-1)).squeeze(-1)

        if isinstance(d, Beta):
            return Beta(pick(d.concentration1), pick(d.concentration0), validate_args=False)
        return Normal(pick(d.loc), pick(d.scale), validate_args=False)

    def sample(self, sample_shape: torch.Size = _NO_SHAPE) -> torch.Tensor:
        with torch.no_grad():
            scores = self.score_dist.sample(sample_shape)
            # A draw from every branch, then the chosen one's: independent of the scores, so distributed
            # as a draw from the chosen branch alone, without gathering parameters first.
            rho = self.rho_dist.sample(sample_shape).gather(-1, self.chosen(scores).unsqueeze(-1))
            return torch.cat((scores, rho), dim=-1)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        scores, rho = value[..., :-1], value[..., -1]
        return self.score_dist.log_prob(scores).sum(-1) + self.rho_at(self.chosen(scores)).log_prob(rho)

    def entropy(self) -> torch.Tensor:
        return self.score_dist.entropy().sum(-1) + self.rho_dist.entropy().mean(-1)

    @property
    def mean(self) -> torch.Tensor:
        """The deterministic action: the scores' means, then the mean rho of the UAV they pick."""
        scores = self.score_dist.mean
        return torch.cat((scores, self.rho_at(self.chosen(scores)).mean.unsqueeze(-1)), dim=-1)


class CategoricalThenPartition(Distribution):
    """The hybrid UE action: the UAV m ~ Categorical over the M UAVs, then x ~ q_m, the partition's
    distribution in the branch of UAV m (Beta or Normal; rho_dist holds one per UAV, batch (..., M)). Without
    rho_dist (DRL+CVX, whose rho the convex step sets) the action is the association alone.

    The action is the UE box of mec.action_codec, as every UE actor's: the one-hot of m as the M scores (its
    argmax is m, exactly, after the Beta clamp of BetaHead.prepare too), then x. The one-hot is what is
    stored, so m is read back from it and
        log_prob(a) = log pi(m) + log q_m(x)                          m = argmax of a's scores,
        entropy()   = H(pi) + sum_m pi_m H(q_m).
    The entropy is the joint's, exactly (the chain rule: H(m, x) = H(m) + E_m H(x | m)), since pi's
    probabilities are explicit; the chosen branch's entropy alone would be a one-sample estimate of the
    same sum, noisier, and would give the logits no gradient from the partition's entropy.
    deterministic(): the most probable UAV (ties to the lower index) and the median x of its branch
    (beta_median's reason), the mean for a Normal (its median).
    """

    arg_constraints: ClassVar[dict] = {}
    has_rsample = False

    def __init__(self, association: Categorical, rho_dist: Beta | Normal | None = None) -> None:
        m = association.logits.shape[-1]
        if rho_dist is not None and rho_dist.batch_shape != association.logits.shape:
            raise ValueError(
                f"the rho distribution's batch shape must be the association's (..., M): "
                f"{tuple(rho_dist.batch_shape)} != {tuple(association.logits.shape)}"
            )
        self.association, self.rho_dist = association, rho_dist
        self.num_uavs = m
        event = m + (rho_dist is not None)
        super().__init__(association.batch_shape, torch.Size((event,)), validate_args=False)

    def chosen(self, value: torch.Tensor) -> torch.Tensor:
        """The UAV index (...,) of an action (..., M [+ 1]): its scores' argmax."""
        return value[..., : self.num_uavs].argmax(dim=-1)

    def rho_at(self, index: torch.Tensor) -> Beta | Normal:
        """The partition's distribution in the branch of UAV `index` (...,)."""
        d = self.rho_dist
        if d is None:
            raise ValueError("this action has no rho: the association alone (the convex partition)")

        def pick(t: torch.Tensor) -> torch.Tensor:
            return t.gather(-1, index.unsqueeze(-1)).squeeze(-1)

        if isinstance(d, Beta):
            return Beta(pick(d.concentration1), pick(d.concentration0), validate_args=False)
        return Normal(pick(d.loc), pick(d.scale), validate_args=False)

    def _action(self, index: torch.Tensor, x: torch.Tensor | None) -> torch.Tensor:
        scores = nn.functional.one_hot(index, self.num_uavs).to(self.association.logits.dtype)
        return scores if x is None else torch.cat((scores, x.unsqueeze(-1).to(scores.dtype)), dim=-1)

    def sample(self, sample_shape: torch.Size = _NO_SHAPE) -> torch.Tensor:
        with torch.no_grad():
            index = self.association.sample(sample_shape)
            if self.rho_dist is None:
                return self._action(index, None)
            # A draw from every branch, then the chosen one's: independent of the choice, so distributed as a
            # draw from the chosen branch alone.
            x = self.rho_dist.sample(sample_shape).gather(-1, index.unsqueeze(-1)).squeeze(-1)
            return self._action(index, x)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        index = self.chosen(value)
        logp = self.association.log_prob(index)
        if self.rho_dist is None:
            return logp
        return logp + self.rho_at(index).log_prob(value[..., self.num_uavs])

    def entropy(self) -> torch.Tensor:
        h = self.association.entropy()
        if self.rho_dist is None:
            return h
        return h + (self.association.probs * self.rho_dist.entropy()).sum(-1)

    def deterministic(self) -> torch.Tensor:
        """The deterministic action (the class docstring): argmax UAV, then its branch's median x."""
        index = self.association.logits.argmax(dim=-1)
        if self.rho_dist is None:
            return self._action(index, None)
        branch = self.rho_at(index)
        x = beta_median(branch.concentration1, branch.concentration0) if isinstance(branch, Beta) else branch.mean
        return self._action(index, x)
