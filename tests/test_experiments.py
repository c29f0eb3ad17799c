"""python -m rl.experiments: each figure on the test preset writes its documented files; a finished sweep is
reused whole (trains nothing) and an interrupted one continues; --dry-run runs nothing; bad input exits 2 naming
it; the confidence interval is Student t's by hand; the plan's points carry the paper's values; and the
process pool and a local Ray give the numbers this process gives."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import pytest

from mec.episode_stats import SUMMARY_KEYS
from rl.config import TrainConfig
from rl.experiments import __main__ as experiments
from rl.experiments import executors
from rl.experiments.figures import FIGURES, FigureName
from rl.experiments.plan import EVAL_SEED_OFFSET, JobState, TrainJob, build_plan, job_state
from rl.experiments.presets import PRESETS, Budget, PresetName
from rl.experiments.results import RESULT_COLUMNS, SUMMARY_COLUMNS, t_interval
from rl.experiments.schemes import scheme
from uavflight.fleet.config import FlightMode

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TINY = PRESETS[PresetName.TEST].budget


def read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        return list(reader.fieldnames or []), list(reader)


def without_walls(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """The rows without their wall times (which are the only thing a rerun or another executor may change)."""
    return [{k: v for k, v in r.items() if not k.endswith("_wall_s")} for r in rows]


@pytest.fixture(scope="module")
def shared_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One experiment folder for the figure tests, so that their common runs are trained once (as a user's)."""
    return tmp_path_factory.mktemp("experiments")


# --------------------------------------------------------------------------------------------------
# Each figure on the test preset


def expected_rows(figure: FigureName) -> int:
    spec = FIGURES[figure]
    seeds = TINY.seeds
    if figure is FigureName.CONVERGENCE:
        return len(spec.schemes) * seeds * TINY.episodes
    per_point = 0
    for s in spec.schemes:
        actions = 2 if s.learner else 1  # a learner: sampled and mean actions
        flights = len(spec.x_values) * (2 if s.learner else 1) if figure is FigureName.FLIGHT else 1
        per_point += actions * flights
    points = len(spec.series) * (1 if figure is FigureName.FLIGHT else len(spec.x_values))
    return points * per_point * seeds


FAST_FIGURES = {FigureName.TRAJECTORIES}  # one training per seed; the others train 8 to 40 runs (slow lane)


@pytest.mark.parametrize(
    "figure",
    [f if f in FAST_FIGURES else pytest.param(f, marks=pytest.mark.slow) for f in FigureName],
    ids=lambda f: f.value,
)
def test_each_figure_writes_its_csv_columns_a_png_and_a_table(figure, shared_out, run_main):
    done = run_main(experiments.main, figure.value, "--out", shared_out, "--preset", "test")
    assert done.returncode == 0, done.stderr
    folder = shared_out / figure.value
    columns, rows = read_csv(folder / "results.csv")
    assert tuple(columns) == RESULT_COLUMNS
    assert len(rows) == expected_rows(figure)
    assert {r["scheme"] for r in rows} == {s.key for s in FIGURES[figure].schemes}
    for row in rows:
        assert all(math.isfinite(float(row[k])) for k in SUMMARY_KEYS)
    columns, summary = read_csv(folder / "summary.csv")
    assert tuple(columns) == SUMMARY_COLUMNS
    assert all(int(s["seeds"]) == TINY.seeds for s in summary)
    assert (folder / f"{figure.value}.png").read_bytes().startswith(PNG_SIGNATURE)
    table = (folder / "summary.md").read_text()
    assert table in done.stdout and "| scheme |" in table and "preset test" in table.lower()
    if figure is not FigureName.CONVERGENCE:
        learners = [r for r in rows if scheme(r["scheme"]).learner]
        assert {r["action"] for r in learners} == {"sampled", "decision"}
        assert {r["eval_seed"] for r in rows} == {str(EVAL_SEED_OFFSET + s) for s in range(TINY.seeds)}
    if figure is FigureName.TRAJECTORIES:
        _, paths = read_csv(folder / "paths.csv")
        uav = [p for p in paths if p["agent"] == "uav" and p["world"] == "0" and p["seed"] == "0"]
        assert len(uav) == 2 * (TINY.slots + 1) * 5  # both actions, the start and every slot, M = 5
        assert len([p for p in paths if p["agent"] == "ue" and p["world"] == "0" and p["seed"] == "0"]) == 2 * 20


def test_the_convergence_rows_are_the_runs_training_episodes(shared_out, run_main):
    done = run_main(experiments.main, "convergence", "--out", shared_out, "--preset", "test", "--schemes", "bmappo")
    assert done.returncode == 0, done.stderr
    _, rows = read_csv(shared_out / "convergence" / "results.csv")
    for seed in range(TINY.seeds):
        mine = [r for r in rows if r["seed"] == str(seed)]
        _, metrics = read_csv(shared_out / mine[0]["run"] / "metrics.csv")
        assert [int(r["x_value"]) for r in mine] == [int(m["episode"]) for m in metrics]
        assert [float(r["ue_reward"]) for r in mine] == [float(m["ue_reward"]) for m in metrics]


# --------------------------------------------------------------------------------------------------
# Reuse: a finished sweep trains nothing, an interrupted one continues


def test_a_finished_sweep_runs_nothing_again_and_an_interrupted_one_continues(tmp_path, run_main, monkeypatch):
    argv = ("trajectories", "--out", tmp_path, "--preset", "test")
    first = run_main(experiments.main, *argv)
    assert first.returncode == 0, first.stderr
    results = tmp_path / "trajectories" / "results.csv"
    before = results.read_text()
    runs = sorted((tmp_path / "runs").iterdir())
    stamps = {p: p.stat().st_mtime_ns for run in runs for p in run.iterdir()}

    def no_job(job, out):
        raise AssertionError(f"{job.name} ran again")

    monkeypatch.setattr(executors, "run_job", no_job)
    again = run_main(experiments.main, *argv)
    assert again.returncode == 0, again.stderr
    assert "nothing to run" in again.stderr
    assert results.read_text() == before  # wall times included: they are the runs' own, read back
    assert {p: p.stat().st_mtime_ns for run in runs for p in run.iterdir()} == stamps
    monkeypatch.undo()

    # One evaluation lost and one training stopped after its checkpoint: only those two run again.
    evaluation = sorted((tmp_path / "evals").iterdir())[0]
    evaluation.unlink()
    (runs[0] / "summary.json").unlink()
    resumed = run_main(experiments.main, *argv)
    assert resumed.returncode == 0, resumed.stderr
    assert "[2/2]" in resumed.stderr and "[3/" not in resumed.stderr
    assert evaluation.is_file() and (runs[0] / "summary.json").is_file()
    _, after = read_csv(results)
    assert without_walls(after) == without_walls(list(csv.DictReader(before.splitlines())))


def test_dry_run_lists_the_runs_and_their_commands_and_runs_nothing(tmp_path, run_main):
    done = run_main(experiments.main, "ues", "--out", tmp_path, "--preset", "test", "--dry-run")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    learners = sum(s.learner for s in FIGURES[FigureName.UES].schemes)
    trainings = [line for line in lines if " train runs/" in line]
    assert len(trainings) == 5 * learners * TINY.seeds
    assert all(line.startswith("new") for line in trainings)
    commands = [line.strip() for line in lines if "python -m rl.train" in line]
    assert len(commands) == len(trainings)
    assert any("--set env.params.scenario.num_ues=30" in c and "--algo maddpg" in c for c in commands)
    assert lines[-1].startswith("estimate:") and "estimated at" in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_printed_command_trains_the_run_the_sweep_names(tmp_path, run_main):
    """What --dry-run prints is the run: rl.train's own parser makes the same config from it."""
    from rl import train

    plan = build_plan(FIGURES[FigureName.OMEGA], (scheme("bmappo"),), TINY, FlightMode.IDEAL, tmp_path)
    job = next(j for j in plan.jobs if isinstance(j, TrainJob))
    config = train.config_from_args(train.build_parser().parse_args(list(job.argv)))
    assert config == TrainConfig.from_json(job.config_json)
    assert config.episodes == TINY.episodes and config.env.params.scenario.num_slots == TINY.slots
    assert config.update_threads == config.rollout_threads == config.env.fleet.workers == 1


# --------------------------------------------------------------------------------------------------
# Bad input


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (("nosuchfigure",), "nosuchfigure"),
        (("ues", "--seeds", "0"), "--seeds"),
        (("ues", "--address", "127.0.0.1:6379"), "--address"),
        (("ues", "--executor", "local", "--address", "auto"), "--address"),
        (("ues", "--schemes", "bmappo,nosuch"), "nosuch"),
        (("omega", "--schemes", "mappo"), "mappo"),
        (("flight", "--flight", "ruckig"), "--flight"),
        (("ues", "--set", "env.params.scenario.num_ues=12"), "num_ues"),
        (("uavs", "--set", "episodes=8"), "--preset"),
        (("ues", "--set", "env.params.channel.nosuch=1"), "nosuch"),
        (("ues", "--workers", "0"), "--workers"),
    ],
)
def test_bad_input_exits_2_naming_it(argv, named, tmp_path, run_main):
    done = run_main(experiments.main, *argv, "--out", tmp_path, "--preset", "test", "--dry-run")
    assert done.returncode == 2
    assert named in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_run_folder_holding_another_run_is_refused_by_name(tmp_path):
    plan = build_plan(FIGURES[FigureName.TRAJECTORIES], (scheme("bmappo"),), TINY, FlightMode.IDEAL, tmp_path)
    job = next(j for j in plan.jobs if isinstance(j, TrainJob))
    folder = tmp_path / job.rel_dir
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(TrainConfig().to_json())
    with pytest.raises(ValueError, match=job.name):
        job_state(tmp_path, job)


# --------------------------------------------------------------------------------------------------
# The numbers of the tables


def test_the_confidence_interval_is_student_t_by_hand():
    # 1..5: mean 3, sample std sqrt(2.5); t(0.975, 4 dof) = 2.776445 (the t table); half = t s / sqrt(5).
    mean, half = t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
    assert mean == pytest.approx(3.0)
    assert half == pytest.approx(2.776445 * math.sqrt(2.5) / math.sqrt(5.0), rel=1e-6)
    assert half == pytest.approx(1.963243, rel=1e-6)
    # two values: t(0.975, 1) = 12.7062; s = |a - b| / sqrt(2), half = t |a - b| / 2
    assert t_interval([2.0, 4.0])[1] == pytest.approx(12.7062047, rel=1e-6)
    mean, half = t_interval([7.5])
    assert mean == 7.5 and math.isnan(half)
    with pytest.raises(ValueError, match="no values"):
        t_interval([])


def test_the_summary_holds_the_t_interval_of_the_results(shared_out, run_main):
    done = run_main(experiments.main, "trajectories", "--out", shared_out, "--preset", "test")
    assert done.returncode == 0, done.stderr
    _, rows = read_csv(shared_out / "trajectories" / "results.csv")
    _, summary = read_csv(shared_out / "trajectories" / "summary.csv")
    sampled = next(s for s in summary if s["action"] == "sampled")
    values = [float(r["weighted_energy_j"]) for r in rows if r["action"] == "sampled"]
    mean, half = t_interval(values)
    assert float(sampled["weighted_energy_j_mean"]) == pytest.approx(mean)
    assert float(sampled["weighted_energy_j_ci95"]) == pytest.approx(half)


# --------------------------------------------------------------------------------------------------
# The plans: the paper's values at each point, held-out evaluations, stable names


def _train_configs(figure: FigureName, keys: tuple[str, ...] = ("bmappo",)) -> list[TrainConfig]:
    plan = build_plan(FIGURES[figure], tuple(scheme(k) for k in keys), TINY, FlightMode.IDEAL, Path("unused"))
    return [TrainConfig.from_json(j.config_json) for j in plan.jobs if isinstance(j, TrainJob)]


def test_the_points_carry_the_figures_values():
    ues = {(c.env.params.scenario.num_ues, c.env.params.scenario.num_uavs) for c in _train_configs(FigureName.UES)}
    assert ues == {(k, 5) for k in (10, 15, 20, 25, 30)}
    uavs = {(c.env.params.scenario.num_ues, c.env.params.scenario.num_uavs) for c in _train_configs(FigureName.UAVS)}
    assert uavs == {(30, m) for m in (2, 3, 4, 5, 6)}
    omega = {c.env.params.reward.energy_weight for c in _train_configs(FigureName.OMEGA)}
    assert omega == {0.001, 0.003, 0.01, 0.03, 0.1}
    tasks = {
        (t.complexity_error_cpb, t.complexity_min_cpb, t.complexity_max_cpb)
        for t in (c.env.params.tasks for c in _train_configs(FigureName.COMPLEXITY))
    }
    assert tasks == {(e, 500.0, hi) for e in (0.0, 25.0, 50.0, 75.0, 100.0) for hi in (1000.0, 1500.0, 2000.0)}
    csi = {
        (c.env.params.channel.csi_error_rel, c.env.params.tasks.size_min_bits, c.env.params.tasks.size_max_bits)
        for c in _train_configs(FigureName.CSI)
    }
    sizes = ((2.5e6, 3.5e6), (3.5e6, 4.5e6), (4.5e6, 5.5e6))
    assert csi == {(e, lo, hi) for e in (0.0, 0.05, 0.1, 0.15, 0.2) for lo, hi in sizes}
    flight = {c.env.flight for c in _train_configs(FigureName.FLIGHT)}
    assert flight == {FlightMode.IDEAL, FlightMode.RUCKIG}
    assert {c.seed for c in _train_configs(FigureName.TRAJECTORIES)} == set(range(TINY.seeds))


def test_evaluations_are_held_out_and_the_same_worlds_for_every_scheme(tmp_path):
    keys = ("bmappo", "heuristic", "random")
    plan = build_plan(FIGURES[FigureName.UES], tuple(scheme(k) for k in keys), TINY, FlightMode.IDEAL, tmp_path)
    for entry in plan.entries:
        assert entry.evaluation is not None and entry.evaluation.seed == EVAL_SEED_OFFSET + entry.seed
        if entry.train is not None:
            assert TrainConfig.from_json(entry.train.config_json).seed == entry.seed != entry.evaluation.seed
        else:  # a baseline's environment is the learners' at that point (their partition rule, every parameter)
            env = json.loads(entry.evaluation.env_json)
            learner = next(e for e in plan.entries if e.train and e.point == entry.point and e.seed == entry.seed)
            assert env == json.loads(learner.train.config_json)["env"]


def test_names_are_stable_and_differ_with_the_configuration(tmp_path):
    spec = FIGURES[FigureName.UES]
    schemes = (scheme("bmappo"), scheme("heuristic"))
    first = build_plan(spec, schemes, TINY, FlightMode.IDEAL, tmp_path)
    second = build_plan(spec, schemes, TINY, FlightMode.IDEAL, tmp_path / "elsewhere")
    assert [j.name for j in first.jobs] == [j.name for j in second.jobs]
    assert len({j.name for j in first.jobs}) == len(first.jobs)
    longer = build_plan(spec, schemes, Budget(6, TINY.slots, 2, 2, 2), FlightMode.IDEAL, tmp_path)
    assert not {j.name for j in longer.jobs if isinstance(j, TrainJob)} & {j.name for j in first.jobs}
    assert all(job_state(tmp_path, j) is JobState.NEW for j in first.jobs)


def test_the_quick_preset_says_it_is_short_and_the_paper_preset_is_the_papers():
    quick, paper = PRESETS[PresetName.QUICK], PRESETS[PresetName.PAPER]
    assert all("fewer" in quick.note_for(quick.for_figure(f)) for f in FigureName)
    assert "fewer training episodes" not in quick.note_for(quick.for_figure(FigureName.TRAJECTORIES))
    assert "the paper's budget" in paper.note_for(paper.budget)
    assert all(quick.for_figure(f).episodes < 300 or quick.for_figure(f).seeds < 5 for f in FigureName)
    assert (paper.budget.episodes, paper.budget.slots) == (300, 200)
    assert quick.for_figure(FigureName.UES, seeds=4).seeds == 4


# --------------------------------------------------------------------------------------------------
# Executors


@pytest.mark.slow
def test_the_process_pool_and_a_local_ray_give_this_process_numbers(tmp_path, run_main):
    pytest.importorskip("ray", reason="ray is an optional extra (pip install -e '.[cluster]')")
    argv = ("trajectories", "--preset", "test", "--seeds", "1")
    tables = {}
    for name, more in (
        ("serial", ()),
        ("pool", ("--workers", "2")),
        ("ray", ("--executor", "ray", "--workers", "2")),
    ):
        out = tmp_path / name
        done = run_main(experiments.main, *argv, "--out", out, *more)
        assert done.returncode == 0, done.stderr
        assert "[2/2]" in done.stderr  # a two-run sweep: one training, its evaluation
        tables[name] = without_walls(read_csv(out / "trajectories" / "results.csv")[1])
    assert tables["pool"] == tables["serial"]
    assert tables["ray"] == tables["serial"]


def test_the_ray_executor_without_ray_says_how_to_install_it(tmp_path, monkeypatch, run_main):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    done = run_main(experiments.main, "trajectories", "--out", tmp_path, "--preset", "test", "--executor", "ray")
    assert done.returncode == 2
    assert "pip install -e '.[cluster]'" in done.stderr


def test_copying_a_finished_folder_elsewhere_keeps_it_finished(tmp_path, shared_out, run_main):
    """Run folders are named by their configuration alone, not by where DIR is."""
    done = run_main(experiments.main, "trajectories", "--out", shared_out, "--preset", "test")
    assert done.returncode == 0, done.stderr
    copy = tmp_path / "copy"
    shutil.copytree(shared_out, copy)
    again = run_main(experiments.main, "trajectories", "--out", copy, "--preset", "test")
    assert again.returncode == 0 and "nothing to run" in again.stderr


# --------------------------------------------------------------------------------------------------
# Stopping: the sweep always ends, and no worker outlives it


def test_a_worker_that_ignores_sigterm_is_killed_after_the_grace_time(tmp_path, monkeypatch):
    import signal
    import time

    monkeypatch.setattr(executors, "STOP_GRACE_S", 1.0)
    pool = executors.PoolExecutor(tmp_path, 1)
    try:
        # stdlib callables, so that the spawned worker needs nothing of this test module
        pool.pool.submit(signal.signal, signal.SIGTERM, signal.SIG_IGN).result(timeout=60)
        hanging = pool.pool.submit(time.sleep, 600)
        (worker,) = pool.pool._processes.values()
        started = time.monotonic()
        pool.stop([hanging])
        assert time.monotonic() - started < 15
        # Killed, it is gone once reaped; the pool's own manager thread may be the one that reaps it, so a
        # busy machine gets a few seconds more before this says the worker was left behind.
        deadline = time.monotonic() + 10.0
        while worker.is_alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        state = Path(f"/proc/{worker.pid}/stat")
        assert not worker.is_alive(), state.read_text() if state.exists() else "no /proc entry"
    finally:
        pool.close()


PARENT_OF_ONE_WORKER = """
import multiprocessing, pathlib, sys, time
from rl.experiments.jobs import init_worker

def worker(ready):
    init_worker()  # what the pool runs first in each of its workers
    pathlib.Path(ready).write_text("ready")
    time.sleep(600)

if __name__ == "__main__":
    child = multiprocessing.get_context("spawn").Process(target=worker, args=(sys.argv[1],))
    child.start()
    print(child.pid, flush=True)
    time.sleep(600)
"""


def test_a_worker_ends_when_its_parent_is_killed(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    script, ready = tmp_path / "parent.py", tmp_path / "ready"
    script.write_text(PARENT_OF_ONE_WORKER)
    proc = subprocess.Popen([sys.executable, str(script), str(ready)], stdout=subprocess.PIPE, text=True)
    try:
        child = int(proc.stdout.readline())
        deadline = time.monotonic() + 120
        while not ready.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert ready.exists(), "the worker did not start"
        os.kill(proc.pid, signal.SIGKILL)  # no chance to stop its worker
        proc.wait(timeout=10)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and _alive(child):
            time.sleep(0.1)
        assert not _alive(child), "the worker outlived its killed parent"
    finally:
        proc.kill()


def _alive(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as handle:  # a zombie (ended, not yet reaped by init) counts as ended
        return handle.read().split(")")[-1].split()[0] != "Z"
