"""Smoke tests of the benchmark and comparison CLIs on tiny budgets: rl.compare in-process (main(argv)),
rl.bench's quick run in a separate interpreter (``python -m rl.bench`` itself, its timings in a process of
their own)."""

import json
import subprocess
import sys

import pytest

from rl import bench, compare
from rl.train import build_parser, config_from_args
from rl.trainer import Trainer


def run_cli(module, *args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def test_bench_refuses_a_duration_of_zero(run_main):
    done = run_main(bench.main, "--seconds", "0")
    assert done.returncode == 2 and "--seconds" in done.stderr


@pytest.mark.slow
def test_bench_quick_prints_every_section_as_json():
    proc = run_cli("rl.bench", "--quick", "--json", "--seconds", "0.05")
    assert proc.returncode == 0, proc.stderr
    figures = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in (
        "mavlink.encode_frames_per_s",
        "mavlink.parse_frames_per_s",
        "mavlink.parse_stream_frames_per_s",
        "flight.ideal.uav_slots_per_s",
        "flight.ruckig.uav_slots_per_s",
        "flight.ruckig.share.mavlink",
        "flight.compile_s",
        "flight.compile.guard_s",
        "flight.ideal.guard.numba_ms_per_slot",
        "flight.ruckig.guard.numpy_ms_per_slot",
        "flight.ruckig.share.guard",
        "flight.physics.numba_ms_per_slot",
        "flight.physics.numpy_ms_per_slot",
        "flight.ruckig.tracking_p95_m",
        "flight.ruckig.estimate_error_rms_m",
        "mec.model.b1.world_slots_per_s",
        "env.ideal.b1.world_slots_per_s",
        "env.ruckig.b2.world_slots_per_s",
        "train.ruckig.env_steps_per_s",
        "train.ideal.share.update",
        "train.maddpg.env_steps_per_s",
        "train.maddpg.share.update",
    ):
        assert figures[key] > 0, key
    shares = [figures[f"flight.ruckig.share.{k}"] for k in ("ruckig", "mavlink", "physics", "filter")]
    assert 0 < sum(shares) < 1.5


def test_compare_reads_a_run_folder(tiny_run, tmp_path, run_main):
    done = run_main(compare.main, tiny_run, "--last", "2", "--json", "--baseline-episodes", "2")
    assert done.returncode == 0, done.stderr
    groups = json.loads(done.stdout)
    assert list(groups) == ["bmappo/ideal"] and len(groups["bmappo/ideal"]) == 1
    assert set(groups["bmappo/ideal"][0]) == {*compare.FIGURES, compare.SCORE}
    done = run_main(compare.main, tiny_run, "--last", "2", "--json", "--no-score")
    assert set(json.loads(done.stdout)["bmappo/ideal"][0]) == set(compare.FIGURES)
    done = run_main(compare.main, tmp_path, "--last", "2")
    assert done.returncode == 2 and "not a run folder" in done.stderr


@pytest.mark.slow
def test_python_m_rl_compare_prints_the_table(tiny_run):
    proc = run_cli("rl.compare", str(tiny_run), "--last", "2", "--baseline-episodes", "2")
    assert proc.returncode == 0, proc.stderr
    assert "| bmappo/ideal | 1 |" in proc.stdout and "| ue_score |" in proc.stdout


@pytest.mark.slow
def test_compare_builds_the_table_with_baselines(tmp_path, run_main):
    runs = []
    for seed in (0, 1):
        args = [
            "--ues",
            "4",
            "--uavs",
            "2",
            "--episode-length",
            "6",
            "--n-envs",
            "1",
            "--episodes",
            "3",
            "--seed",
            str(seed),
        ]
        config = config_from_args(build_parser().parse_args([*args, "--eval-episodes", "1"]))
        out = tmp_path / f"run{seed}"
        Trainer(config, out, progress=False).run()
        runs.append(str(out))
    proc = run_main(compare.main, *runs, "--last", "2", "--baselines", "--baseline-episodes", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    groups = json.loads(proc.stdout)
    assert set(groups) == {
        "bmappo/ideal",
        "random/ideal",
        "heuristic/ideal",
        "greedy/ideal",
        "best_response_start/ideal",
        "best_response_centroids/ideal",
    }
    assert len(groups["bmappo/ideal"]) == 2 and len(groups["heuristic/ideal"]) == 3
    # On the very worlds of the references, the random policy scores 0 and the reference 1, seed by seed.
    assert [row["ue_score"] for row in groups["random/ideal"]] == [0.0, 0.0, 0.0]
    assert [row["ue_score"] for row in groups["best_response_centroids/ideal"]] == pytest.approx([1.0] * 3, abs=1e-12)
    assert all(isinstance(row["ue_score"], float) for row in groups["bmappo/ideal"] + groups["heuristic/ideal"])
    proc = run_main(compare.main, *runs, "--last", "2")
    assert "| bmappo/ideal | 2 |" in proc.stdout
    proc = run_main(compare.main, str(tmp_path), "--last", "2")
    assert proc.returncode == 2 and "not a run folder" in proc.stderr
    # One baseline row per flight mode cannot stand for two scenarios: refused, naming the runs.
    other = config_from_args(build_parser().parse_args([*args[:1], "3", *args[2:], "--eval-episodes", "1"]))
    Trainer(other, tmp_path / "run_k3", progress=False).run()
    proc = run_main(compare.main, *runs, str(tmp_path / "run_k3"), "--last", "2", "--baselines")
    assert proc.returncode == 2 and "differ in more than the seed" in proc.stderr and "run_k3" in proc.stderr
    # A PPO variant is a row of its own, named by its --set; another budget in one row is refused.
    for name, extra in (
        ("run_ar", ["--set", "mappo.ue_actor=autoregressive", "--set", "mappo.ue_gae_lambda=0"]),
        ("run_hidden", ["--set", "mappo.ue_hidden=32"]),
        ("run_long", ["--episodes", "4"]),
    ):
        cfg = config_from_args(build_parser().parse_args([*args, "--eval-episodes", "1", *extra]))
        Trainer(cfg, tmp_path / name, progress=False).run()
    variants = [str(tmp_path / "run_ar"), str(tmp_path / "run_hidden")]
    proc = run_main(compare.main, *runs, *variants, "--last", "2", "--json")
    assert proc.returncode == 0, proc.stderr
    rows = {k: len(v) for k, v in json.loads(proc.stdout).items()}
    assert rows == {
        "bmappo/ideal": 2,
        "bmappo/ideal/ue_gae_lambda=0.0/ue_actor=autoregressive": 1,
        "bmappo/ideal/ue_hidden=32": 1,
    }
    # Two rows of one flight mode on different scenarios cannot share one baseline row: refused.
    mappo_k3 = config_from_args(
        build_parser().parse_args([*args[:1], "3", *args[2:], "--eval-episodes", "1", "--algo", "mappo"])
    )
    Trainer(mappo_k3, tmp_path / "run_mappo_k3", progress=False).run()
    proc = run_main(compare.main, *runs, str(tmp_path / "run_mappo_k3"), "--last", "2", "--baselines")
    assert proc.returncode == 2 and "different environments" in proc.stderr
    proc = run_main(compare.main, *runs, str(tmp_path / "run_long"), "--last", "2")
    assert proc.returncode == 2 and "episodes: 3 != 4" in proc.stderr


def test_a_gaussian_runs_beta_settings_neither_name_nor_split_its_row(tmp_path) -> None:
    import dataclasses

    from rl.compare import check_one_config_per_group, group_name
    from rl.config import Algo, TrainConfig
    from rl.mappo import MappoConfig

    plain = TrainConfig(algo=Algo.MAPPO)
    floored = dataclasses.replace(plain, seed=1, mappo=MappoConfig(beta_min_concentration=1.0, beta_raw_scale=2.0))
    assert group_name(plain) == group_name(floored) == "mappo/ideal"
    check_one_config_per_group([tmp_path / "a", tmp_path / "b"], [plain, floored])  # one row, no refusal
    # For b-MAPPO they act, and are named: a row of their own.
    beta = dataclasses.replace(floored, algo=Algo.BMAPPO)
    assert group_name(beta) == "bmappo/ideal/beta_raw_scale=2.0/beta_min_concentration=1.0"
    assert group_name(dataclasses.replace(plain, algo=Algo.BMAPPO)) == "bmappo/ideal"
