"""The one map between the agents' decisions and the [0, 1] action boxes the core takes, both ways.

UE action (M + 1 components):
    ue_scores  M association scores; the argmax is the UAV (ties to the lower index)
    ue_rho     x, mapped onto rho_hat = -epsilon + (1 + epsilon) x in [-epsilon, 1]; rho = max(rho_hat, 0),
               so the whole interval x <= epsilon / (1 + epsilon) means "compute locally" (epsilon:
               AgentParams.rho_hat_margin)
UAV action (3 + K components):
    uav_accel_magnitude  ||a|| / a_max
    uav_heading          heading / 2 pi, measured from +x (east) towards +y (north)
    uav_cpu_share        the share of f_u,max in use
    uav_split            K split weights (only those of the UEs the UAV serves count)

``decode_*`` is what MecCore does with the actions it is given; ``encode_*`` is its inverse: the actions
whose decoding is the given decisions (the association as a one-hot of scores, rho = 0 as x = 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from mec.params import SystemParams
from mec.spaces import Layout


@dataclass(frozen=True)
class UeDecisions:
    """The UEs' decisions of one slot: association (B, K) int64, a UAV index; rho (B, K) in [0, 1]."""

    association: NDArray[np.int64]
    rho: NDArray[np.float64]


@dataclass(frozen=True)
class UavDecisions:
    """The UAVs' decisions of one slot: acceleration command (B, M, 2) m/s^2 with norm <= a_max, the CPU
    share (B, M) in [0, 1] and the split weights (B, M, K) in [0, 1]."""

    accel_xy_mps2: NDArray[np.float64]
    cpu_share: NDArray[np.float64]
    cpu_split: NDArray[np.float64]


#: Slack on ||a|| <= a_max for commands computed in floating point (a norm limited to a_max can round above it).
_ACCEL_SLACK = 1e-9


@dataclass(frozen=True)
class ActionCodec:
    """The action layouts of K UEs and M UAVs (module docstring), with their maps to decisions and back."""

    layout: Layout
    rho_hat_margin: float
    accel_max_mps2: float

    uav_accel_magnitude: ClassVar[int] = 0
    uav_heading: ClassVar[int] = 1
    uav_cpu_share: ClassVar[int] = 2

    @classmethod
    def of(cls, params: SystemParams) -> ActionCodec:
        return cls(Layout.of(params), params.agent.rho_hat_margin, params.flight.accel_max_mps2)

    @property
    def ue_scores(self) -> slice:
        return slice(0, self.layout.num_uavs)

    @property
    def ue_rho(self) -> int:
        return self.layout.num_uavs

    @property
    def uav_split(self) -> slice:
        return slice(3, 3 + self.layout.num_ues)

    # -- actions -> decisions (the core's reading) ------------------------------------------------------
    def decode_ue(self, actions: NDArray) -> UeDecisions:
        """(B, K, M + 1) in [0, 1] -> the UEs' decisions."""
        association = np.argmax(actions[..., self.ue_scores], axis=-1).astype(np.int64)
        eps = self.rho_hat_margin
        rho_hat = -eps + (1.0 + eps) * actions[..., self.ue_rho]
        return UeDecisions(association, np.maximum(rho_hat, 0.0))

    def decode_uav(self, actions: NDArray) -> UavDecisions:
        """(B, M, 3 + K) in [0, 1] -> the UAVs' decisions."""
        accel = self.accel_max_mps2 * actions[..., self.uav_accel_magnitude]
        heading = 2.0 * np.pi * actions[..., self.uav_heading]
        accel_xy = np.empty((*accel.shape, 2))
        np.multiply(accel, np.cos(heading), out=accel_xy[..., 0])
        np.multiply(accel, np.sin(heading), out=accel_xy[..., 1])
        return UavDecisions(accel_xy, actions[..., self.uav_cpu_share].copy(), actions[..., self.uav_split].copy())

    # -- decisions -> actions --------------------------------------------------------------------------
    def association_scores(self, association: NDArray) -> NDArray[np.float64]:
        """(B, K, M) scores whose argmax is association (B, K): 1 at the chosen UAV, 0 elsewhere."""
        assoc = np.asarray(association)
        if assoc.ndim != 2 or assoc.shape[1] != self.layout.num_ues or not np.issubdtype(assoc.dtype, np.integer):
            raise ValueError(
                f"association must be (B, {self.layout.num_ues}) integers, got {assoc.dtype} {assoc.shape}"
            )
        if np.any((assoc < 0) | (assoc >= self.layout.num_uavs)):
            raise ValueError(
                f"association must hold UAV indices in [0, {self.layout.num_uavs}), got {assoc.min()}..{assoc.max()}"
            )
        return (assoc[..., None] == np.arange(self.layout.num_uavs)).astype(np.float64)

    def encode_ue(self, decisions: UeDecisions) -> NDArray[np.float64]:
        """The (B, K, M + 1) actions that decode to decisions."""
        scores = self.association_scores(decisions.association)
        rho = _in_unit_box("rho", decisions.rho, scores.shape[:2])
        eps = self.rho_hat_margin
        actions = np.empty((*scores.shape[:2], self.layout.ue_action_dim))
        actions[..., self.ue_scores] = scores
        # rho_hat = -eps + (1 + eps) x gives rho back for rho > 0; x = 0 is rho = 0 whatever the rounding.
        actions[..., self.ue_rho] = np.where(rho > 0.0, (rho + eps) / (1.0 + eps), 0.0)
        return actions

    def encode_uav(self, decisions: UavDecisions) -> NDArray[np.float64]:
        """The (B, M, 3 + K) actions that decode to decisions (the heading of a zero command is 0)."""
        a = np.asarray(decisions.accel_xy_mps2, dtype=np.float64)
        if a.ndim != 3 or a.shape[1:] != (self.layout.num_uavs, 2):
            raise ValueError(f"accel_xy_mps2 must be (B, {self.layout.num_uavs}, 2), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("accel_xy_mps2 must be finite")
        magnitude = np.linalg.norm(a, axis=-1) / self.accel_max_mps2
        if np.any(magnitude > 1.0 + _ACCEL_SLACK):
            raise ValueError(f"accel_xy_mps2 has a norm above a_max = {self.accel_max_mps2} m/s^2")
        b, m = a.shape[:2]
        actions = np.empty((b, m, self.layout.uav_action_dim))
        actions[..., self.uav_accel_magnitude] = np.minimum(magnitude, 1.0)
        actions[..., self.uav_heading] = np.mod(np.arctan2(a[..., 1], a[..., 0]), 2.0 * np.pi) / (2.0 * np.pi)
        actions[..., self.uav_cpu_share] = _in_unit_box("cpu_share", decisions.cpu_share, (b, m))
        actions[..., self.uav_split] = _in_unit_box("cpu_split", decisions.cpu_split, (b, m, self.layout.num_ues))
        return actions


def _in_unit_box(name: str, values: NDArray, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """values as float64 of the given shape, every one in [0, 1] (a ValueError naming them otherwise)."""
    x = np.asarray(values, dtype=np.float64)
    if x.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {x.shape}")
    if not np.all((x >= 0.0) & (x <= 1.0)):  # NaN fails too
        raise ValueError(f"{name} must lie in [0, 1]")
    return x
