"""SIGINT and SIGTERM end every CLI cleanly: one line saying what stopped and how to go on, exit 130 or 143, no
traceback from this process or its flight workers, and a resumed training equal to the uninterrupted one.

mec.cli's handlers and the trainer's deferred writes run in-process (main(argv), the signal sent to this
process); a real Ctrl-C, which signals the whole process group, workers and all, runs in subprocesses."""

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

import rl.trainer
from mec.cli import Interrupted, interrupts_deferred, interrupts_raised, run_cli
from missions import export
from rl import train
from rl.checkpoint import load_checkpoint
from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.fleet.fleet import Fleet
from uavflight.guidance.limits import KinematicLimits

# conftest's tiny_run: the same scenario and budget, so an interrupted-then-resumed run must equal it.
TINY = ["--ues", "4", "--uavs", "2", "--episode-length", "8", "--n-envs", "2", "--eval-episodes", "2"]
TINY += ["--algo", "bmappo", "--flight", "ideal", "--episodes", "4", "--seed", "0", "--no-progress"]
TIMING = {"sps", "wall_s", "env_share", "inference_share", "update_share"}


def metrics(run):
    with (run / "metrics.csv").open(newline="") as handle:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(handle)]


def assert_same_networks(a, b):
    first, second = load_checkpoint(a / "checkpoint.pt"), load_checkpoint(b / "checkpoint.pt")
    assert first["iteration"] == second["iteration"]
    for group in ("ue", "uav"):
        for key, tensor in first[group].items():
            assert torch.equal(tensor, second[group][key]), f"{group}.{key}"


def _parser():
    return argparse.ArgumentParser(prog="prog")


@pytest.mark.parametrize(
    ("signum", "status", "name"), [(signal.SIGINT, 130, "SIGINT"), (signal.SIGTERM, 143, "SIGTERM")]
)
def test_run_cli_turns_either_signal_into_one_line_and_128_plus_its_number(capsys, signum, status, name):
    cleaned = []

    def body(args):
        try:
            os.kill(os.getpid(), signum)
            time.sleep(5)  # the handler raises before this ends
            return 0
        finally:
            cleaned.append(True)  # every finally runs: workers closed, partial files removed

    assert run_cli(_parser(), [], body) == status
    assert capsys.readouterr().err == f"prog: interrupted ({name})\n"
    assert cleaned == [True]
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # run_cli's handlers are gone again


def test_run_cli_prints_what_the_cli_adds_to_the_interrupt(capsys):
    def body(args):
        raise Interrupted(signal.SIGTERM, "in episodes 3-4 of 8; resume with: python -m rl.train --out r --resume")

    assert run_cli(_parser(), [], body) == 143
    assert capsys.readouterr().err == (
        "prog: interrupted (SIGTERM): in episodes 3-4 of 8; resume with: python -m rl.train --out r --resume\n"
    )


def test_an_interrupt_waits_for_the_end_of_a_deferred_block():
    done = []
    with interrupts_raised(), pytest.raises(Interrupted) as stopped:
        with interrupts_deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
            done.append("all files written")
        done.append("not reached")
    assert done == ["all files written"] and stopped.value.signum == signal.SIGTERM
    with interrupts_deferred():  # nothing arrives: nothing happens
        pass


def test_flight_workers_ignore_sigint_their_parent_stops_them():
    # Ctrl-C in a terminal reaches the workers too; they must neither die nor print a traceback.
    fleet = Fleet(2, 2, limits=KinematicLimits(), config=FleetConfig(mode=FlightMode.RUCKIG, workers=2))
    try:
        workers = fleet._backend._workers
        for worker in workers:
            os.kill(worker._process.pid, signal.SIGINT)
        time.sleep(0.2)
        assert all(worker._process.is_alive() for worker in workers)
        fleet.reset(np.array([[[200.0, 200.0], [800.0, 800.0]], [[300.0, 700.0], [700.0, 300.0]]]), seed=1)
        fleet.step(np.zeros((2, 2, 2)))  # and they still serve
    finally:
        fleet.close()
    assert not any(worker._process.is_alive() for worker in workers)


def test_an_interrupted_training_says_where_and_resumes_from_its_own_config_to_the_same_numbers(
    tmp_path, monkeypatch, run_main, tiny_run
):
    out = tmp_path / "run"
    real_save = rl.trainer.save_checkpoint
    calls = []

    def save_then_interrupted(path, payload):
        # SIGINT arrives while the first iteration's files are written: they are all written before it acts.
        if not calls:
            os.kill(os.getpid(), signal.SIGINT)
        calls.append(path.name)
        real_save(path, payload)

    monkeypatch.setattr(rl.trainer, "save_checkpoint", save_then_interrupted)
    done = run_main(train.main, *TINY, "--out", out)
    assert done.returncode == 130
    line = done.stderr.strip().splitlines()[-1]
    assert line == (
        f"python -m rl.train: interrupted (SIGINT): in episodes 3-4 of 4 ({out / 'checkpoint.pt'} holds the 2 "
        f"before them); resume with: python -m rl.train --out {out} --resume"
    )
    assert calls == ["checkpoint.pt", "checkpoint_best.pt"]
    assert len(metrics(out)) == 2 and load_checkpoint(out / "checkpoint.pt")["iteration"] == 1
    assert not (out / "summary.json").exists() and not (out / "run.lock").exists()
    monkeypatch.setattr(rl.trainer, "save_checkpoint", real_save)
    # The resume command as printed: --out and --resume alone, the rest read from the folder's config.json.
    refused = run_main(train.main, "--out", out, "--resume", "--seed", "5", "--no-progress")
    assert refused.returncode == 2 and "seed: 0 != 5" in refused.stderr
    resumed = run_main(train.main, "--out", out, "--resume", "--no-progress")
    assert resumed.returncode == 0, resumed.stderr
    assert metrics(out) == metrics(tiny_run)
    assert_same_networks(out, tiny_run)
    extended = run_main(train.main, "--out", out, "--resume", "--episodes", "6", "--no-progress")
    assert extended.returncode == 0, extended.stderr
    assert [int(r["episode"]) for r in metrics(out)] == [1, 2, 3, 4, 5, 6]


def test_an_interrupt_before_the_first_checkpoint_says_how_to_start_again(tmp_path, monkeypatch, run_main):
    out = tmp_path / "run"

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt  # Python's own, as a library caller without mec.cli's handlers gets it

    monkeypatch.setattr(rl.trainer, "collect_rollout", interrupted)
    done = run_main(train.main, *TINY, "--out", out)
    assert done.returncode == 130
    assert done.stderr.strip().splitlines()[-1] == (
        "python -m rl.train: interrupted (SIGINT): in episodes 1-2 of 4, before the first checkpoint (nothing to "
        f"resume); start it again with: python -m rl.train --config {out / 'config.json'} --out {out}"
    )


def test_an_interrupted_export_leaves_nothing(tmp_path, monkeypatch, run_main):
    calls = {"n": 0}
    original = export.MecCore.act_uavs

    def interrupted_in_slot_2(self, actions):
        calls["n"] += 1
        if calls["n"] == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return original(self, actions)

    monkeypatch.setattr(export.MecCore, "act_uavs", interrupted_in_slot_2)
    out = tmp_path / "m.tlog"
    done = run_main(export.main, "--policy", "hover", "--ues", "2", "--uavs", "2", "--slots", "4", "--out", out)
    assert done.returncode == 143
    assert done.stderr.strip().splitlines()[-1] == (
        "python -m missions.export: interrupted (SIGTERM): the export was stopped; what it had written is removed"
    )
    assert not any(p.is_file() for p in tmp_path.rglob("*"))


# --------------------------------------------------------------------------------------------------
# Real signals to real processes


def _start_training(out, *args):
    # A session of its own: os.killpg then signals it and its flight workers, as a terminal's Ctrl-C does.
    return subprocess.Popen(
        [sys.executable, "-m", "rl.train", *args, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _wait_for(path, proc, timeout_s=300):
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"no {path} after {timeout_s} s"
        time.sleep(0.02)


RUCKIG = ["--ues", "4", "--uavs", "2", "--episode-length", "10", "--n-envs", "2", "--episodes", "8"]
RUCKIG += ["--eval-episodes", "2", "--flight", "ruckig", "--no-progress"]


@pytest.mark.slow
def test_ctrl_c_stops_a_ruckig_training_cleanly_and_resume_completes_it_to_the_uninterrupted_numbers(tmp_path):
    cut = tmp_path / "cut"
    proc = _start_training(cut, *RUCKIG)
    _wait_for(cut / "checkpoint.pt", proc)
    os.killpg(proc.pid, signal.SIGINT)  # the parent and both flight workers
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    line = stderr.strip().splitlines()[-1]
    assert line.startswith("python -m rl.train: interrupted (SIGINT): in episodes ")
    assert f"of 8 ({cut / 'checkpoint.pt'} holds the " in line
    assert line.endswith(f"; resume with: python -m rl.train --out {cut} --resume")
    assert len(metrics(cut)) < 8 and not (cut / "run.lock").exists()
    resumed = subprocess.run(
        [sys.executable, "-m", "rl.train", "--out", str(cut), "--resume", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert resumed.returncode == 0, resumed.stderr
    whole = tmp_path / "whole"
    assert train.main([*RUCKIG, "--out", str(whole)]) == 0
    assert metrics(cut) == metrics(whole)
    assert_same_networks(cut, whole)
    evaluations = [json.loads((run / "summary.json").read_text())["evaluation"] for run in (cut, whole)]
    assert evaluations[0] == evaluations[1]


@pytest.mark.slow
def test_sigterm_stops_a_training_with_143_and_no_traceback(tmp_path):
    out = tmp_path / "run"
    proc = _start_training(
        out, "--ues", "4", "--uavs", "2", "--episode-length", "8", "--episodes", "40", "--no-progress"
    )
    _wait_for(out / "checkpoint.pt", proc)
    proc.terminate()  # SIGTERM to the parent only, as `kill PID` sends it
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr
    assert "python -m rl.train: interrupted (SIGTERM): in episodes " in stderr
    assert not (out / "run.lock").exists()
