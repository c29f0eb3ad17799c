"""Where the jobs run, and the loop that feeds them: ``local`` (this machine: in this process with one
worker, else a process pool of --workers, spawned) or ``ray`` (Ray tasks of one CPU each, on the cluster at
--address or on a local Ray started with --workers CPUs).

Each job is seeded from its own configuration (rl.experiments.plan), so the executor and the worker count
change no number, only the wall time. The loop submits every job whose inputs are finished (an evaluation
waits for its training), longest first, prints a line per finished job on stderr (which, how long, how many
left, an ETA from rl.experiments.costs scaled by how the finished jobs compared with their estimates), and on
Ctrl-C or SIGTERM stops the running jobs cleanly (a training between its checkpoint's files) and says how to
go on: the same command again, which reuses whatever finished.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import Any, Protocol

from mec.cli import Interrupted
from mec.progress import duration
from rl.experiments.costs import COSTS
from rl.experiments.jobs import JobDone, init_worker, run_job
from rl.experiments.plan import EvalJob, Job, JobState, Plan, TrainJob

#: Environment every Ray task gets (init_worker's, for processes this one does not start).
RAY_ENV = {"OMP_WAIT_POLICY": "PASSIVE", "OMP_NUM_THREADS": "1"}
CLUSTER_EXTRA = "pip install -e '.[cluster]'"


#: How long a stopped worker has to end cleanly before it is killed (a training ends at its next episode).
STOP_GRACE_S = 60.0


def _signal(pid: int, signum: int) -> None:
    try:
        os.kill(pid, signum)
    except ProcessLookupError:  # it ended between the listing and the signal
        pass


class ExecutorKind(Enum):
    LOCAL = "local"
    RAY = "ray"


class Executor(Protocol):
    """submit a job, get a handle; wait for some handles to finish; result of a finished one (its exception
    raised); stop the running or queued handles (a training between its checkpoint's files); close."""

    def submit(self, job: Job) -> Any: ...

    def wait(self, handles: list[Any]) -> list[Any]: ...

    def result(self, handle: Any) -> JobDone: ...

    def stop(self, handles: list[Any]) -> None: ...

    def close(self) -> None: ...


class SerialExecutor:
    """One worker: each job runs in this process when it is waited for (no pool to start)."""

    def __init__(self, out: Path) -> None:
        self.out = str(out)
        self._results: dict[int, JobDone | BaseException] = {}

    def submit(self, job: Job) -> Job:
        return job

    def wait(self, handles: list[Any]) -> list[Any]:
        job = handles[0]
        try:
            self._results[id(job)] = run_job(job, self.out)
        except Exception as exc:
            self._results[id(job)] = exc
        return [job]

    def result(self, handle: Any) -> JobDone:
        outcome = self._results.pop(id(handle))
        if isinstance(outcome, BaseException):
            raise outcome
        return outcome

    def stop(self, handles: list[Any]) -> None:
        pass  # the one job ran in this process, where the interrupt arrived

    def close(self) -> None:
        pass


class PoolExecutor:
    """A process pool of workers (spawned: no state of this process is inherited; rl.experiments.jobs.init_worker)."""

    def __init__(self, out: Path, workers: int) -> None:
        self.out = str(out)
        self.pool = cf.ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=init_worker
        )

    def submit(self, job: Job) -> cf.Future:
        return self.pool.submit(run_job, job, self.out)

    def wait(self, handles: list[Any]) -> list[Any]:
        done, _ = cf.wait(handles, return_when=cf.FIRST_COMPLETED)
        return list(done)

    def result(self, handle: Any) -> JobDone:
        return handle.result()

    def stop(self, handles: list[Any]) -> None:
        """Cancel what is queued; SIGTERM the workers (each of them a child of this process), which stops a
        training between its files (mec.cli.Interrupted) and ends an idle worker; wait for them up to
        STOP_GRACE_S, then SIGKILL any still alive, so that the sweep always ends and leaves no worker behind
        (a training killed so loses at most the episode since its last checkpoint)."""
        self.pool.shutdown(wait=False, cancel_futures=True)
        children = [child for child in multiprocessing.active_children() if child.pid is not None]
        for child in children:
            _signal(child.pid, signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for child in children:
            child.join(timeout=max(deadline - time.monotonic(), 0.0))
        for child in children:
            if child.is_alive():
                _signal(child.pid, signal.SIGKILL)
                child.join(timeout=5.0)
        self.pool.shutdown(wait=True)

    def close(self) -> None:
        self.pool.shutdown(wait=True)


class RayExecutor:
    """Ray tasks of one CPU each: on the cluster at address (every node needs this project installed and DIR
    on a file system it sees), or on a Ray started here with workers CPUs."""

    def __init__(self, out: Path, workers: int, address: str | None) -> None:
        try:
            import ray
        except ImportError:
            raise ValueError(f"--executor ray: ray is not installed here; {CLUSTER_EXTRA}") from None
        import logging

        self.ray = ray
        self.out = str(out)
        self.started = not ray.is_initialized()
        if self.started:
            options: dict[str, Any] = {"address": address} if address else {"num_cpus": workers}
            ray.init(
                **options,
                runtime_env={"env_vars": RAY_ENV},
                include_dashboard=False,
                log_to_driver=False,
                logging_level=logging.WARNING,
            )
        self.task = ray.remote(num_cpus=1, max_retries=0)(_ray_job)

    def submit(self, job: Job) -> Any:
        return self.task.remote(job, self.out)

    def wait(self, handles: list[Any]) -> list[Any]:
        done, _ = self.ray.wait(handles, num_returns=1)
        return list(done)

    def result(self, handle: Any) -> JobDone:
        try:
            return self.ray.get(handle)
        except self.ray.exceptions.RayTaskError as exc:
            cause = exc.as_instanceof_cause()
            raise (cause.cause if getattr(cause, "cause", None) is not None else cause) from None

    def stop(self, handles: list[Any]) -> None:
        """ray.cancel: a queued task never starts, a running one gets a KeyboardInterrupt (mec.cli.Interrupted)."""
        for handle in handles:
            self.ray.cancel(handle)

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()


def _ray_job(job: Job, out: str) -> JobDone:
    import torch

    torch.set_num_threads(1)
    return run_job(job, out)


def make_executor(kind: ExecutorKind, out: Path, workers: int, address: str | None) -> Executor:
    if kind is ExecutorKind.RAY:
        return RayExecutor(out, workers, address)
    return SerialExecutor(out) if workers == 1 else PoolExecutor(out, workers)


def run_plan(
    plan: Plan,
    executor: Executor,
    workers: int,
    prog: str,
    report: Callable[[str], None] = lambda line: print(line, file=sys.stderr, flush=True),
) -> list[Job]:
    """Run every job of plan not finished in its folder; the jobs run, in the order they finished."""
    todo = [job for job in plan.jobs if plan.state(job) is not JobState.DONE]
    estimate = {job.name: plan.remaining_s(job) for job in todo}
    waiting = {job.name: job for job in todo}
    trained = {job.name for job in plan.jobs if isinstance(job, TrainJob)} - set(waiting)
    running: dict[Any, Job] = {}
    finished: list[Job] = []
    estimated_done, actual_done = 0.0, 0.0
    started = time.perf_counter()

    def ready(job: Job) -> bool:
        return not isinstance(job, EvalJob) or job.run is None or job.run in trained

    def submit_ready() -> None:
        for job in sorted((j for j in waiting.values() if ready(j)), key=lambda j: -estimate[j.name]):
            running[executor.submit(job)] = job
            del waiting[job.name]

    try:
        submit_ready()
        while running:
            for handle in executor.wait(list(running)):
                job = running.pop(handle)
                try:
                    done = executor.result(handle)
                except Exception as exc:
                    raise _failed(job, exc) from None
                finished.append(job)
                if isinstance(job, TrainJob):
                    trained.add(job.name)
                estimated_done += estimate[job.name]
                actual_done += done.wall_s
                left = [estimate[j.name] for j in (*waiting.values(), *running.values())]
                pace = actual_done / estimated_done if estimated_done > 0 else 1.0
                eta = COSTS.sweep_s(left, workers) * pace - COSTS.worker_start_s if left else 0.0
                report(
                    f"{prog}: [{len(finished)}/{len(todo)}] {job.describe()}: {done.wall_s:.0f} s "
                    f"(CPU {done.cpu_s:.0f} s, estimated {estimate[job.name]:.0f} s); {len(left)} left"
                    + (f", about {duration(max(eta, 0.0))} to go" if left else "")
                    + f"; {duration(time.perf_counter() - started)} so far"
                )
            submit_ready()
    except KeyboardInterrupt as exc:
        executor.stop(list(running))
        raise Interrupted.of(
            exc,
            f"{len(finished)} of {len(todo)} runs finished in this call, kept in {plan.out} with those before; "
            "the same command continues the sweep (a training from its last checkpoint)",
        ) from None
    except BaseException:
        executor.stop(list(running))
        raise
    return finished


def _failed(job: Job, exc: BaseException) -> Exception:
    """A job's error, naming the job; bad input stays a ValueError (exit 2), anything else a failure (exit 1)."""
    message = f"{job.describe()}: {' '.join(str(exc).split()) or type(exc).__name__}"
    return ValueError(message) if isinstance(exc, ValueError) else RuntimeError(f"{type(exc).__name__}: {message}")
