"""Atomic file writes: a crash leaves either the old file or the complete new one, never a partial one."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO


@contextlib.contextmanager
def open_atomic(path: Path) -> Iterator[BinaryIO]:
    """Yield a binary file that replaces ``path`` only when the block ends without an exception.

    The data goes to a temporary file in the same directory (so the final rename cannot cross file
    systems), is flushed and fsynced, and is renamed over the target; on an exception the temporary
    file is removed and the target is untouched. The file gets the permissions a plain open() would
    give it (0o666 less the umask), not mkstemp's owner-only 0o600: an exported mission is opened by
    ground-station tools that may run as another user.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    """The process umask. Linux reports it in /proc/self/status; elsewhere the only way to read it is to
    set it and put it back, which another thread creating a file in between would see."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Replace path with data atomically."""
    with open_atomic(path) as handle:
        handle.write(data)
