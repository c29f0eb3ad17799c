"""The runs a figure needs: training runs (each a run folder of python -m rl.train under DIR/runs/) and
evaluations (each a JSON file under DIR/evals/), every one named by what it is and a hash of its whole
configuration, so that a run already finished in DIR is found and reused (a sweep that stopped continues
where it stopped, and figures that need the same run share it).

Seeds: a learner's point of seed s trains with ``--seed s``; every scheme's point of seed s is evaluated on
the worlds of seed ``EVAL_SEED_OFFSET + s`` (rl.trainer.evaluation_episode: its evaluation stream), which no
training iteration draws from (iteration i of seed s draws from stream (s, i); the trainer's own final
evaluation from (s, its evaluation stream)): held out, and the same worlds for every scheme of seed s.
Every job runs on one core (one torch thread, the flight chain in its own process), seeded from its own
configuration alone: its numbers do not depend on the executor, the worker count or the order of the jobs.
"""

from __future__ import annotations

import hashlib
import json
import shlex
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from mec.config_io import to_jsonable
from rl.config import TrainConfig
from rl.experiments.costs import COSTS
from rl.experiments.figures import FLIGHT_TRAIN_MODES, FigureName, FigureSpec, Override, Point
from rl.experiments.presets import Budget
from rl.experiments.schemes import Scheme
from uavflight.fleet.config import FlightMode

RUNS_DIR, EVALS_DIR = "runs", "evals"
EVAL_SEED_OFFSET = 10_000
#: Bumped when an evaluation's JSON changes its meaning, so that older files are not reused.
EVAL_FORMAT = "uavmec-experiments-eval-v1"
#: A learner's evaluations: the name of its rows (results.csv's action) and how the policy acts in each
#: (rl.policy_action.PolicyAction's value). Part of a learner evaluation's key, so that an evaluation made with
#: other actions (the mean actions, before issue 17) is made again rather than reused.
LEARNER_ACTIONS = (("sampled", "sample"), ("decision", "decision"))
#: Every job on one core (module docstring): fixed in each run's config, so its numbers are the executor's none.
ONE_CORE: tuple[Override, ...] = (("rollout_threads", "1"), ("update_threads", "1"), ("env.fleet.workers", "1"))
#: The scheme whose configuration gives a non-learning scheme's environment (the learners' partition rule).
BASELINE_ENV_ALGO = "bmappo"


def short_hash(payload: object) -> str:
    """Ten hex digits of the SHA-256 of payload as canonical JSON."""
    text = json.dumps(to_jsonable(payload), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:10]


class JobState(Enum):
    DONE = "done"  # finished in DIR: reused
    RESUME = "resume"  # a training interrupted after a checkpoint: continued from it
    NEW = "new"


@dataclass(frozen=True)
class TrainJob:
    """One python -m rl.train run: argv (without --out) is its command line, config_json what it trains."""

    name: str
    scheme: str
    argv: tuple[str, ...]
    config_json: str
    flight: FlightMode
    estimate_s: float

    @property
    def rel_dir(self) -> str:
        return f"{RUNS_DIR}/{self.name}"

    def command(self, out: Path) -> str:
        return shlex.join(["python", "-m", "rl.train", *self.argv, "--out", str(out / self.rel_dir)])

    def describe(self) -> str:
        return f"train {self.rel_dir}"


@dataclass(frozen=True)
class EvalJob:
    """One evaluation on seed's held-out worlds: of a training run's checkpoint (run: its name; both the
    sampled and the mean-action policy) or of a non-learning policy in the environment env_json."""

    name: str
    scheme: str
    run: str | None
    policy: str | None
    env_json: str | None
    flight: FlightMode
    worlds: int
    seed: int
    record_paths: bool
    estimate_s: float

    @property
    def rel_path(self) -> str:
        return f"{EVALS_DIR}/{self.name}.json"

    @property
    def key(self) -> dict:
        """What the evaluation is; a file whose key differs is not this evaluation."""
        return {
            "format": EVAL_FORMAT,
            "run": self.run,
            "policy": self.policy,
            "env": None if self.env_json is None else json.loads(self.env_json),
            "flight": self.flight.value,
            "worlds": self.worlds,
            "seed": self.seed,
            "record_paths": self.record_paths,
            "actions": [list(a) for a in LEARNER_ACTIONS] if self.run is not None else None,
        }

    def describe(self) -> str:
        what = f"{RUNS_DIR}/{self.run}" if self.run else f"the {self.policy} policy"
        return (
            f"evaluate {what} in {self.flight.value} flight on {self.worlds} worlds of seed {self.seed} "
            f"({self.rel_path})"
        )


Job = TrainJob | EvalJob


@dataclass(frozen=True)
class Entry:
    """One scheme x point x seed of the figure: the jobs that make its rows (convergence: training only)."""

    scheme: Scheme
    point: Point
    x_value: str  # the point's, or the flight figure's evaluation flight mode
    seed: int
    train_flight: FlightMode | None
    eval_flight: FlightMode | None
    train: TrainJob | None
    evaluation: EvalJob | None


@dataclass(frozen=True)
class Plan:
    figure: FigureSpec
    budget: Budget
    out: Path
    entries: tuple[Entry, ...]
    jobs: tuple[Job, ...]  # each once, trainings first

    def state(self, job: Job) -> JobState:
        return job_state(self.out, job)

    def remaining_s(self, job: Job) -> float:
        """The job's estimate, less the share of a training's episodes that its folder already holds."""
        state = self.state(job)
        if state is JobState.DONE:
            return 0.0
        if state is JobState.NEW or not isinstance(job, TrainJob):
            return job.estimate_s
        from rl.trainer import METRICS

        with (self.out / job.rel_dir / METRICS).open() as handle:
            done = max(sum(1 for _ in handle) - 1, 0)
        return job.estimate_s * max(1.0 - done / self.budget.episodes, 0.0)


def _train_argv(
    scheme: Scheme, flight: FlightMode, budget: Budget, seed: int, point: Point, user: tuple[str, ...]
) -> tuple[str, ...]:
    argv = ["--algo", scheme.key if scheme.learner else BASELINE_ENV_ALGO, "--flight", flight.value]
    argv += ["--episodes", str(budget.episodes), "--n-envs", str(budget.n_envs)]
    argv += ["--episode-length", str(budget.slots), "--eval-episodes", str(budget.eval_worlds), "--seed", str(seed)]
    for path, value in ONE_CORE:
        argv += ["--set", f"{path}={value}"]
    argv += user
    for path, value in point.overrides:
        argv += ["--set", f"{path}={value}"]
    return (*argv, "--no-progress")


def train_config(argv: tuple[str, ...]) -> TrainConfig:
    """The TrainConfig python -m rl.train builds from argv (its own parser and rules; ValueError if it refuses)."""
    from rl import train

    return train.config_from_args(train.build_parser().parse_args(list(argv)))


#: What the sweep sets itself, and the flag of rl.experiments that chooses it.
SWEEP_PATHS = {
    "algo": "the figure's schemes (--schemes)",
    "seed": "--seeds",
    "episodes": "--preset",
    "n_envs": "--preset",
    "eval_episodes": "--preset",
    "env.params.scenario.num_slots": "--preset",
    "env.fleet.mode": "--flight",
}


def user_argv(config_file: Path | None, sets: list[tuple[str, str]], figure: FigureSpec) -> tuple[str, ...]:
    """The user's --config and --set as rl.train arguments; a --set of a path the figure sweeps, or that the
    sweep sets from its own flags, is refused naming it."""
    argv: list[str] = []
    if config_file is not None:
        argv += ["--config", str(config_file)]
    for path, value in sets:
        if path in figure.swept_paths:
            raise ValueError(f"--set {path}={value}: the {figure.name.value} figure sets {path} itself")
        if path in SWEEP_PATHS:
            raise ValueError(f"--set {path}={value}: the sweep sets {path} from {SWEEP_PATHS[path]}")
        argv += ["--set", f"{path}={value}"]
    return tuple(argv)


def build_plan(
    figure: FigureSpec,
    schemes: tuple[Scheme, ...],
    budget: Budget,
    flight: FlightMode,
    out: Path,
    user: tuple[str, ...] = (),
) -> Plan:
    """Every entry and job of the figure (module docstring), with their estimated seconds."""
    entries: list[Entry] = []
    jobs: dict[str, Job] = {}
    record = figure.name is FigureName.TRAJECTORIES
    for point in figure.points():
        for s in schemes:
            for seed in range(budget.seeds):
                for train_flight, eval_flight in _flights(figure, s, flight):
                    train = None
                    if s.learner:
                        train = _train_job(s, train_flight, budget, seed, point, user)
                        jobs.setdefault(train.name, train)
                    evaluation = None
                    if eval_flight is not None:
                        evaluation = _eval_job(s, train, eval_flight, budget, seed, point, user, record)
                        jobs.setdefault(evaluation.name, evaluation)
                    x = eval_flight.value if figure.name is FigureName.FLIGHT and eval_flight else point.x_value
                    entries.append(Entry(s, point, x, seed, train_flight, eval_flight, train, evaluation))
    ordered = sorted(jobs.values(), key=lambda j: isinstance(j, EvalJob))
    return Plan(figure, budget, out, tuple(entries), tuple(ordered))


def _flights(figure: FigureSpec, s: Scheme, flight: FlightMode) -> list[tuple[FlightMode | None, FlightMode | None]]:
    """(train flight, evaluation flight) pairs of a scheme's entry: the flight figure trains in each mode and
    evaluates in each; the convergence figure evaluates nothing; every other figure flies --flight."""
    if figure.name is FigureName.FLIGHT:
        evals = [FlightMode(x) for x in figure.x_values]
        trains: list[FlightMode | None] = list(FLIGHT_TRAIN_MODES) if s.learner else [None]
        return [(t, e) for t in trains for e in evals]
    if figure.trains_only:
        return [(flight, None)]
    return [(flight if s.learner else None, flight)]


def _scenario(config: TrainConfig) -> tuple[int, int]:
    scenario = config.env.params.scenario
    return scenario.num_ues, scenario.num_uavs


def _train_job(
    s: Scheme, flight: FlightMode, budget: Budget, seed: int, point: Point, user: tuple[str, ...]
) -> TrainJob:
    argv = _train_argv(s, flight, budget, seed, point, user)
    config = train_config(argv)
    k, m = _scenario(config)
    name = f"{s.key}-{flight.value}-K{k}-M{m}-seed{seed}-{short_hash(config)}"
    slots = budget.episodes * budget.slots
    # The trainer's own final evaluation (summary.json): the mean-action pass only, half a learner's evaluation.
    final = COSTS.eval_s(None, k, m, flight, budget.eval_worlds * budget.slots) / 2
    estimate = COSTS.train_s(s.key, k, m, flight, slots) + final
    return TrainJob(name, s.key, argv, config.to_json(), flight, estimate)


def _eval_job(
    s: Scheme,
    train: TrainJob | None,
    flight: FlightMode,
    budget: Budget,
    seed: int,
    point: Point,
    user: tuple[str, ...],
    record: bool,
) -> EvalJob:
    eval_seed = EVAL_SEED_OFFSET + seed
    if train is not None:
        config = TrainConfig.from_json(train.config_json)
        run, policy, env_json = train.name, None, None
    else:
        config = train_config(_train_argv(s, flight, budget, seed, point, user))
        run, policy, env_json = None, s.key, json.dumps(to_jsonable(config.env.with_flight(flight)))
    k, m = _scenario(config)
    job = EvalJob("", s.key, run, policy, env_json, flight, budget.eval_worlds, eval_seed, record, 0.0)
    name = f"{s.key}-{flight.value}-K{k}-M{m}-seed{seed}-{short_hash(job.key)}"
    estimate = COSTS.eval_s(policy, k, m, flight, budget.eval_worlds * budget.slots)
    return EvalJob(name, s.key, run, policy, env_json, flight, budget.eval_worlds, eval_seed, record, estimate)


# --------------------------------------------------------------------------------------------------
# What is finished in DIR


def job_state(out: Path, job: Job) -> JobState:
    """Whether job is finished in out (reused), interrupted after a checkpoint (continued), or not begun;
    ValueError where out holds something of the job's name that is not this job."""
    from rl.trainer import CHECKPOINT, CONFIG, SUMMARY

    if isinstance(job, TrainJob):
        run = out / job.rel_dir
        if (run / CONFIG).is_file():
            held = TrainConfig.from_file(run / CONFIG)
            if held != TrainConfig.from_json(job.config_json):
                raise ValueError(f"{run}: its {CONFIG} is not the run this sweep needs there; move the folder away")
        if (run / SUMMARY).is_file():
            return JobState.DONE
        return JobState.RESUME if (run / CHECKPOINT).is_file() else JobState.NEW
    path = out / job.rel_path
    if not path.is_file():
        return JobState.NEW
    try:
        held = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return JobState.NEW  # written atomically, so only a file of someone else's: evaluated again
    return JobState.DONE if isinstance(held, dict) and held.get("key") == job.key else JobState.NEW
