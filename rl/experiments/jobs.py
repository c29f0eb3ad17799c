"""What one job does where it runs (a worker process, a Ray task, or this process): a training run through
rl.trainer.Trainer, exactly as python -m rl.train runs it, or an evaluation written to its JSON file.

A learner is evaluated twice on the same held-out worlds: with its sampled (stochastic) actions, the policy
as it was trained and the figures' main number (MADDPG: its actor's actions plus the exploration noise it was
trained with last, rl.rollout.PolicyController), as rl.evaluate and the trainer's summary.json evaluate it by
default, the sampling from the evaluation seed's own stream (rl.trainer.sampling_seed: the numbers of the
earlier global-RNG seeding, same seed); and with its deterministic decision (rl.decision, ``--action
decision``; the rows were the mean actions before issue 17, which are far worse). The flight figure's and the
trajectories' UAV paths are recorded per slot through mec.episode.run_episode's hooks.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mec.cli import interrupts_raised
from mec.config_io import from_jsonable, write_json_atomic
from rl.experiments.plan import LEARNER_ACTIONS, RUNS_DIR, EvalJob, Job, TrainJob
from rl.policy_action import PolicyAction

BASELINE_ACTION = "own"


@dataclass(frozen=True)
class JobDone:
    """A finished job: its wall time, and the CPU time of its process (what it cost when the cores are shared)."""

    name: str
    wall_s: float
    cpu_s: float


def init_worker() -> None:
    """A worker process's start: one torch thread, OpenMP threads that sleep when they wait (two workers on two
    cores would otherwise stall each other at every barrier), and Ctrl-C left to the parent, which stops its
    workers itself (SIGTERM: a training stops between its checkpoint's files); and, on Linux, a SIGTERM of its
    own should the parent die without stopping it (killed), so that no worker trains on alone."""
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _end_with_parent()
    import torch

    torch.set_num_threads(1)


def _end_with_parent() -> None:
    """prctl(PR_SET_PDEATHSIG, SIGTERM) where the C library has it (Linux); elsewhere nothing."""
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        prctl = libc.prctl
    except (OSError, AttributeError):
        return
    PR_SET_PDEATHSIG = 1
    prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the call took effect
        os.kill(os.getpid(), signal.SIGTERM)


def run_job(job: Job, out: str) -> JobDone:
    """Run job with its files under out; SIGINT and SIGTERM stop it cleanly (mec.cli.Interrupted)."""
    started, cpu = time.perf_counter(), time.process_time()
    with interrupts_raised():
        if isinstance(job, TrainJob):
            _train(job, Path(out))
        else:
            _evaluate(job, Path(out))
    return JobDone(job.name, time.perf_counter() - started, time.process_time() - cpu)


def _train(job: TrainJob, out: Path) -> None:
    from rl.config import TrainConfig
    from rl.trainer import CHECKPOINT, Trainer

    run_dir = out / job.rel_dir
    trainer = Trainer(
        TrainConfig.from_json(job.config_json), run_dir, resume=(run_dir / CHECKPOINT).is_file(), progress=False
    )
    try:
        trainer.run()
    finally:
        trainer.close()


def _evaluate(job: EvalJob, out: Path) -> None:
    from mec.core import EnvConfig
    from rl.baselines import Baseline, controller_for
    from rl.trainer import CHECKPOINT, load_policy, policy_controller

    results: dict[str, Any] = {}
    if job.run is not None:
        config, ue, uav = load_policy(out / RUNS_DIR / job.run / CHECKPOINT)
        env = config.env.with_flight(job.flight)
        for name, action in LEARNER_ACTIONS:
            # Sampled from the evaluation seed's own stream (rl.trainer.sampling_seed), as rl.evaluate samples.
            controller = policy_controller(ue, uav, PolicyAction(action), env.partition, job.seed)
            results[name] = _episode(env, controller, job)
    else:
        assert job.env_json is not None and job.policy is not None
        env = from_jsonable(EnvConfig, json.loads(job.env_json))
        results[BASELINE_ACTION] = _episode(env, controller_for(Baseline(job.policy), job.seed), job)
    write_json_atomic(out / job.rel_path, {"key": job.key, "results": results})


def _episode(env: Any, controller: Any, job: EvalJob) -> dict[str, Any]:
    """One batched episode on the job's held-out worlds (rl.trainer.evaluation_episode's), its figures as
    means over the worlds, its wall time, and with record_paths the UE map and every UAV's true path."""
    from mec.core import MecCore
    from mec.episode import SlotRecord, run_episode
    from rl.trainer import EVAL_STREAM, derived_seed, evaluation_episode

    started = time.perf_counter()
    paths: dict[str, Any] = {}
    if not job.record_paths:
        summary = evaluation_episode(env, controller, job.worlds, job.seed)
    else:
        core = MecCore(env, num_worlds=job.worlds)
        uav_xy: list[Any] = []

        def on_reset() -> None:
            paths["region_m"] = env.params.region_size_m
            paths["ue_xy_m"] = core.ue_xy_m.round(2).tolist()
            uav_xy.append(core.fleet.true_xy_m().copy())

        def on_slot(record: SlotRecord) -> None:
            uav_xy.append(record.flight.pos_xyz_m[..., :2].copy())

        try:
            summary = run_episode(
                core, controller, derived_seed(job.seed, EVAL_STREAM), on_reset=on_reset, on_slot=on_slot
            )
        finally:
            core.close()
        # (worlds, slots + 1, M, 2): the start, then each slot's end.
        paths["uav_xy_m"] = np.stack(uav_xy, axis=1).round(2).tolist()
    figures = summary.mean()
    figures.pop("slots")
    return {"figures": figures, "wall_s": time.perf_counter() - started, **({"paths": paths} if paths else {})}
