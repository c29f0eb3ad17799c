"""Shared test settings, and the one tiny training that the tests needing a trained run read."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import settings

# Torch's OpenMP threads wait for each other by spinning, so when another process keeps one of two cores busy,
# every two-thread PPO update (TrainConfig.update_threads = 2) stalls at its barriers: a tiny training took 8-10 s
# instead of 0.7-1.3 s next to one busy loop, and 0.7-1.3 s with passive waiting. Read when torch is first
# imported, which is after this file (the test modules import it); speed only, no number changes.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# Property tests run the real planner and model; keep the default budget modest and deterministic in CI.
settings.register_profile("ci", max_examples=60, deadline=None, derandomize=True)
settings.register_profile("dev", max_examples=200, deadline=None)
settings.load_profile("ci")


@pytest.fixture(autouse=True, scope="session")
def _own_cache_home(tmp_path_factory: pytest.TempPathFactory) -> None:
    """XDG_CACHE_HOME in a folder of the session's, so that what the CLIs cache by default (rl.score's
    references) is the session's and never the user's; subprocesses the tests start inherit it."""
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("cache_home"))


@pytest.fixture
def run_main(capsys: pytest.CaptureFixture) -> Callable[..., subprocess.CompletedProcess]:
    """run_main(main, *argv): a CLI's main(argv) called in-process, its exit status and what it printed in a
    CompletedProcess (returncode, stdout, stderr), as subprocess.run gives them for ``python -m <module>``
    (main is what that runs; each module's own test of ``python -m`` checks the rest)."""

    def run(main: Callable[[list[str]], int], *argv: object) -> subprocess.CompletedProcess:
        args = [str(a) for a in argv]
        capsys.readouterr()  # what the test printed before is not the CLI's
        code = main(args)
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(args, code, out, err)

    return run


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished run folder of rl.train's command line (in-process): B-MAPPO, IDEAL flight, 4 UEs, 2 UAVs,
    8-slot episodes, 4 episodes in batches of 2, 2 evaluation episodes, seed 0. Trained once per session for
    the tests that evaluate, diagnose, compare or export a checkpoint (tests/test_rl_train.py's TINY is the same
    scenario); they read it and write nothing into it (a test that resumes or edits a run trains its own)."""
    from rl import train  # here, not at the top: the uavflight tests alone never import torch

    out = tmp_path_factory.mktemp("tiny_run") / "run"
    argv = ["--ues", "4", "--uavs", "2", "--episode-length", "8", "--n-envs", "2", "--eval-episodes", "2"]
    argv += ["--algo", "bmappo", "--flight", "ideal", "--episodes", "4", "--seed", "0", "--no-progress"]
    assert train.main([*argv, "--out", str(out)]) == 0
    return out
