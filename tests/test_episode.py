"""mec.controllers and mec.episode: what a controller is shown, and the one episode loop."""

import dataclasses

import numpy as np
import pytest

from mec.action_codec import UeDecisions
from mec.controllers import SlotView
from mec.core import EnvConfig, MecCore
from mec.episode import run_episode, slot_view
from mec.heuristic import heuristic_decisions
from mec.params import ScenarioParams, SystemParams
from rl.baselines import RANDOM_ACTIONS_CHILD, HeuristicController, RandomController
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.streams import child_seed, world_seed_sequences

PARAMS = SystemParams(scenario=ScenarioParams(num_ues=4, num_uavs=2, num_slots=5))


def core_of(b=2, flight=FlightMode.IDEAL):
    return MecCore(EnvConfig(params=PARAMS, fleet=FleetConfig(mode=flight)), num_worlds=b)


def arrays_of(view):
    """Every array a view holds, by its path."""
    out = {}
    for name in ("ue_xy_m", "uav_xy_known_m", "uav_vel_known_mps"):
        out[name] = getattr(view, name)
    for part in ("tasks", "csi", "ue_decisions"):
        value = getattr(view, part)
        if value is None:
            continue
        for f in dataclasses.fields(value):
            if isinstance(getattr(value, f.name), np.ndarray):
                out[f"{part}.{f.name}"] = getattr(value, f.name)
    return out


def test_the_view_is_read_only_and_apart_from_the_core():
    core = core_of()
    core.reset(1)
    view = slot_view(core)
    core.act_ues(np.random.default_rng(0).uniform(size=(2, 4, 3)))
    view = view.after_ues(UeDecisions(core.association, core.rho))
    arrays = arrays_of(view)
    assert len(arrays) == 3 + 3 + 2 + 2  # positions, tasks, CSI, UE decisions
    held = [core.ue_xy_m, core.tasks.size_bits, core.tasks.type_idx, core.tasks.complexity_hat_cpb]
    held += [core.channel.h_hat, core.channel.eps_abs, core.association, core.rho]
    for name, values in arrays.items():
        assert not values.flags.writeable, name
        with pytest.raises(ValueError, match="read-only"):
            values[...] = 0
        assert not any(np.shares_memory(values, other) for other in held), name
    with pytest.raises(dataclasses.FrozenInstanceError):
        view.slot = 3
    with pytest.raises(ValueError, match="already"):
        view.after_ues(view.ue_decisions)


def test_the_view_holds_what_a_scheme_may_know_and_nothing_else():
    core = core_of(b=1, flight=FlightMode.RUCKIG)
    core.reset(2)
    core.act_ues(np.full((1, 4, 3), 0.5))
    core.act_uavs(np.full((1, 2, 7), 0.7))  # fly a slot: the filter's estimate leaves the truth
    view = slot_view(core)
    assert view.slot == 1 and view.num_worlds == 1 and view.params is core.params
    assert np.array_equal(view.uav_xy_known_m, core.fleet.known_xy_m())
    assert not np.array_equal(view.uav_xy_known_m, core.fleet.true_xy_m())
    assert np.array_equal(view.uav_vel_known_mps, core.fleet.known_vel_xy_mps())
    assert np.array_equal(view.csi.h_hat, core.channel.h_hat) and np.array_equal(view.csi.eps_abs, core.channel.eps_abs)
    assert np.array_equal(view.tasks.complexity_wc_cpb, core.tasks.complexity_wc_cpb)
    assert view.ue_decisions is None  # the UEs' turn
    # Neither the realised channel nor the true complexities nor anything of the core is in it.
    assert not hasattr(view.csi, "h_true") and not hasattr(view.tasks, "complexity_true_cpb")
    assert {f.name for f in dataclasses.fields(SlotView)} == {
        "params",
        "slot",
        "ue_xy_m",
        "uav_xy_known_m",
        "uav_vel_known_mps",
        "tasks",
        "csi",
        "ue_decisions",
    }
    core.close()


def test_the_loop_is_stepping_the_core_by_hand():
    by_hand = core_of()
    # RandomController(7)'s streams, as its docstring says: world i's child RANDOM_ACTIONS_CHILD of seed 7.
    rngs = [np.random.default_rng(child_seed(s, RANDOM_ACTIONS_CHILD)) for s in world_seed_sequences(7, 2)]
    by_hand.reset(3)
    infos = []
    while True:
        by_hand.act_ues(np.stack([g.uniform(0.0, 1.0, size=(4, 3)) for g in rngs]))
        result = by_hand.act_uavs(np.stack([g.uniform(0.0, 1.0, size=(2, 7)) for g in rngs]))
        infos.append(result.info)
        if result.truncated:
            break
    looped = core_of()
    records, resets = [], []
    summary = run_episode(
        looped, RandomController(7), 3, on_reset=lambda: resets.append(looped.slot), on_slot=records.append
    )
    assert resets == [0]
    assert summary.mean() == result.episode.mean()
    assert [r.view.slot for r in records] == list(range(5))
    for record, info in zip(records, infos, strict=True):
        assert np.array_equal(record.result.info.ue_reward, info.ue_reward)
        assert np.array_equal(record.view.ue_decisions.association, info.ue_association)
        assert np.array_equal(record.result.info.uav_energy_fly_j, record.flight.energy_fly_j)
    assert records[-1].flight is looped.last_flight


class ByHandHeuristic:
    """mec.heuristic on the core's whole state, encoded by hand as the baseline did before its view: the
    heuristic controller, told only its view, must act the same."""

    def __init__(self, core):
        self.core = core

    def reset(self, view):
        pass

    def ue_actions(self, observations, view):
        core, p = self.core, self.core.params
        d = heuristic_decisions(p, core.ue_xy_m, core.fleet.known_xy_m(), core.channel, core.tasks)
        b, k, m = core.num_worlds, p.num_ues, p.num_uavs
        actions = np.zeros((b, k, m + 1))
        actions[np.arange(b)[:, None], np.arange(k)[None, :], d.association] = 1.0
        eps = p.agent.rho_hat_margin
        actions[..., m] = (d.rho + eps) / (1.0 + eps)
        return actions

    def uav_actions(self, observations, view):
        actions = np.ones((self.core.num_worlds, self.core.params.num_uavs, 3 + self.core.params.num_ues))
        actions[..., :2] = 0.0
        return actions


@pytest.mark.parametrize("flight", [FlightMode.IDEAL, FlightMode.RUCKIG])
def test_the_heuristic_needs_no_more_than_its_view(flight):
    core = core_of(b=1, flight=flight)
    reference = run_episode(core, ByHandHeuristic(core), 4)
    seen = run_episode(core_of(b=1, flight=flight), HeuristicController(), 4)
    for key, value in reference.mean().items():
        assert seen.mean()[key] == value, key
    core.close()
