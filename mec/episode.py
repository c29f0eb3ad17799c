"""The one episode loop: a controller drives every world of a MecCore from reset to truncation.

Each slot in the order of the paper's Algorithm 1: the controller's UE actions from the UE observations
and the slot's view, then its UAV actions from the UAV observations (which show the UE decisions) and
the view on the UAVs' turn. Evaluation, the baselines, the diagnostics and the mission export all run
their episodes here; what one of them records besides the summary it takes from the hooks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from mec.action_codec import UeDecisions
from mec.channel import EstimatedCsi
from mec.controllers import Controller, SlotView, read_only
from mec.core import MecCore, StepResult
from mec.episode_stats import EpisodeSummary
from mec.tasks import KnownTasks
from uavflight.fleet.slot_flight import SlotFlight


@dataclass(frozen=True)
class SlotRecord:
    """One finished slot, for run_episode's on_slot: its view on the UAVs' turn, its result, its flight."""

    view: SlotView
    result: StepResult
    flight: SlotFlight


def slot_view(core: MecCore) -> SlotView:
    """The view of the core's current slot on the UEs' turn (copies: nothing in it reaches the core)."""
    tasks, channel, fleet = core.tasks, core.channel, core.fleet
    return SlotView(
        params=core.params,
        slot=core.slot,
        ue_xy_m=read_only(core.ue_xy_m),
        uav_xy_known_m=read_only(fleet.known_xy_m()),
        uav_vel_known_mps=read_only(fleet.known_vel_xy_mps()),
        tasks=KnownTasks(
            size_bits=read_only(tasks.size_bits),
            type_idx=read_only(tasks.type_idx),
            complexity_hat_cpb=read_only(tasks.complexity_hat_cpb),
            complexity_error_cpb=tasks.complexity_error_cpb,
        ),
        csi=EstimatedCsi(h_hat=read_only(channel.h_hat), eps_abs=read_only(channel.eps_abs)),
    )


def run_episode(
    core: MecCore,
    controller: Controller,
    seed: int | None,
    *,
    on_reset: Callable[[], None] | None = None,
    on_slot: Callable[[SlotRecord], None] | None = None,
) -> EpisodeSummary:
    """One episode of every world of the core under a controller; its per-world summary.

    on_reset runs once the core is reset, before the first slot; on_slot after every slot, in order.
    """
    core.reset(seed)
    if on_reset is not None:
        on_reset()
    view = slot_view(core)
    controller.reset(view)
    while True:
        core.act_ues(controller.ue_actions(core.ue_observations(), view))
        view = view.after_ues(UeDecisions(core.association, core.rho))
        result = core.act_uavs(controller.uav_actions(core.uav_observations(), view))
        if on_slot is not None:
            on_slot(SlotRecord(view, result, core.last_flight))
        if result.truncated:
            assert result.episode is not None
            return result.episode
        view = slot_view(core)
