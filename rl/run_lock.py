"""One process at a time in a run folder: an OS-level lock on ``RUN/run.lock``, taken before anything is written.

Without it, two trainings started together into one ``--out`` both pass the "no run here yet" check and then
write over each other. The lock is ``fcntl.flock`` on the lock file, exclusive and non-blocking: the second
process is refused at once (``RunFolderBusy``, a ValueError: exit 2) with the holder's pid, which the holder
writes into the file, and has changed nothing. The kernel releases a flock when its holder dies however it
dies, so a lock file left by a killed run does not block the folder: the next run takes it over and says so
(``RunLock.stale_pid``). A run that ends normally removes the file.

Removing the file on release is what makes a check necessary on taking it: a process that opened the file
just before the holder removed it can win the flock of a file that is no longer in the folder, while a third
creates a new one. So whoever wins the flock checks that the path still names the file it locked, and starts
over if not.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from pathlib import Path

LOCK_FILE = "run.lock"
#: How long a refused process waits for the holder's pid to appear (the holder writes it just after locking).
_PID_WAIT_S = 0.5


class RunFolderBusy(ValueError):
    """Another process holds the run folder; the message names the folder and the holder's pid."""


class RunLock:
    """The lock of one run folder, held from acquire() to release() (or a with block); see the module docstring."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self._fd: int | None = None
        #: The pid a stale lock file named (its holder died without releasing it), else None.
        self.stale_pid: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> RunLock:
        """Take the lock or raise RunFolderBusy; creates the folder (and only the lock file in it)."""
        if self._fd is not None:
            return self
        self.run_dir.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _wait_for_pid(fd)
                os.close(fd)
                who = f"process {holder}" if holder is not None else "another process"
                raise RunFolderBusy(
                    f"run folder {self.run_dir} is in use by {who} (it holds {self.path}); wait for it to end, "
                    "stop it, or choose another --out"
                ) from None
            except BaseException:
                os.close(fd)
                raise
            if not _same_file(fd, self.path):  # released and removed between our open and our flock
                os.close(fd)
                continue
            break
        self.stale_pid = _read_pid(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        os.fsync(fd)
        self._fd = fd
        return self

    def release(self) -> None:
        """Remove the lock file and release the lock (removed first: see the module docstring)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            if _same_file(fd, self.path):
                self.path.unlink()
        finally:
            os.close(fd)

    def describe_stale(self) -> str | None:
        """A sentence about the stale lock taken over, or None if there was none."""
        if self.stale_pid is None:
            return None
        return (
            f"{self.path} named process {self.stale_pid}, which no longer holds it (a run that ended without "
            "releasing it: killed, or its machine stopped); taken over"
        )

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __del__(self) -> None:
        # A lock that outlives its owner's use: closing the descriptor releases the flock either way.
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)


def _same_file(fd: int, path: Path) -> bool:
    try:
        on_disk = os.stat(path)
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (mine.st_dev, mine.st_ino) == (on_disk.st_dev, on_disk.st_ino)


def _read_pid(fd: int) -> int | None:
    text = os.pread(fd, 64, 0).decode(errors="replace").strip()
    return int(text) if text.isdigit() else None


def _wait_for_pid(fd: int) -> int | None:
    deadline = time.monotonic() + _PID_WAIT_S
    while True:
        pid = _read_pid(fd)
        if pid is not None or time.monotonic() > deadline:
            return pid
        time.sleep(0.01)
