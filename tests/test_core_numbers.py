"""The batched core's numbers, pinned: a change that moves any of them is seen.

The figures were first recorded with mec as of commit 8a8ec0b (before the core was made fast: no
worker thread, every array built the plain way), and the fast core reproduced them bit for bit. Issue
14 (item 5) moved every seeded number once, on purpose: each world draws from its own streams
(mec.streams, uavflight.streams) and the channel has one numeric path for every batch size; the
figures below were re-recorded then, with this core and the loop of ``_run`` below, and are what it
must keep giving. The episodes keep the UAVs well inside the region (accelerations of at most ~0.5
m/s^2), so a geofence never acts on them, and no pair comes close enough for the separation guard
(issue 17) to act: its count joined the figures at 0 and changed no other number. The tolerance (1e-12
relative) only leaves room for another CPU's SIMD rounding. A change of the model or of uavflight's
ideal kinematics or power model changes them; re-record them then, saying why.

Also here: the worker thread changes no number (the same episode with and without it), a reset
while it works ahead, and observations handed out as fresh arrays.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import mec.core
from mec import spaces
from mec.core import EnvConfig, MecCore
from mec.params import ScenarioParams, SystemParams
from mec.scenario import draw_positions
from mec.tasks import draw_tasks

# Re-recorded for issue 14 item 5 (per-world streams, one channel path); before that recorded with the
# straightforward core of 8a8ec0b and re-pinned once, for the kappa_1, kappa_2 fill-ins from 1 to 0.5.
PINNED = {
    # B = 2 worlds, seed 0, 12 slots
    (2, 0, 12): {
        "weighted_energy_j": 249.68211958789698,
        "ue_energy_j": 165.8143812556561,
        "uav_energy_j": 8386.773833224086,
        "energy_ue_local_j": 53.43048018380273,
        "energy_ue_offload_j": 112.38390107185333,
        "energy_uav_compute_j": 142.03975859183703,
        "energy_uav_fly_j": 8244.73407463225,
        "deadline_met_wc": 0.0020833333333333333,
        "deadline_met_real": 0.004166666666666667,
        "collisions": 0.0,
        "region_exits": 0.0,
        "fence_interventions": 0.0,
        "separation_interventions": 0.0,
        "ue_reward": -4.016356679733901,
        "uav_reward": -3.255183756033202,
        "csi_error_exceeded": 0.0,
        "tracking_error_max_m": 0.0,
        "actions_clipped": 235.5,
        "slots": 12,
        "info.ue_rate_wc_bps": 1242420646.7114344,
        "info.ue_rate_real_bps": 2049321475.5092247,
        "info.ue_csi_rel_error": 21.3608297891004,
        "info.uav_reward": -390.6220507239842,
        "ue_obs": 4433.952063698322,
        "state": 2144.086050718157,
        "uav_obs": 2829.909619552149,
        "state2": 2204.2081563706233,
    },
    # B = 24 worlds (enough for the worker thread), seed 0, 6 slots
    (24, 0, 6): {
        "weighted_energy_j": 122.33896682536944,
        "ue_energy_j": 80.27270156406534,
        "uav_energy_j": 4206.626526130411,
        "energy_ue_local_j": 27.574503379478333,
        "energy_ue_offload_j": 52.69819818458702,
        "energy_uav_compute_j": 72.2747894993267,
        "energy_uav_fly_j": 4134.351736631083,
        "deadline_met_wc": 0.003472222222222222,
        "deadline_met_real": 0.005555555555555557,
        "collisions": 0.0,
        "region_exits": 0.0,
        "fence_interventions": 0.0,
        "separation_interventions": 0.0,
        "ue_reward": -3.9643674752518088,
        "uav_reward": -3.14925203538699,
        "csi_error_exceeded": 0.0,
        "tracking_error_max_m": 0.0,
        "actions_clipped": 126.91666666666667,
        "slots": 6,
        "info.ue_rate_wc_bps": 9428937315.520882,
        "info.ue_rate_real_bps": 15118827493.651798,
        "info.ue_csi_rel_error": 127.93396830177721,
        "info.uav_reward": -2267.461465478633,
        "ue_obs": 25214.8208812878,
        "state": 12397.434906243463,
        "uav_obs": 16559.59824860387,
        "state2": 13077.852064718609,
    },
}


def _core(b: int, slots: int) -> MecCore:
    return MecCore(EnvConfig(params=SystemParams(scenario=ScenarioParams(num_slots=slots))), num_worlds=b)


def _actions(core: MecCore, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    b, lay = core.num_worlds, core.layout
    ue = rng.uniform(-0.05, 1.05, size=(b, lay.num_ues, lay.ue_action_dim))
    uav = rng.uniform(-0.05, 1.05, size=(b, lay.num_uavs, lay.uav_action_dim))
    uav[..., 0] *= 0.1  # at most ~0.5 m/s^2: the UAVs stay well inside the region
    return ue, uav


def _run(core: MecCore, seed: int) -> tuple[dict[str, float], list[dict[str, np.ndarray]]]:
    """One episode under seeded actions in the trainer's call order: its figures and every array."""
    core.reset(seed)
    rng = np.random.default_rng(seed + 100)
    figures: dict[str, float] = {}
    slots = []
    while True:
        ue_actions, uav_actions = _actions(core, rng)
        arrays = {"ue_obs": core.ue_observations(), "state": core.state()}
        core.act_ues(ue_actions)
        arrays |= {"uav_obs": core.uav_observations(), "state2": core.state()}
        result = core.act_uavs(uav_actions)
        arrays |= {"ue_reward": result.ue_reward, "uav_reward": result.uav_reward}
        arrays |= {f"info.{f.name}": getattr(result.info, f.name) for f in dataclasses.fields(result.info)}
        for name in ("ue_obs", "state", "uav_obs", "state2"):
            figures[name] = figures.get(name, 0.0) + float(np.sum(arrays[name], dtype=np.float64))
        for name in ("info.ue_rate_wc_bps", "info.ue_rate_real_bps", "info.ue_csi_rel_error", "info.uav_reward"):
            figures[name] = figures.get(name, 0.0) + float(np.asarray(arrays[name], dtype=np.float64).sum())
        slots.append(arrays)
        if result.truncated:
            assert result.episode is not None
            return result.episode.mean() | figures, slots


@pytest.mark.parametrize(("b", "seed", "slots"), sorted(PINNED))
def test_an_episode_reproduces_the_pinned_figures(b: int, seed: int, slots: int) -> None:
    figures, _ = _run(_core(b, slots), seed)
    pinned = PINNED[(b, seed, slots)]
    assert figures.keys() == pinned.keys()
    for name, value in pinned.items():
        assert figures[name] == pytest.approx(value, rel=1e-12, abs=1e-12), name


def _same_slots(a: list[dict[str, np.ndarray]], b: list[dict[str, np.ndarray]]) -> None:
    assert len(a) == len(b)
    for slot_a, slot_b in zip(a, b, strict=True):
        for name in slot_a:
            np.testing.assert_array_equal(slot_a[name], slot_b[name], err_msg=name)


def test_the_worker_thread_changes_no_number(monkeypatch: pytest.MonkeyPatch) -> None:
    threaded = _core(24, 5)
    assert threaded._pool is not None  # 2 B K M A = 19200 normals a slot: the worker works ahead
    _, with_thread = _run(threaded, 3)
    threaded.close()
    monkeypatch.setattr(mec.core, "WORKER_THREAD_MIN_NORMALS", 10**9)
    in_line = _core(24, 5)
    assert in_line._pool is None
    _, without = _run(in_line, 3)
    _same_slots(with_thread, without)


def test_a_reset_while_the_worker_draws_ahead_starts_the_seed_s_episode() -> None:
    core = _core(24, 5)
    core.reset(1)
    ue, uav = _actions(core, np.random.default_rng(0))
    core.act_ues(ue)
    core.act_uavs(uav)  # the next slot's randoms are being drawn and its channels built
    _, again = _run(core, 4)
    _, fresh = _run(_core(24, 5), 4)
    _same_slots(again, fresh)
    core.close()


def test_observations_are_fresh_arrays_every_call() -> None:
    core = _core(24, 3)
    core.reset(0)
    for get in (core.ue_observations, core.state, core.uav_observations):
        first = get()
        expected = first.copy()
        first[...] = -7.0  # a caller may write to what it got
        np.testing.assert_array_equal(get(), expected)
    core.close()


def test_the_channel_waits_for_the_worker_and_needs_an_episode() -> None:
    core = _core(24, 3)
    with pytest.raises(RuntimeError, match="reset"):
        _ = core.channel
    core.reset(0)
    channel = core.channel
    assert channel.h_hat.shape == (24, 20, 5, 4)
    np.testing.assert_array_equal(channel.h_hat_by_uav, np.moveaxis(channel.h_hat, 1, -1))
    core.close()


def test_after_the_last_slot_the_observations_describe_the_end() -> None:
    # Past truncation there is no next slot to prepare: the views are built from the state as it is.
    core = _core(24, 2)
    core.reset(0)
    rng = np.random.default_rng(0)
    for _ in range(2):
        ue, uav = _actions(core, rng)
        core.act_ues(ue)
        result = core.act_uavs(uav)
    assert result.truncated
    state = core.state()
    np.testing.assert_allclose(state[:, -1], 1.0)  # n / N at the end
    uavs = core.uav_observations()
    np.testing.assert_allclose(uavs[..., 5:7], core.fleet.known_xy_m() / 1000.0, rtol=1e-6)
    core.close()


# --- the observation builders against the plain concatenation of their parts ----------------------


def _plain_ue_obs(params, ue, uav_known, tasks):
    b, k = tasks.size_bits.shape
    m, z, x = params.num_uavs, params.tasks.num_types, params.region_size_m
    ids = np.broadcast_to(np.eye(k, dtype=np.float32), (b, k, k))
    uavs = np.broadcast_to((uav_known / x).reshape(b, 1, 2 * m), (b, k, 2 * m))
    size = (tasks.size_bits / params.tasks.size_max_bits)[..., None]
    types = np.eye(z, dtype=np.float32)[tasks.type_idx]
    return np.concatenate((ids, uavs, size, types, ue / x), axis=-1, dtype=np.float32)


def _plain_uav_obs(params, ue, tasks, association, rho, uav_known, vel_known):
    b, k = tasks.size_bits.shape
    m, z, x = params.num_uavs, params.tasks.num_types, params.region_size_m
    per_ue = np.concatenate(
        (np.ones((b, k, 1)), ue / x, rho[..., None], (tasks.size_bits / params.tasks.size_max_bits)[..., None],
         np.eye(z)[tasks.type_idx]),
        axis=-1,
    )
    served = association[:, None, :] == np.arange(m)[None, :, None]
    blocks = (served[..., None] * per_ue[:, None]).astype(np.float32)
    own = uav_known / x
    others_idx = np.array([[j for j in range(m) if j != i] for i in range(m)]).reshape(m, m - 1)
    parts = (np.broadcast_to(np.eye(m, dtype=np.float32), (b, m, m)), own, vel_known / params.flight.speed_max_mps,
             own[:, others_idx].reshape(b, m, 2 * (m - 1)), blocks.reshape(b, m, -1))
    return np.concatenate(parts, axis=-1, dtype=np.float32)


def _plain_state(params, ue, tasks, association, rho, uav_xy, uav_vel, slot):
    b = tasks.size_bits.shape[0]
    m, x = params.num_uavs, params.region_size_m
    parts = (
        (ue / x).reshape(b, -1), tasks.size_bits / params.tasks.size_max_bits,
        np.eye(params.tasks.num_types)[tasks.type_idx].reshape(b, -1),
        (association[..., None] == np.arange(m)).astype(np.float32).reshape(b, -1), rho,
        (uav_xy / x).reshape(b, -1), (uav_vel / params.flight.speed_max_mps).reshape(b, -1),
        np.full((b, 1), slot / params.scenario.num_slots),
    )
    return np.concatenate(parts, axis=-1, dtype=np.float32)


@pytest.mark.parametrize("undecided", [False, True])
def test_observation_builders_are_the_plain_concatenations(undecided: bool) -> None:
    params = SystemParams(scenario=ScenarioParams(num_ues=7, num_uavs=3))
    rng = np.random.default_rng(8)
    ue, uav = draw_positions(rng, 4, params)
    tasks = draw_tasks(rng, 4, params)
    known, vel = uav + rng.normal(0.0, 3.0, uav.shape), rng.normal(0.0, 8.0, uav.shape)
    association = rng.integers(0, 3, (4, 7))
    if undecided:
        association[1, 2:5] = -1  # no decision yet: nobody's block, an all-zero one-hot
    rho = np.maximum(rng.uniform(-0.2, 1.0, (4, 7)), 0.0)
    built = spaces.EpisodeObservations(params, ue)
    np.testing.assert_array_equal(built.ue_observations(known, tasks), _plain_ue_obs(params, ue, known, tasks))
    plain_uav = _plain_uav_obs(params, ue, tasks, association, rho, known, vel)
    base, rows = built.uav_observation_base(known, vel), built.ue_block_rows(tasks)
    np.testing.assert_array_equal(spaces.with_ue_blocks(params, base, rows, association, rho), plain_uav)
    blocks = spaces.ue_blocks(params, ue, tasks, association, rho)
    np.testing.assert_array_equal(spaces.uav_observations(params, known, vel, blocks), plain_uav)
    plain_state = _plain_state(params, ue, tasks, association, rho, uav, vel, 5)
    state_base = built.state_base(tasks, uav, vel, 5)
    np.testing.assert_array_equal(spaces.with_decisions(params, state_base, association, rho), plain_state)
    np.testing.assert_array_equal(
        spaces.global_state(params, ue, tasks, association, rho, uav, vel, 5), plain_state
    )
    # The builders hand out new arrays and keep their templates as they were.
    np.testing.assert_array_equal(spaces.with_decisions(params, state_base, association, rho), plain_state)
    np.testing.assert_array_equal(built.ue_observations(known, tasks), _plain_ue_obs(params, ue, known, tasks))
