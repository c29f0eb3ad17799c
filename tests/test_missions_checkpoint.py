"""A tiny checkpoint trained by rl.train's command line, exported through the flight chain, validates."""

import json

import pytest

from missions import export, validate


@pytest.fixture
def checkpoint(tiny_run):
    return tiny_run / "checkpoint.pt"  # conftest's: 4 UEs, 2 UAVs, trained on IDEAL flight


def test_export_then_validate_is_ok_for_a_trained_checkpoint(checkpoint, tmp_path, capsys):
    out = tmp_path / "trained.tlog"
    assert export.main(["--checkpoint", str(checkpoint), "--slots", "6", "--seed", "0", "--out", str(out)]) == 0
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["policy"] == "checkpoint" and summary["checkpoint"] == str(checkpoint)
    assert summary["action"] == "sample"  # the policy as trained, from the stream of --seed (rl.policy_action)
    assert (summary["ues"], summary["uavs"], summary["slots"], summary["flight"]) == (4, 2, 6, "ruckig")
    assert summary["messages"]["by_type"]["SET_POSITION_TARGET_LOCAL_NED"] == 2 * 6 * 10
    capsys.readouterr()
    assert validate.main([str(out), "--limits", str(out.with_suffix(".json"))]) == 0
    assert "ok:" in capsys.readouterr().out


def test_the_action_is_chosen_and_said(checkpoint, tmp_path, capsys):
    episodes = {}
    for action in ("sample", "decision", "mean"):
        out = tmp_path / f"{action}.tlog"
        args = ["--checkpoint", str(checkpoint), "--slots", "4", "--flight", "ideal", "--allow-violations"]
        assert export.main([*args, "--action", action, "--out", str(out)]) in (0, export.EXIT_VIOLATIONS)
        summary = json.loads(out.with_suffix(".json").read_text())
        assert summary["action"] == action and f"checkpoint policy (--action {action})" in capsys.readouterr().out
        episodes[action] = summary["episode"]["weighted_energy_j"]
    assert len(set(episodes.values())) == 3
    assert export.main(["--policy", "hover", "--action", "mean", "--out", str(tmp_path / "h.tlog")]) == 2
    assert "--action applies to a checkpoint" in capsys.readouterr().err


def test_a_checkpoint_refuses_another_number_of_agents(checkpoint, tmp_path, capsys):
    out = tmp_path / "wrong.tlog"
    assert export.main(["--checkpoint", str(checkpoint), "--uavs", "3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--uavs 3: checkpoint" in err and "trained with 2" in err
    assert not out.exists() and not out.with_suffix(".json").exists()
