"""``python -m rl.experiments FIGURE --out DIR``: regenerate one of the paper's figures (or ours) by a sweep of
training runs and held-out evaluations.

FIGURE is one of: ``convergence`` (Figs. 3-4: UE and UAV reward per training episode of the learners),
``ues`` (Fig. 5: E_total for K = 10..30 at M = 5), ``uavs`` (Fig. 6: M = 2..6 at K = 30), ``omega``
(Fig. 7: UE and UAV energy against omega), ``complexity`` (Fig. 8: E_total against epsilon_z per interval
of c_z), ``csi`` (Fig. 9: E_total against the CSI error bound per interval of the task size),
``trajectories`` (Fig. 10: the UAVs' flown paths, K = 20, M = 5) and ``flight`` (ours: the policies trained
in each flight mode evaluated in both). rl.experiments.figures has each sweep's values.

Every learned point is a normal python -m rl.train run of its own (DIR/runs/NAME, NAME ending in a hash of
its whole configuration), evaluated on held-out worlds (DIR/evals/); runs and evaluations already finished
in DIR are reused, so an interrupted sweep continues where it stopped, and figures sharing DIR share their
runs. The figure goes to DIR/FIGURE/: results.csv (a row per scheme x x-value x seed, every metric),
summary.csv (mean and 95 % confidence interval over seeds, Student t), FIGURE.png and summary.md; the table
also to stdout. A learner's main number is its sampled (stochastic) policy, as trained; its deterministic
decision (rl.decision) is in the second table. ``--dry-run`` lists the runs and estimates the wall time.
``--schemes`` keeps some of the figure's schemes; ``--set`` and ``--config`` reach every run, as in rl.train
(a path the figure sweeps, and what the sweep's own flags set, excepted).
"""

from __future__ import annotations

import argparse
import csv
import io
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from mec.cli import add_config_arguments, parse_count, run_cli
from mec.progress import duration
from rl.experiments.costs import COSTS
from rl.experiments.executors import ExecutorKind, make_executor, run_plan
from rl.experiments.figures import FIGURES, FigureName, FigureSpec
from rl.experiments.plan import EVAL_SEED_OFFSET, JobState, Plan, TrainJob, build_plan, user_argv
from rl.experiments.presets import PRESETS, PresetName
from rl.experiments.results import (
    RESULT_COLUMNS,
    SUMMARY_COLUMNS,
    markdown,
    result_rows,
    summary_rows,
    write_csv,
)
from rl.experiments.schemes import Scheme, require_available, scheme
from uavflight.atomic import write_bytes_atomic
from uavflight.fleet.config import FlightMode

PROG = "python -m rl.experiments"
FIGURES_HELP = tuple(f"{spec.name.value} ({spec.paper})" for spec in FIGURES.values())
PATHS_COLUMNS = ("scheme", "action", "seed", "world", "agent", "index", "slot", "x_m", "y_m")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("figure", metavar="FIGURE", choices=[f.value for f in FigureName], help=", ".join(FIGURES_HELP))
    p.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="the experiment folder (runs, evaluations, figures)"
    )
    p.add_argument(
        "--preset",
        choices=[n.value for n in PresetName],
        default=PresetName.QUICK.value,
        help="budgets: test (seconds, for the tests), quick (each figure in <= 20 min on 2 cores with --workers 2; "
        "fewer episodes and seeds), paper (300 episodes of 200 slots, 5 seeds); default quick",
    )
    p.add_argument("--seeds", type=parse_count, metavar="N", help="seeds per point (default: the preset's)")
    p.add_argument(
        "--flight",
        choices=[m.value for m in FlightMode],
        help="flight mode of the training and evaluation (default ideal; the flight figure flies both)",
    )
    p.add_argument(
        "--schemes",
        type=_scheme_list,
        metavar="A,B,...",
        help="only these of the figure's schemes (bmappo, mappo, maddpg, bmappo-cvx, greedy, random, heuristic)",
    )
    p.add_argument("--workers", type=parse_count, default=1, metavar="W", help="jobs at a time (default 1)")
    p.add_argument(
        "--executor",
        choices=[e.value for e in ExecutorKind],
        default=ExecutorKind.LOCAL.value,
        help="local: this process (one worker) or a process pool; ray: Ray tasks (pip install -e '.[cluster]'), "
        "on the cluster at --address (each node with this project installed and DIR on a file system it sees) or "
        "on a local Ray of W CPUs",
    )
    p.add_argument("--address", metavar="ADDR", help="the Ray cluster to run on (ray.init(address=ADDR))")
    p.add_argument("--dry-run", action="store_true", help="list the runs and estimate the wall time; run nothing")
    add_config_arguments(p)
    return p


def _scheme_list(text: str) -> tuple[Scheme, ...]:
    try:
        return tuple(scheme(k.strip()) for k in text.split(",") if k.strip())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _schemes(figure: FigureSpec, chosen: tuple[Scheme, ...] | None) -> tuple[Scheme, ...]:
    if chosen is None:
        return figure.schemes
    if not chosen:
        raise ValueError("--schemes: name at least one scheme")
    foreign = [s.key for s in chosen if s not in figure.schemes]
    if foreign:
        raise ValueError(
            f"--schemes {','.join(foreign)}: not among the {figure.name.value} figure's schemes "
            f"({', '.join(s.key for s in figure.schemes)})"
        )
    return tuple(s for s in figure.schemes if s in chosen)


def make_plan(args: argparse.Namespace) -> tuple[Plan, str]:
    """The figure's plan from the arguments (ValueError naming what does not fit) and the budget's line."""
    figure = FIGURES[FigureName(args.figure)]
    executor = ExecutorKind(args.executor)
    if args.address is not None and executor is not ExecutorKind.RAY:
        raise ValueError(f"--address {args.address}: an address is for --executor ray (local runs on this machine)")
    if figure.name is FigureName.FLIGHT and args.flight is not None:
        raise ValueError(f"--flight {args.flight}: the flight figure trains and evaluates in both flight modes")
    schemes = _schemes(figure, args.schemes)
    require_available(schemes)
    preset = PRESETS[PresetName(args.preset)]
    budget = preset.for_figure(figure.name, args.seeds)
    flight = FlightMode(args.flight or FlightMode.IDEAL.value)
    plan = build_plan(figure, schemes, budget, flight, args.out, user_argv(args.config, args.set, figure))
    line = f"preset {preset.name.value}: {budget.describe()} ({preset.note_for(budget)})"
    return plan, line


def _run(args: argparse.Namespace, command: str) -> int:
    started = time.perf_counter()
    plan, budget_line = make_plan(args)
    figure = plan.figure
    states = {job.name: plan.state(job) for job in plan.jobs}
    todo = [job for job in plan.jobs if states[job.name] is not JobState.DONE]
    trainings = sum(isinstance(j, TrainJob) for j in plan.jobs)
    remaining = {job.name: plan.remaining_s(job) for job in todo}
    estimate = COSTS.sweep_s(list(remaining.values()), args.workers)
    print(
        f"{PROG}: {figure.name.value} ({figure.paper}), {budget_line}; {len(plan.jobs)} runs ({trainings} trainings, "
        f"{len(plan.jobs) - trainings} evaluations), {len(plan.jobs) - len(todo)} finished in {plan.out} already; "
        f"the rest estimated at {duration(estimate)} with {args.workers} worker{'s' * (args.workers > 1)}",
        file=sys.stderr,
        flush=True,
    )
    if args.dry_run:
        for job in plan.jobs:
            print(f"{states[job.name].value:6}  ~{remaining.get(job.name, 0.0):6.0f} s  {job.describe()}")
            if isinstance(job, TrainJob) and states[job.name] is not JobState.DONE:
                print(f"        {job.command(plan.out)}")
        print(f"estimate: {duration(estimate)} for {len(todo)} of {len(plan.jobs)} runs on {args.workers} worker(s)")
        return 0
    if todo:
        executor = make_executor(ExecutorKind(args.executor), plan.out, args.workers, args.address)
        try:
            run_plan(plan, executor, args.workers, PROG)
        finally:
            executor.close()
    else:
        print(f"{PROG}: nothing to run: all {len(plan.jobs)} runs are finished in {plan.out}", file=sys.stderr)
    files = write_figure(plan, budget_line, command)
    print((plan.out / figure.name.value / "summary.md").read_text())
    print(
        f"{PROG}: done in {duration(time.perf_counter() - started)}: " + ", ".join(str(f) for f in files),
        file=sys.stderr,
    )
    return 0


def write_figure(plan: Plan, budget_line: str, command: str) -> list[Path]:
    """results.csv, summary.csv, FIGURE.png and summary.md (and the trajectories' paths.csv) under DIR/FIGURE."""
    from rl.experiments.plots import draw

    figure = plan.figure
    folder = plan.out / figure.name.value
    folder.mkdir(parents=True, exist_ok=True)
    rows = result_rows(plan)
    summaries = summary_rows(rows)
    files = [folder / "results.csv", folder / "summary.csv", folder / f"{figure.name.value}.png", folder / "summary.md"]
    write_csv(files[0], rows, RESULT_COLUMNS)
    write_csv(files[1], summaries, SUMMARY_COLUMNS)
    note = f"{budget_line}; {_shown(figure)}"
    paths = None
    if figure.name is FigureName.TRAJECTORIES:
        paths = _first_paths(plan)
        files.append(folder / "paths.csv")
        write_bytes_atomic(files[-1], _paths_csv(plan))
    draw(figure, summaries, rows, note, files[2], smooth=plan.budget.smooth, paths=paths)
    write_bytes_atomic(files[3], _summary_md(plan, budget_line, command, summaries, rows).encode())
    return files


def _shown(figure: FigureSpec) -> str:
    """What the figure's plot shows, in a few words (under its title)."""
    if figure.trains_only:
        return "the learners' stochastic policies as trained; mean over seeds in its 95 % band (Student t)"
    if figure.name is FigureName.TRAJECTORIES:
        return "the first scheme's seed-0 policy in its first held-out evaluation world"
    return "learners with their sampled (stochastic) policy, as trained; mean ± 95 % CI over seeds (Student t)"


def _summary_md(plan: Plan, budget_line: str, command: str, summaries: list[dict], rows: list[dict]) -> str:
    figure = plan.figure
    slots = plan.budget.slots
    if figure.trains_only:
        how = (
            "Each learner's curve is python -m rl.train runs of its own, one per seed: the training episodes of its "
            "stochastic policy (metrics.csv)."
        )
    else:
        how = (
            "Each learner point is a python -m rl.train run of its own; every point of seed s is evaluated on the "
            f"held-out worlds of seed {EVAL_SEED_OFFSET} + s. Learners are shown with their sampled (stochastic) "
            "policy, as trained (their deterministic decision, rl.decision, is the second table)."
        )
    lines = [
        f"# {figure.title} ({figure.paper})",
        "",
        f"`{command}`",
        "",
        f"{budget_line[0].upper()}{budget_line[1:]}. {how} Mean ± 95 % confidence interval over seeds (Student t); "
        f"energies in J per episode of {slots} slots, rewards per agent and slot.",
        "",
        markdown(figure, summaries, rows),
    ]
    return "\n".join(lines)


def _trajectory_entries(plan: Plan) -> list[Any]:
    return [e for e in plan.entries if e.evaluation is not None and e.evaluation.record_paths]


def _first_paths(plan: Plan) -> dict[str, Any]:
    """The recorded paths of the first scheme's first seed, per action."""
    import json

    entry = _trajectory_entries(plan)[0]
    held = json.loads((plan.out / entry.evaluation.rel_path).read_text())["results"]
    return {action: part["paths"] for action, part in held.items()}


def _paths_csv(plan: Plan) -> bytes:
    """Every recorded path: per scheme, action, seed and world, the UEs (slot empty) and each UAV per slot."""
    import json

    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(PATHS_COLUMNS)
    for entry in _trajectory_entries(plan):
        held = json.loads((plan.out / entry.evaluation.rel_path).read_text())["results"]
        for action, part in held.items():
            paths = part["paths"]
            for world, ues in enumerate(paths["ue_xy_m"]):
                for k, (x, y) in enumerate(ues):
                    writer.writerow((entry.scheme.key, action, entry.seed, world, "ue", k, "", x, y))
            for world, slots in enumerate(paths["uav_xy_m"]):
                for slot, uavs in enumerate(slots):
                    for m, (x, y) in enumerate(uavs):
                        writer.writerow((entry.scheme.key, action, entry.seed, world, "uav", m, slot, x, y))
    return text.getvalue().encode()


def main(argv: list[str] | None = None) -> int:
    given = list(sys.argv[1:] if argv is None else argv)
    command = shlex.join(["python", "-m", "rl.experiments", *given])
    return run_cli(build_parser(), given, lambda args: _run(args, command))


if __name__ == "__main__":
    raise SystemExit(main())
