"""The trainer and its CLIs on tiny budgets: every algorithm x flight mode, resume, checkpoints, evaluation.

The CLIs run in-process (main(argv)); one test runs ``python -m rl.train`` itself in a separate interpreter.
B-MAPPO on IDEAL flight is conftest's shared tiny_run, trained once per session."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from rl import evaluate, train
from rl.checkpoint import CheckpointError, load_checkpoint
from rl.config import Algo, TrainConfig
from rl.gae import gae
from rl.train import build_parser, config_from_args
from rl.trainer import METRIC_COLUMNS, Trainer

# The scenario of conftest's tiny_run.
TINY = ["--ues", "4", "--uavs", "2", "--episode-length", "8", "--n-envs", "2", "--eval-episodes", "2", "--no-progress"]
TIMING = {"sps", "wall_s", "env_share", "inference_share", "update_share"}


def run_cli(module, *args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def tiny_config(algo="bmappo", flight="ideal", episodes=4):
    args = build_parser().parse_args([*TINY, "--algo", algo, "--flight", flight, "--episodes", str(episodes)])
    return config_from_args(args)


def assert_a_finished_run(out, algo, flight):
    """out holds every file of a finished 4-episode TINY run of algo on flight."""
    assert {"config.json", "metrics.csv", "checkpoint.pt", "checkpoint_best.pt", "summary.json", "tb"} <= {
        p.name for p in out.iterdir()
    }
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert [int(r["episode"]) for r in rows] == [1, 2, 3, 4]
    assert set(METRIC_COLUMNS) == set(rows[0])
    assert all(np.isfinite(float(r["ue_policy_loss"])) for r in rows)
    config = TrainConfig.from_json((out / "config.json").read_text())
    assert config.algo is Algo(algo) and config.env.flight.value == flight
    summary = json.loads((out / "summary.json").read_text())
    assert summary["evaluation"]["episodes"] == 2
    assert 0.0 <= summary["evaluation"]["deadline_met_wc"] <= 1.0
    assert list((out / "tb").iterdir()), "no TensorBoard events"


def test_bmappo_on_ideal_flight_trains_through_the_cli(tiny_run):
    assert_a_finished_run(tiny_run, "bmappo", "ideal")


@pytest.mark.parametrize(
    ("algo", "flight"), [("mappo", "ideal"), pytest.param("mappo", "ruckig", marks=pytest.mark.slow)]
)
def test_every_algorithm_and_flight_mode_trains_through_the_cli(tmp_path, algo, flight, capsys):
    out = tmp_path / "run"
    assert train.main([*TINY, "--algo", algo, "--flight", flight, "--episodes", "4", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    assert_a_finished_run(out, algo, flight)


@pytest.mark.slow
def test_python_m_rl_train_flies_ruckig_with_worker_processes(tmp_path):
    # The last combination in a separate interpreter: `python -m rl.train` itself, whose flight workers are
    # spawned from a __main__ module.
    out = tmp_path / "run"
    proc = run_cli("rl.train", *TINY, "--algo", "bmappo", "--flight", "ruckig", "--episodes", "4", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert_a_finished_run(out, "bmappo", "ruckig")


def test_defaults_are_the_papers():
    config = config_from_args(build_parser().parse_args([]))
    assert config.algo is Algo.BMAPPO and config.episodes == 300
    assert config.env.params.scenario.num_slots == 200 and config.env.params.num_ues == 20
    assert config.env.flight.value == "ideal"
    assert config.mappo.learning_rate == 5e-4 and config.mappo.gamma == 0.98 and config.mappo.reward_clip == 5.0


def test_set_overrides_reach_any_parameter_and_bad_ones_are_named(capsys):
    args = build_parser().parse_args(["--set", "env.params.channel.csi_error_rel=0.1", "--set", "mappo.epochs=7"])
    config = config_from_args(args)
    assert config.env.params.channel.csi_error_rel == 0.1 and config.mappo.epochs == 7
    assert train.main(["--set", "env.params.channel.nonsense=1"]) == 2
    assert "nonsense" in capsys.readouterr().err
    assert train.main(["--episodes", "10", "--n-envs", "4"]) == 2
    assert "multiple of n_envs" in capsys.readouterr().err
    assert train.main(["--set", "env.params.channel.csi_error_rel=1.5"]) == 2
    assert "csi_error_rel" in capsys.readouterr().err


def _comparable(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def test_resume_matches_an_uninterrupted_run(tmp_path):
    config = tiny_config(episodes=4)  # two iterations of n_envs = 2: cut after the first
    whole = Trainer(config, tmp_path / "whole", progress=False).run()
    Trainer(config, tmp_path / "cut", progress=False).run(stop_after_iterations=1)
    assert not (tmp_path / "cut" / "summary.json").exists()
    with pytest.raises(ValueError, match="--resume"):
        Trainer(config, tmp_path / "cut", progress=False)
    resumed = Trainer(config, tmp_path / "cut", resume=True, progress=False).run()
    assert _comparable(resumed.history) == _comparable(whole.history)
    a = load_checkpoint(tmp_path / "whole" / "checkpoint.pt")
    b = load_checkpoint(tmp_path / "cut" / "checkpoint.pt")
    for key in a["ue"]:
        assert torch.equal(a["ue"][key], b["ue"][key]), key
    assert resumed.evaluation == whole.evaluation


@pytest.mark.slow
def test_resume_with_a_larger_budget_extends_a_finished_run(tmp_path):
    whole = Trainer(tiny_config(episodes=4), tmp_path / "whole", progress=False).run()
    Trainer(tiny_config(episodes=2), tmp_path / "extended", progress=False).run()
    assert json.loads((tmp_path / "extended" / "summary.json").read_text())["episodes"] == 2
    extended = Trainer(tiny_config(episodes=4), tmp_path / "extended", resume=True, progress=False).run()
    assert _comparable(extended.history) == _comparable(whole.history)
    assert extended.evaluation == whole.evaluation
    assert json.loads((tmp_path / "extended" / "summary.json").read_text())["episodes"] == 4
    assert TrainConfig.from_file(tmp_path / "extended" / "config.json").episodes == 4
    refused = "has trained 4 episodes, more than episodes = 2: resume with --episodes 4 or more"
    with pytest.raises(CheckpointError, match=refused):
        Trainer(tiny_config(episodes=2), tmp_path / "extended", resume=True, progress=False)


def test_resume_refuses_another_config_and_corrupt_files(tmp_path, capsys):
    config = tiny_config(episodes=4)
    Trainer(config, tmp_path / "run", progress=False).run(stop_after_iterations=1)
    other = tiny_config(algo="mappo", episodes=4)
    with pytest.raises(CheckpointError, match="algo"):
        Trainer(other, tmp_path / "run", resume=True, progress=False)
    checkpoint = tmp_path / "run" / "checkpoint.pt"
    data = checkpoint.read_bytes()
    checkpoint.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated: it begins as a torch checkpoint but its end is missing"):
        Trainer(config, tmp_path / "run", resume=True, progress=False)
    checkpoint.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="checkpoint"):
        load_checkpoint(checkpoint)
    torch.save({"format": "something-else"}, checkpoint)
    with pytest.raises(CheckpointError, match="not a uavmec checkpoint"):
        load_checkpoint(checkpoint)
    assert evaluate.main(["--checkpoint", str(checkpoint)]) == 2
    assert "not a uavmec checkpoint" in capsys.readouterr().err


@pytest.mark.parametrize("flight", ["ideal", pytest.param("ruckig", marks=pytest.mark.slow)])  # 2 worker processes
def test_evaluate_a_checkpoint_in_either_flight_mode(tiny_run, flight, capsys):
    checkpoint = tiny_run / "checkpoint.pt"
    assert evaluate.main(["--checkpoint", str(checkpoint), "--episodes", "2", "--flight", flight, "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["flight"] == flight and figures["episodes"] == 2
    assert {"weighted_energy_j", "deadline_met_wc", "deadline_met_real", "collisions"} <= set(figures)


def test_evaluate_the_baselines(capsys):
    assert evaluate.main(["--policy", "heuristic", "--ues", "4", "--uavs", "2", "--episodes", "2"]) == 0
    assert "weighted_energy_j" in capsys.readouterr().out
    assert evaluate.main(["--policy", "random", "--episodes", "0"]) == 2
    assert "--episodes" in capsys.readouterr().err


@pytest.mark.slow
def test_python_m_rl_evaluate_runs_a_baseline():
    short = ["--ues", "4", "--uavs", "2", "--episodes", "2", "--set", "env.params.scenario.num_slots=4"]
    proc = run_cli("rl.evaluate", "--policy", "heuristic", *short, "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["episodes"] == 2


def test_the_ue_group_can_have_its_own_gae_lambda(tmp_path, monkeypatch, capsys):
    import rl.trainer

    seen = []

    def recording_gae(rewards, values, gamma, lam):
        seen.append(lam)
        return gae(rewards, values, gamma, lam)

    monkeypatch.setattr(rl.trainer, "gae", recording_gae)
    args = build_parser().parse_args([*TINY, "--episodes", "2", "--set", "mappo.ue_gae_lambda=0"])
    Trainer(config_from_args(args), tmp_path / "run", progress=False).run(stop_after_iterations=1)
    assert seen == [0.0, 0.95]  # the UE group first, then the UAVs with the common lambda
    seen.clear()
    Trainer(tiny_config(episodes=2), tmp_path / "default", progress=False).run(stop_after_iterations=1)
    assert seen == [0.95, 0.95]
    assert train.main(["--set", "mappo.ue_gae_lambda=1.5"]) == 2
    assert "ue_gae_lambda" in capsys.readouterr().err
