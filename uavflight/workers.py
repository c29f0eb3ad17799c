"""Worker processes that each fly a ``FlightChain`` for a slice of the fleet's worlds.

Nearly all of a RUCKIG slot is per-frame pymavlink work under the GIL, so the way to use a second core
is a second process. A ``ChainWorker`` starts one (spawned, so it never inherits the parent's torch or
threads), builds its chain there, and serves reset / step / named-values requests over a pipe. ``begin``
sends a step and returns at once, so the caller can compute the slot's MEC outcome while the workers
fly; ``finish`` collects the result. An exception in a worker comes back as a WorkerError carrying the
worker's traceback.
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from multiprocessing.connection import Connection
from typing import Any

import numpy as np


class WorkerError(RuntimeError):
    """A worker process failed; the message holds its traceback."""


def _serve(conn: Connection, chain_args: dict[str, Any]) -> None:
    from uavflight.chain import FlightChain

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
                xy, seed = payload
                chain.reset(xy, seed)
                reply: Any = (chain.true_state_xyz(), chain.known_state_xyz())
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


class ChainWorker:
    """One spawned process running a FlightChain (see the module docstring)."""

    def __init__(self, chain_args: dict[str, Any]) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(target=_serve, args=(child, chain_args), daemon=True)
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

    def reset(self, uav_xy_m: np.ndarray, seed: np.random.SeedSequence) -> Any:
        return self._call("reset", (uav_xy_m, seed))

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
