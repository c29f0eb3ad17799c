"""What a controller (a scheme that acts for both agent groups) is shown of a slot, and what it does.

A controller gets its agents' observations and a ``SlotView``: what the scheme is allowed to use at that
decision point, copied out of the core and read-only. It holds the UE positions, the UAV states the
ground knows (the filter's estimates in flight-coupled modes), the slot's tasks as the planner knows
them (sizes, types, c_hat and eps_z, not the true complexities), the estimated CSI (h_hat and the error
radii, not the realised channel) and, on the UAVs' turn, this slot's UE decisions, which the UAVs
observe. The core itself, the true channel, the true complexities and the true UAV states are not in
it. ``mec.episode.run_episode`` builds the views and drives a controller through an episode.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from mec.action_codec import UeDecisions
from mec.channel import EstimatedCsi
from mec.params import SystemParams
from mec.tasks import KnownTasks


def read_only(values: NDArray) -> NDArray:
    """A copy of values that cannot be written to (the caller's array stays as it was)."""
    out = np.array(values, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class SlotView:
    """One decision point of a slot of B worlds, as a scheme may know it (module docstring).

    ue_xy_m (B, K, 2); uav_xy_known_m, uav_vel_known_mps (B, M, 2); slot: the index n of the slot;
    ue_decisions: None on the UEs' turn, this slot's association and rho on the UAVs'. Every array is
    read-only.
    """

    params: SystemParams
    slot: int
    ue_xy_m: NDArray[np.float64]
    uav_xy_known_m: NDArray[np.float64]
    uav_vel_known_mps: NDArray[np.float64]
    tasks: KnownTasks
    csi: EstimatedCsi
    ue_decisions: UeDecisions | None = None

    @property
    def num_worlds(self) -> int:
        return self.ue_xy_m.shape[0]

    def after_ues(self, decisions: UeDecisions) -> SlotView:
        """The same slot on the UAVs' turn, with the UEs' decisions (copied, read-only)."""
        if self.ue_decisions is not None:
            raise ValueError("this view is already the UAVs' turn: its UE decisions are set")
        known = UeDecisions(read_only(decisions.association), read_only(decisions.rho))
        return dataclasses.replace(self, ue_decisions=known)


class Controller(Protocol):
    """Anything that acts for both groups from their observations and the slot's view.

    reset: a new episode begins; view is its first slot on the UEs' turn. ue_actions: (B, K, M + 1) from
    the UE observations; uav_actions: (B, M, 3 + K) from the UAV observations (mec.action_codec maps
    decisions to these boxes).
    """

    def reset(self, view: SlotView) -> None: ...

    def ue_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray: ...

    def uav_actions(self, observations: NDArray[np.float32], view: SlotView) -> NDArray: ...
