"""The deterministic decision of a MAPPO policy (``--action decision``, rl.policy_action): one action per
observation that decodes to the decisions the policy's distribution makes most typically.

The mean action (the heads' ``mode``: every component's mean) is not that, for four reasons, each measured
on the default b-MAPPO checkpoints (docs/results.md, "What a user evaluates"):

1. rho. rho = max(-eps + (1 + eps) x, 0) is a monotone map of the action x, so the median of x decodes to the
   median rho, and a UE computes wholly locally under the median exactly when most of its mass does. The mean
   of a Beta whose mass lies mostly below the local threshold eps / (1 + eps) can lie above it: with mean
   actions nearly every UE transmits a sliver and interferes with all the others.
2. The association. The environment takes the argmax of the M scores; the argmax of their means is not the
   most probable argmax when the scores' spreads differ. The decision is the UAV with the largest P(argmax =
   m) (rl.distributions.argmax_probabilities, with the environment's clipping and ties for a Gaussian).
3. Clipping. The environment clips a Gaussian's draws into [0, 1]; the median of a clipped draw is the
   clipped median, so for a Gaussian the median is its mean (the environment clips it), and the clipping
   enters the association's probabilities as atoms at 0 and 1.
4. The heading. The UAV's heading is 2 pi x, an angle: x = 0 and x = 1 are one direction, and the linear mean
   or median of a spread-out heading is a fixed direction that no draw prefers (a Beta near alpha = beta has
   its mean near 0.5: due west, whatever the state). The decision is the mode of the heading's density on the
   circle, which for a Beta is its mode (rl.distributions.mode); the command's magnitude is the median of
   ||a|| / a_max. Measured beside it (docs/results.md): the circular mean direction did no better than the
   linear mean; the mean acceleration vector a_max E[x_0] E[exp(2 pi i x_1)], nearly a hover, did better
   beside the UEs' decision (-3.208 against -3.246) and worse beside sampled UEs (-3.211 against -3.145).
   None of them comes near the sampled UAVs: that is why rl.policy_action samples by default.

Every other component (the UAV's CPU share and split weights) is its median. A UE distribution with its own
``deterministic()`` (rl.distributions.CategoricalThenPartition: the most probable UAV, then its branch's
median) is asked for it.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.distributions import Beta, Distribution, Independent, Normal

from mec.action_codec import ActionCodec
from rl.distributions import AssociationThenPartition, argmax_probabilities, median, mode


def _components(dist: Distribution) -> Beta | Normal:
    """The per-component Beta or Normal of an actor's Independent distribution (rl.distributions' heads)."""
    base = dist.base_dist if isinstance(dist, Independent) else None
    if not isinstance(base, Beta | Normal):
        raise ValueError(f"a decision needs independent Beta or Normal components, got {type(dist).__name__}")
    return base


def _slice(dist: Beta | Normal, part: slice | int) -> Beta | Normal:
    """The components `part` of the last axis of dist (an int drops that axis)."""
    if isinstance(dist, Beta):
        return Beta(dist.concentration1[..., part], dist.concentration0[..., part], validate_args=False)
    return Normal(dist.loc[..., part], dist.scale[..., part], validate_args=False)


def most_probable(scores: Beta | Normal) -> torch.Tensor:
    """The index (...,) of the UAV the scores (batch (..., M)) pick most probably; ties to the lower index."""
    return argmax_probabilities(scores).argmax(dim=-1)


def ue_decision(dist: Distribution, num_uavs: int) -> torch.Tensor:
    """The UE actions (..., M) or (..., M + 1) of the decision (module docstring): the one-hot of the most
    probable UAV as the scores, then (unless the action is the association alone, as with the convex
    partition) the median x of the partition, the chosen UAV's for an actor whose rho follows the UAV."""
    if hasattr(dist, "deterministic"):
        return dist.deterministic()
    if isinstance(dist, AssociationThenPartition):
        index = most_probable(dist.score_dist)
        x = median(dist.rho_at(index))
    else:
        parts = _components(dist)
        size = parts.batch_shape[-1]
        if size not in (num_uavs, num_uavs + 1):
            raise ValueError(f"UE actions of {size} components: not M = {num_uavs} scores (then rho)")
        index = most_probable(_slice(parts, slice(0, num_uavs)))
        x = median(_slice(parts, num_uavs)) if size > num_uavs else None
    scores = nn.functional.one_hot(index, num_uavs).to(torch.float32)
    return scores if x is None else torch.cat((scores, x.to(torch.float32).unsqueeze(-1)), dim=-1)


def uav_decision(dist: Distribution) -> torch.Tensor:
    """The UAV actions (..., 3 + K) of the decision (module docstring): the heading's mode, the median of every
    other component."""
    parts = _components(dist)
    actions = median(parts).to(torch.float32, copy=True)  # a copy: a Normal's median is its own loc tensor
    heading = ActionCodec.uav_heading
    actions[..., heading] = mode(_slice(parts, heading)).to(torch.float32)
    return actions
