"""A world's random streams are its own: the same world gives the same episode alone, as world 3 of a batch
of 8, and with its RUCKIG flight in one worker process or two (issue 14, item 5)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mec.core import EnvConfig, MecCore
from mec.episode import run_episode
from mec.params import ScenarioParams, SystemParams
from mec.streams import fill_normal, fill_uniform, mec_generators
from rl.baselines import RandomController
from rl.trainer import derived_seed
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.streams import WorldNormals, child_seed, world_seed_sequences
from uavflight.vehicle.wind import WindModel, WindParams

PARAMS = SystemParams(scenario=ScenarioParams(num_ues=4, num_uavs=2, num_slots=3))
SEED, WORLD, WORLDS = 7, 3, 8
IDEAL = EnvConfig(params=PARAMS)
# Gusts on, so that both of a vehicle's streams (wind and GNSS noise) are exercised.
RUCKIG = EnvConfig(
    params=PARAMS, fleet=FleetConfig(mode=FlightMode.RUCKIG, wind=WindParams(model=WindModel.MEAN_AND_GUSTS))
)


def _episode(config: EnvConfig, seed, worlds: list[int]) -> list[dict[str, np.ndarray]]:
    """One episode of len(worlds) worlds; world worlds[j]'s actions come from its own generator."""
    core = MecCore(config, num_worlds=len(worlds))
    lay = core.layout
    actions = [np.random.default_rng([99, w]) for w in worlds]
    slots = []
    try:
        core.reset(seed)
        while True:
            ue = np.stack([g.uniform(size=(lay.num_ues, lay.ue_action_dim)) for g in actions])
            uav = np.stack([g.uniform(size=(lay.num_uavs, lay.uav_action_dim)) for g in actions])
            uav[..., :1] *= 0.3  # gentle accelerations: no geofence in the way
            arrays = {"ue_obs": core.ue_observations(), "state": core.state()}
            core.act_ues(ue)
            arrays |= {"uav_obs": core.uav_observations(), "state2": core.state()}
            result = core.act_uavs(uav)
            arrays |= {"ue_reward": result.ue_reward, "uav_reward": result.uav_reward}
            info = result.info
            arrays |= {f"info.{f.name}": np.asarray(getattr(info, f.name)) for f in dataclasses.fields(info)}
            slots.append(arrays)
            if result.truncated:
                assert result.episode is not None
                for f in dataclasses.fields(result.episode):
                    slots[-1][f"episode.{f.name}"] = np.asarray(getattr(result.episode, f.name))
                return slots
    finally:
        core.close()


def _world(slots: list[dict[str, np.ndarray]], j: int) -> list[dict[str, np.ndarray]]:
    """World j's rows of every per-world array of an episode."""
    return [{k: v[j] for k, v in slot.items() if v.ndim >= 1 and v.shape[0] > j} for slot in slots]


def _same(a: list[dict[str, np.ndarray]], b: list[dict[str, np.ndarray]]) -> None:
    assert len(a) == len(b)
    for slot_a, slot_b in zip(a, b, strict=True):
        assert slot_a.keys() == slot_b.keys()
        for name in slot_a:
            np.testing.assert_array_equal(slot_a[name], slot_b[name], err_msg=name)


def test_a_world_s_seed_sequence_depends_on_the_seed_and_its_index_only() -> None:
    eight, four = world_seed_sequences(SEED, 8), world_seed_sequences(SEED, 4)
    spawned = np.random.SeedSequence(SEED).spawn(8)
    for i in range(4):
        assert eight[i].generate_state(4).tolist() == four[i].generate_state(4).tolist()
        assert eight[i].generate_state(4).tolist() == spawned[i].generate_state(4).tolist()
    # Deriving a child counts no spawn: the same sequence gives the same children every time.
    assert child_seed(eight[0], 1).generate_state(2).tolist() == child_seed(eight[0], 1).generate_state(2).tolist()
    with pytest.raises(ValueError, match="seed"):
        world_seed_sequences(-1, 2)
    with pytest.raises(ValueError, match="num_worlds"):
        world_seed_sequences(0, 0)


def test_a_shared_generator_draws_world_after_world() -> None:
    # One call over (B, ...) reads the generator in the order B calls of one row each would.
    shared = fill_normal(np.random.default_rng(3), np.empty((5, 7)))
    g = np.random.default_rng(3)
    np.testing.assert_array_equal(shared, fill_normal([g] * 5, np.empty((5, 7))))
    uniforms = fill_uniform(np.random.default_rng(4), np.empty((3, 2, 2)))
    g = np.random.default_rng(4)
    np.testing.assert_array_equal(uniforms, fill_uniform([g] * 3, np.empty((3, 2, 2))))
    with pytest.raises(ValueError, match="one per world"):
        fill_uniform([g] * 2, np.empty((3, 2)))


def test_world_normals_give_a_world_its_own_block() -> None:
    seeds = world_seed_sequences(1, 3)
    normals = WorldNormals([np.random.default_rng(s) for s in seeds], 6)  # 3 worlds of 2 vehicles
    rows = normals.fill(np.empty((6, 3)), axis=0)
    columns = WorldNormals([np.random.default_rng(s) for s in seeds], 6).fill(np.empty((4, 3, 6)), axis=2)
    for w, s in enumerate(seeds):
        np.testing.assert_array_equal(rows[2 * w : 2 * w + 2], np.random.default_rng(s).standard_normal((2, 3)))
        np.testing.assert_array_equal(
            columns[..., 2 * w : 2 * w + 2], np.random.default_rng(s).standard_normal((4, 3, 2))
        )
    with pytest.raises(ValueError, match="whole worlds"):
        WorldNormals(normals.generators, 7)


def test_mec_generators_are_the_worlds_own() -> None:
    worlds = world_seed_sequences(SEED, WORLDS)
    alone = mec_generators(worlds[WORLD : WORLD + 1])[0].random(5)
    np.testing.assert_array_equal(mec_generators(worlds)[WORLD].random(5), alone)


def test_ideal_world_alone_is_world_3_of_8() -> None:
    batch = _episode(IDEAL, SEED, list(range(WORLDS)))
    alone = _episode(IDEAL, world_seed_sequences(SEED, WORLDS)[WORLD : WORLD + 1], [WORLD])
    _same(_world(batch, WORLD), _world(alone, 0))
    # And the first worlds of a smaller batch with the same seed are those of the larger one.
    _same(_world(_episode(IDEAL, SEED, list(range(4))), 1), _world(batch, 1))


def test_core_refuses_a_seed_list_of_the_wrong_length() -> None:
    core = MecCore(IDEAL, num_worlds=2)
    with pytest.raises(ValueError, match=r"2 numpy\.random\.SeedSequence"):
        core.reset(world_seed_sequences(0, 3))
    with pytest.raises(ValueError, match="seed"):
        core.reset(-3)
    core.close()


@pytest.mark.slow
def test_ruckig_world_alone_is_world_3_of_8_with_one_worker_or_two() -> None:
    two = dataclasses.replace(RUCKIG, fleet=dataclasses.replace(RUCKIG.fleet, workers=2))
    one_worker = _episode(RUCKIG, SEED, list(range(WORLDS)))
    two_workers = _episode(two, SEED, list(range(WORLDS)))
    alone = _episode(RUCKIG, world_seed_sequences(SEED, WORLDS)[WORLD : WORLD + 1], [WORLD])
    _same(two_workers, one_worker)  # worker 2 flies worlds 4-7, yet every world keeps its numbers
    _same(_world(one_worker, WORLD), _world(alone, 0))
    # The gusts and the fixes do reach the numbers: the estimate is off the truth.
    assert np.all(one_worker[-1]["info.uav_estimate_error_m"] > 0.0)


def test_a_training_iteration_s_worlds_do_not_depend_on_n_envs() -> None:
    # The trainer resets its n_envs worlds with derived_seed(seed, iteration): world w's episode (given its
    # actions) is the same with 2 worlds as with 4.
    seed = derived_seed(0, 0)
    _same(_world(_episode(IDEAL, seed, [0, 1]), 1), _world(_episode(IDEAL, seed, [0, 1, 2, 3]), 1))


def test_the_random_baseline_s_worlds_do_not_depend_on_the_batch() -> None:
    """rl.baselines.RandomController draws world w's actions from world w's own stream: the first worlds of an
    evaluation with 2 worlds are those of one with 4."""
    small = run_episode(MecCore(IDEAL, num_worlds=2), RandomController(SEED), SEED)
    large = run_episode(MecCore(IDEAL, num_worlds=4), RandomController(SEED), SEED)
    for f in dataclasses.fields(small):
        value = getattr(small, f.name)
        if isinstance(value, np.ndarray) and value.shape[:1] == (2,):
            np.testing.assert_array_equal(value, getattr(large, f.name)[:2], err_msg=f.name)
    assert small.mean() != run_episode(MecCore(IDEAL, num_worlds=2), RandomController(SEED + 1), SEED).mean()
