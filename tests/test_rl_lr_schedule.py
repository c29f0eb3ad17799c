"""The learning-rate schedule (rl.mappo.LrSchedule): the MAPPO reference's linear decay against its closed form,
the rate each update of a run really steps with, and the constant rate of the paper's form left untouched."""

import dataclasses

import pytest
import torch

from rl.checkpoint import load_checkpoint
from rl.mappo import LrSchedule, MappoConfig, learning_rate_at
from rl.train import build_parser, config_from_args
from rl.trainer import Trainer

TINY = ["--ues", "4", "--uavs", "2", "--episode-length", "8", "--n-envs", "2", "--eval-episodes", "1", "--no-progress"]


def tiny_config(*sets: str, episodes: int = 6):
    argv = [*TINY, "--episodes", str(episodes)]
    for s in sets:
        argv += ["--set", s]
    return config_from_args(build_parser().parse_args(argv))


def test_linear_decay_is_the_reference_formula() -> None:
    # on-policy's update_linear_schedule: lr - lr * (episode / episodes), episode counted from 0.
    config = MappoConfig(learning_rate=6e-4, lr_schedule=LrSchedule.LINEAR)
    assert [learning_rate_at(config, i, 3) for i in range(3)] == pytest.approx([6e-4, 4e-4, 2e-4], rel=1e-12)
    assert learning_rate_at(config, 74, 75) == pytest.approx(6e-4 / 75, rel=1e-12)


def test_the_constant_schedule_keeps_the_rate() -> None:
    config = MappoConfig(learning_rate=6e-4, lr_schedule=LrSchedule.CONSTANT)
    assert {learning_rate_at(config, i, 75) for i in range(75)} == {6e-4}


@pytest.mark.parametrize("iteration", [-1, 3])
def test_an_iteration_outside_the_run_is_refused(iteration: int) -> None:
    with pytest.raises(ValueError, match=rf"iteration = {iteration}: must lie in \[0, 3\)"):
        learning_rate_at(MappoConfig(), iteration, 3)


def test_an_unknown_schedule_is_named() -> None:
    with pytest.raises(ValueError, match="lr_schedule"):
        MappoConfig(lr_schedule="cosine")  # type: ignore[arg-type]


def _optimiser_rates(run) -> set[float]:
    payload = load_checkpoint(run / "checkpoint.pt")
    return {
        group["lr"]
        for name in ("ue_opt", "uav_opt")
        for opt in ("actor", "critic")
        for group in payload[name][opt]["param_groups"]
    }


def test_each_update_of_a_run_steps_with_its_scheduled_rate(tmp_path) -> None:
    config = tiny_config("mappo.learning_rate=0.003")
    assert config.mappo.lr_schedule is LrSchedule.LINEAR and config.iterations == 3
    Trainer(config, tmp_path / "run", progress=False).run(stop_after_iterations=2)
    # The second update (iteration 1 of 3) stepped at 3e-3 * 2/3, both groups, actors and critics.
    (rate,) = _optimiser_rates(tmp_path / "run")
    assert rate == pytest.approx(2e-3, rel=1e-12)


def test_the_constant_schedule_trains_as_before_the_schedule_existed(tmp_path) -> None:
    config = tiny_config("mappo.learning_rate=0.003", "mappo.lr_schedule=constant")
    Trainer(config, tmp_path / "run", progress=False).run(stop_after_iterations=2)
    assert _optimiser_rates(tmp_path / "run") == {3e-3}


def test_the_decay_changes_what_is_learned_only_after_the_first_update(tmp_path) -> None:
    linear = tiny_config("mappo.learning_rate=0.003")
    constant = dataclasses.replace(linear, mappo=dataclasses.replace(linear.mappo, lr_schedule=LrSchedule.CONSTANT))
    weights = {}
    for name, config in (("linear", linear), ("constant", constant)):
        for iterations in (1, 2):
            out = tmp_path / f"{name}{iterations}"
            Trainer(config, out, progress=False).run(stop_after_iterations=iterations)
            ue = load_checkpoint(out / "checkpoint.pt")["ue"]
            weights[name, iterations] = torch.cat([p.flatten() for p in ue.values()])
    assert torch.equal(weights["linear", 1], weights["constant", 1])  # the first update is at the full rate
    assert not torch.equal(weights["linear", 2], weights["constant", 2])
