"""Smoke tests of the benchmark and comparison CLIs on tiny budgets."""

import json
import subprocess
import sys

from rl.train import build_parser, config_from_args
from rl.trainer import Trainer


def run_cli(module, *args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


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
        "flight.ruckig.tracking_p95_m",
        "flight.ruckig.estimate_error_rms_m",
        "mec.model.b1.world_slots_per_s",
        "env.ideal.b1.world_slots_per_s",
        "env.ruckig.b2.world_slots_per_s",
        "train.ruckig.env_steps_per_s",
        "train.ideal.share.update",
    ):
        assert figures[key] > 0, key
    shares = [figures[f"flight.ruckig.share.{k}"] for k in ("ruckig", "mavlink", "physics", "filter")]
    assert 0 < sum(shares) < 1.5
    assert run_cli("rl.bench", "--seconds", "0").returncode == 2


def test_compare_builds_the_table_with_baselines(tmp_path):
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
    proc = run_cli("rl.compare", *runs, "--last", "2", "--baselines", "--baseline-episodes", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    groups = json.loads(proc.stdout)
    assert set(groups) == {"bmappo/ideal", "random/ideal", "heuristic/ideal"}
    assert len(groups["bmappo/ideal"]) == 2 and len(groups["heuristic/ideal"]) == 3
    proc = run_cli("rl.compare", *runs, "--last", "2")
    assert "| bmappo/ideal | 2 |" in proc.stdout
    proc = run_cli("rl.compare", str(tmp_path), "--last", "2")
    assert proc.returncode == 2 and "not a run folder" in proc.stderr
    # One baseline row per flight mode cannot stand for two scenarios: refused, naming the runs.
    other = config_from_args(build_parser().parse_args([*args[:1], "3", *args[2:], "--eval-episodes", "1"]))
    Trainer(other, tmp_path / "run_k3", progress=False).run()
    proc = run_cli("rl.compare", *runs, str(tmp_path / "run_k3"), "--last", "2", "--baselines")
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
    proc = run_cli("rl.compare", *runs, *variants, "--last", "2", "--json")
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
    proc = run_cli("rl.compare", *runs, str(tmp_path / "run_mappo_k3"), "--last", "2", "--baselines")
    assert proc.returncode == 2 and "different environments" in proc.stderr
    proc = run_cli("rl.compare", *runs, str(tmp_path / "run_long"), "--last", "2")
    assert proc.returncode == 2 and "episodes: 3 != 4" in proc.stderr
