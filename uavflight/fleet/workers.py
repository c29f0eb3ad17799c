"""The fleet backend that flies the RUCKIG chain in worker processes, each a ``FlightChain`` for a slice of worlds.

Nearly all of a RUCKIG slot is per-frame pymavlink work under the GIL, so the way to use a second core
is a second process. A ``ChainWorker`` starts one (spawned, so it never inherits the parent's torch or
threads), builds its chain there, and serves reset / step / named-values requests over a pipe. ``begin``
sends a step and returns at once, so the caller can compute the slot's MEC outcome while the workers
fly; ``finish`` collects the result. An exception in a worker comes back as a WorkerError carrying the
worker's traceback.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import signal
import threading
import traceback
from collections.abc import Iterator
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavflight.energy import RotorcraftPowerParams
from uavflight.fleet.chain import FlightChain
from uavflight.fleet.config import FleetConfig
from uavflight.fleet.slot_flight import SlotFlight
from uavflight.guidance.limits import KinematicLimits


class WorkerError(RuntimeError):
    """A worker process failed; the message holds its traceback."""


def _serve(conn: Connection, chain_args: dict[str, Any]) -> None:
    # Ctrl-C in a terminal signals the whole process group: the parent stops its workers (close(), or the
    # pipe's end), so a worker takes no part in it and prints no traceback of its own.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    chain = FlightChain(**chain_args)
    while True:
        try:
            request, payload = conn.recv()
        except EOFError:
            return
        try:
            if request == "close":
                chain.close()
                conn.send(("ok", None))
                return
            if request == "reset":
                xy, seeds = payload
                reply: Any = chain.reset(xy, seeds)
            elif request == "step":
                reply = chain.step(payload)
            elif request == "named":
                chain.send_named_values(payload)
                reply = None
            elif request == "counts":
                reply = chain.link_counts()
            else:
                raise ValueError(f"unknown request {request!r}")
            conn.send(("ok", reply))
        except Exception:  # every failure goes back to the parent, with its traceback
            conn.send(("error", traceback.format_exc()))


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored in the block, in the main thread (the only one that may set it); an interpreter started
    meanwhile inherits the ignoring and keeps it, and a SIGINT that arrives meanwhile is lost to this one."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class ChainWorker:
    """One spawned process running a FlightChain (see the module docstring)."""

    def __init__(self, chain_args: dict[str, Any]) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(target=_serve, args=(child, chain_args), daemon=True)
        with _sigint_ignored():  # inherited by the new interpreter: no traceback while it starts up either
            self._process.start()
        child.close()
        self._pending = False

    def _call(self, request: str, payload: Any = None) -> Any:
        self.begin(request, payload)
        return self.finish()

    def begin(self, request: str, payload: Any = None) -> None:
        if self._pending:
            raise RuntimeError("a request is already in flight")
        self._conn.send((request, payload))
        self._pending = True

    def finish(self) -> Any:
        try:
            status, reply = self._conn.recv()
        except (EOFError, ConnectionError):
            self._process.join(timeout=1)
            raise WorkerError(f"flight worker {self._process.pid} died (exit code {self._process.exitcode})") from None
        finally:
            self._pending = False
        if status == "error":
            raise WorkerError(f"flight worker {self._process.pid} failed:\n{reply}")
        return reply

    def reset(self, uav_xy_m: np.ndarray, seeds: tuple[np.random.SeedSequence, ...]) -> Any:
        return self._call("reset", (uav_xy_m, seeds))

    def named_values(self, values: dict[str, np.ndarray]) -> None:
        self._call("named", values)

    def counts(self) -> dict[str, np.ndarray]:
        return self._call("counts")

    def close(self) -> None:
        if self._process.is_alive():
            try:
                if self._pending:
                    self.finish()
                self._call("close")
            except (WorkerError, OSError, BrokenPipeError):
                pass
            self._process.join(timeout=5)
            if self._process.is_alive():
                self._process.kill()
        self._conn.close()


class WorkerChains:
    """The RUCKIG chain in ``workers`` processes, each flying a slice of whole worlds
    (``uavflight.fleet.backend.FlightBackend``)."""

    in_process = False

    def __init__(
        self,
        workers: int,
        sysids: list[int],
        *,
        num_uavs: int,
        limits: KinematicLimits,
        slot_s: float,
        power: RotorcraftPowerParams,
        config: FleetConfig,
    ) -> None:
        num_worlds = len(sysids) // num_uavs
        chunks = np.array_split(np.arange(num_worlds), workers)
        self._worlds = [slice(c[0], c[-1] + 1) for c in chunks]
        self._rows = [np.arange(c[0] * num_uavs, (c[-1] + 1) * num_uavs) for c in chunks]
        common = {"num_uavs": num_uavs, "limits": limits, "slot_s": slot_s, "power": power, "config": config}
        self._workers = [ChainWorker({"sysids": [sysids[i] for i in rows], **common}) for rows in self._rows]

    def reset(
        self, uav_xy_m: NDArray[np.float64], seeds: tuple[np.random.SeedSequence, ...]
    ) -> tuple[tuple[NDArray, NDArray], tuple[NDArray, NDArray]]:
        # Each worker gets its own worlds' seeds: how the worlds are split changes no number.
        for worker, rows, worlds in zip(self._workers, self._rows, self._worlds, strict=True):
            worker.begin("reset", (uav_xy_m[rows], seeds[worlds]))
        states = [worker.finish() for worker in self._workers]
        true = tuple(np.concatenate([s[0][i] for s in states]) for i in range(2))
        known = tuple(np.concatenate([s[1][i] for s in states]) for i in range(2))
        return true, known

    def begin_step(self, accel_cmd_xy_mps2: NDArray[np.float64]) -> None:
        for worker, rows in zip(self._workers, self._rows, strict=True):
            worker.begin("step", accel_cmd_xy_mps2[rows])

    def finish_step(self) -> SlotFlight:
        return SlotFlight.concatenate([worker.finish() for worker in self._workers])

    def send_named_values(self, values: dict[str, NDArray[np.float64]]) -> None:
        for worker, rows in zip(self._workers, self._rows, strict=True):
            worker.named_values({k: v[rows] for k, v in values.items()})

    def link_counts(self) -> dict[str, NDArray[np.int64]]:
        parts = [worker.counts() for worker in self._workers]
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    def close(self) -> None:
        for worker in self._workers:
            worker.close()
        self._workers = []
