"""One process at a time in a run folder: the lock itself, across processes, its stale file, rl.train refused with
nothing changed, and (slow) two trainings started at the very same moment into one folder, many times over."""

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap

import pytest

from rl import train
from rl.checkpoint import load_checkpoint
from rl.config import TrainConfig
from rl.run_lock import LOCK_FILE, RunFolderBusy, RunLock

FINISHED_RUN = {"config.json", "metrics.csv", "checkpoint.pt", "checkpoint_best.pt", "summary.json", "tb"}


def snapshot(folder):
    """Every file under folder with its size, modification time and content hash."""
    out = {}
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            st = path.stat()
            digest = hashlib.sha256(path.read_bytes()).digest()
            out[str(path.relative_to(folder))] = (st.st_size, st.st_mtime_ns, digest)
    return out


def test_a_second_lock_is_refused_naming_the_folder_and_the_holder(tmp_path):
    run = tmp_path / "run"
    with RunLock(run) as held:
        assert (run / LOCK_FILE).read_text() == f"{os.getpid()}\n" and held.stale_pid is None
        with pytest.raises(RunFolderBusy, match=rf"run folder {run} is in use by process {os.getpid()}"):
            RunLock(run).acquire()
        assert isinstance(RunFolderBusy("x"), ValueError)  # exit 2 through mec.cli
    assert not (run / LOCK_FILE).exists()  # released: removed
    with RunLock(run) as again:  # and free again
        assert again.held


def test_a_lock_held_by_another_process_and_the_stale_file_of_a_killed_one(tmp_path):
    run = tmp_path / "run"
    hold = f"from rl.run_lock import RunLock; held = RunLock({str(run)!r}).acquire(); print('held'); input()"
    holder = subprocess.Popen(
        [sys.executable, "-c", hold],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        bufsize=1,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert holder.stdout.readline() == "held\n"
        with pytest.raises(RunFolderBusy, match=f"in use by process {holder.pid}"):
            RunLock(run).acquire()
    finally:
        holder.send_signal(signal.SIGKILL)  # dies holding it: the kernel releases the flock, the file stays
        holder.wait()
    assert (run / LOCK_FILE).read_text() == f"{holder.pid}\n"
    lock = RunLock(run).acquire()
    try:
        assert lock.stale_pid == holder.pid
        assert f"named process {holder.pid}, which no longer holds it" in lock.describe_stale()
    finally:
        lock.release()


def test_rl_train_says_it_took_over_a_stale_lock(tmp_path, run_main):
    run = tmp_path / "run"
    run.mkdir()
    (run / LOCK_FILE).write_text("999999999\n")  # a pid no process has, and no flock on the file
    args = ["--ues", "2", "--uavs", "2", "--episode-length", "2", "--n-envs", "2", "--episodes", "2"]
    done = run_main(train.main, *args, "--eval-episodes", "1", "--no-progress", "--out", run)
    assert done.returncode == 0, done.stderr
    assert "note: " in done.stderr and "named process 999999999, which no longer holds it" in done.stderr
    assert {p.name for p in run.iterdir()} == FINISHED_RUN


def test_a_training_into_a_held_folder_is_refused_and_changes_nothing(tiny_run, tmp_path, run_main):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    before = snapshot(run)
    with RunLock(run):
        for extra in ([], ["--resume"]):
            done = run_main(train.main, "--out", run, *extra, "--no-progress")
            assert done.returncode == 2
            assert done.stderr == (
                f"python -m rl.train: error: run folder {run} is in use by process {os.getpid()} (it holds "
                f"{run / LOCK_FILE}); wait for it to end, stop it, or choose another --out\n"
            )
        held = snapshot(run)
    del held[LOCK_FILE]
    assert held == before
    assert snapshot(run) == before


# The race: a driver imports rl.train once, then forks two children per round that wait on one pipe and start
# rl.train's main together when the driver closes it; both into one --out, with different seeds and CSI bounds.
RACE_DRIVER = textwrap.dedent(
    """
    import json, os, sys
    from torch.utils.tensorboard import SummaryWriter  # imported before the forks: the race is in the start
    from rl import train

    rounds, base = int(sys.argv[1]), sys.argv[2]
    tiny = ["--ues", "2", "--uavs", "2", "--episode-length", "4", "--n-envs", "2", "--episodes", "2"]
    tiny += ["--eval-episodes", "1", "--no-progress"]
    results = []
    for r in range(rounds):
        out = os.path.join(base, f"run{r}")
        go_read, go_write = os.pipe()
        pids = {}
        for seed in (0, 1):
            pid = os.fork()
            if pid == 0:
                os.close(go_write)
                log = os.open(os.path.join(base, f"run{r}.seed{seed}.log"), os.O_WRONLY | os.O_CREAT, 0o644)
                os.dup2(log, 1)
                os.dup2(log, 2)
                os.read(go_read, 1)  # returns when the driver closes the pipe: both children at once
                argv = [*tiny, "--seed", str(seed), "--out", out]
                argv += ["--set", f"env.params.channel.csi_error_rel={0.1 + 0.1 * seed}"]
                code = train.main(argv)
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
            pids[seed] = pid
        os.close(go_read)
        os.close(go_write)
        codes = {seed: os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) for seed, pid in pids.items()}
        results.append({"out": out, "pids": pids, "codes": codes})
    print(json.dumps(results))
    """
)


@pytest.mark.slow
def test_two_trainings_started_together_into_one_folder_one_wins_whole_the_other_is_refused(tmp_path):
    rounds = 12
    proc = subprocess.run(
        [sys.executable, "-c", RACE_DRIVER, str(rounds), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    by_lock = 0
    for result in results:
        codes = {int(seed): code for seed, code in result["codes"].items()}
        assert sorted(codes.values()) == [0, 2], result
        winner = next(seed for seed, code in codes.items() if code == 0)
        loser = 1 - winner
        out = tmp_path / os.path.basename(result["out"])
        message = (tmp_path / f"{out.name}.seed{loser}.log").read_text()
        assert "Traceback" not in message
        assert f"run folder {out} is in use by process {result['pids'][str(winner)]}" in message or (
            f"{out} already holds a run" in message  # the winner was done before the loser came to the lock
        ), message
        by_lock += "is in use by process" in message
        # The folder is the winner's run, whole, and nothing of the loser's.
        assert {p.name for p in out.iterdir()} == FINISHED_RUN
        assert len(list((out / "tb").iterdir())) == 1
        config = TrainConfig.from_file(out / "config.json")
        assert config.seed == winner and config.env.params.channel.csi_error_rel == pytest.approx(0.1 + 0.1 * winner)
        assert json.loads((out / "summary.json").read_text())["seed"] == winner
        for name in ("checkpoint.pt", "checkpoint_best.pt"):
            saved = TrainConfig.from_json(load_checkpoint(out / name)["config_json"])
            assert saved == config
        assert len((out / "metrics.csv").read_text().splitlines()) == 1 + 2
    # Started together, the loser nearly always finds the lock held (the winner needs seconds to finish).
    assert by_lock >= rounds // 2, f"only {by_lock} of {rounds} rounds were refused by the lock"
