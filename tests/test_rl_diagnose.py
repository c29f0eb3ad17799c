"""rl.diagnose: the behaviour figures, the counterfactual overrides, and its command line."""

import json
import subprocess
import sys

import numpy as np
import pytest

from rl import diagnose, evaluate


@pytest.fixture
def checkpoint(tiny_run):
    return tiny_run / "checkpoint.pt"  # conftest's: 4 UEs, 2 UAVs, trained on IDEAL flight


def test_split_min_ratio_by_hand():
    association = np.array([[0, 0, 1, 1, 1, 0]])
    split = np.zeros((1, 3, 6))
    split[0, 0] = [1.0, 3.0, 9.0, 9.0, 9.0, 2.0]  # UAV 0 serves 0, 1, 5: weights 1, 3, 2 -> 3 * 1/6
    split[0, 1] = [0.0, 0.0, 2.0, 2.0, 2.0, 0.0]  # UAV 1 serves 2, 3, 4 equally -> 1
    split[0, 2] = 5.0  # UAV 2 serves nobody: not counted
    assert diagnose.split_min_ratio(association, split) == pytest.approx([0.5, 1.0])
    starved = np.zeros((1, 2, 3))
    assert diagnose.split_min_ratio(np.array([[0, 0, 1]]), starved).tolist() == [0.0]  # UAV 1 serves one: not counted


def test_every_override_does_what_it_says(checkpoint, capsys):
    assert diagnose.main(["--checkpoint", str(checkpoint), "--episodes", "2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert list(rows) == [o.value for o in diagnose.Override]
    assert rows["nearest"]["nearest_share"] == 1.0 and rows["both"]["nearest_share"] == 1.0
    assert rows["local"]["local_share"] == 1.0 and rows["local"]["rho_mean"] == 0.0
    for name in ("full_cpu", "both"):
        assert rows[name]["cpu_share_mean"] == 1.0 and rows[name]["cpu_split_min_ratio"] == pytest.approx(1.0)
    # With the defaults no task fits the deadline locally (mec.heuristic), so no deadline is met.
    assert rows["local"]["deadline_met_wc"] == 0.0
    policy = rows["policy"]
    assert 0.0 <= policy["nearest_share"] <= 1.0 and 0.0 < policy["cpu_share_mean"] < 1.0
    assert policy["episodes"] == 2


@pytest.mark.parametrize(
    ("diagnose_flags", "evaluate_flags"),
    [
        ([], []),  # both sample by default, from the same stream
        (["--action", "decision"], ["--action", "decision"]),
        (["--deterministic"], ["--action", "mean"]),
    ],
)
def test_the_policy_row_is_rl_evaluate(checkpoint, capsys, diagnose_flags, evaluate_flags):
    args = ["--checkpoint", str(checkpoint), "--episodes", "2", "--json"]
    assert diagnose.main([*args, *diagnose_flags]) == 0
    row = json.loads(capsys.readouterr().out)["policy"]
    assert evaluate.main([*args, *evaluate_flags, "--no-score"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert row["action"] == figures["action"]
    for key in ("weighted_energy_j", "ue_reward", "uav_reward", "deadline_met_wc", "collisions"):
        assert row[key] == pytest.approx(figures[key], rel=1e-12), key


def test_the_table_names_every_row_and_figure(checkpoint, capsys):
    assert diagnose.main(["--checkpoint", str(checkpoint), "--episodes", "1", "--flight", "ruckig"]) == 0
    table = capsys.readouterr().out
    header = table.splitlines()[0].split()
    assert header == [o.value for o in diagnose.Override]
    assert all(key in table for key in diagnose.ROW_KEYS)
    assert table.splitlines()[-1] == "(the policy acting by --action sample)"


def test_bad_input_is_refused(checkpoint, tmp_path, capsys):
    assert diagnose.main(["--checkpoint", str(checkpoint), "--episodes", "0"]) == 2
    assert "argument --episodes: must be >= 1, got 0" in capsys.readouterr().err
    assert diagnose.main(["--checkpoint", str(checkpoint), "--seed", "-1"]) == 2
    assert "argument --seed: must be >= 0, got -1" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert diagnose.main(["--checkpoint", str(bad)]) == 2
    assert "checkpoint" in capsys.readouterr().err


@pytest.mark.slow
def test_python_m_rl_diagnose_prints_what_main_prints(checkpoint, capsys):
    args = ["--checkpoint", str(checkpoint), "--episodes", "1", "--json"]
    done = subprocess.run(
        [sys.executable, "-m", "rl.diagnose", *args], capture_output=True, text=True, timeout=300, check=False
    )
    assert done.returncode == 0, done.stderr
    assert diagnose.main(args) == 0
    assert json.loads(done.stdout) == json.loads(capsys.readouterr().out)
