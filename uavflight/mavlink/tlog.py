"""MAVLink telemetry logs (.tlog): the format QGroundControl, Mission Planner and MAVProxy write.

A tlog is a sequence of records, each an 8-byte big-endian count of microseconds since the Unix epoch
followed by one raw MAVLink frame; there is no file header. pymavlink's ``mavutil.mavlogfile`` and
``mavlogdump.py`` read it.

``TlogWriter`` keeps the records of the open log in memory and writes them in timestamp order when the
log is closed (stable: records with equal timestamps keep the order they were appended in), through
``uavflight.atomic`` so that a crash or an exception leaves no file at all, never half a log. In-order
writing lets endpoints that share one writer append in whatever order the fleet runs them (UAV after
UAV within a slot); ``flush_until`` writes out what can no longer be overtaken, to bound memory.

``read_tlog`` parses a log back with a pymavlink MAVLink instance and refuses, with a ValueError that says
which, a file that is not a tlog, a truncated one, or a corrupt record.
"""

from __future__ import annotations

import contextlib
import struct
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np

# The same dialect as uavflight.mavlink.messages: ArduPilot's, a superset of common.xml.
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavflight.atomic import open_atomic

if TYPE_CHECKING:
    from uavflight.mavlink.signing import SigningConfig

_TIMESTAMP = struct.Struct(">Q")
_TIMESTAMP_BYTES = _TIMESTAMP.size
_U64_MAX = 2**64 - 1
# pymavlink computes a frame's length from its first three bytes (marker, payload length, flags).
_FRAME_HEAD_BYTES = 3
# pymavlink's MAVLink_bad_data reason for a frame refused by signing
_REASON_BAD_SIGNATURE = "Invalid signature"


class TlogWriter:
    """Collects (time_us, frame) records and writes them to ``path`` as a tlog on ``close``.

    The file appears at ``path`` only when ``close`` (or the end of a ``with`` block) succeeds; as a
    context manager, an exception in the block discards the log and leaves no file.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._times_us: list[int] = []
        self._frames: list[bytes] = []
        self._stack = contextlib.ExitStack()
        self._file: BinaryIO | None = self._stack.enter_context(open_atomic(self.path))
        self._flushed_until_us = 0
        self.records_written = 0

    def append(self, time_us: int, frame: bytes) -> None:
        """Add one record: ``time_us`` microseconds since the Unix epoch, ``frame`` one MAVLink frame.

        A bytearray (a received frame) is copied so that the log cannot change after the call.
        """
        if self._file is None:
            raise ValueError(f"TlogWriter({self.path}) is closed")
        if type(time_us) is not int or not self._flushed_until_us <= time_us <= _U64_MAX:
            time_us = self._checked_time(time_us)
        if type(frame) is not bytes:
            frame = bytes(frame)
        self._times_us.append(time_us)
        self._frames.append(frame)

    def flush_until(self, time_us: int) -> None:
        """Write out every record older than ``time_us``; a later ``append`` before it raises."""
        if self._file is None:
            raise ValueError(f"TlogWriter({self.path}) is closed")
        time_us = self._checked_time(time_us)
        self._write_records(before_us=time_us)
        self._flushed_until_us = time_us

    def close(self) -> None:
        """Write the remaining records and put the file in place. Closing twice is allowed."""
        if self._file is None:
            return
        try:
            self._write_records(before_us=None)
        except BaseException:
            self.abort()
            raise
        self._file = None
        self._stack.close()

    def abort(self) -> None:
        """Discard the log: no file appears at ``path`` (an earlier file there is left as it was)."""
        if self._file is None:
            return
        self._file = None
        self._times_us.clear()
        self._frames.clear()
        with contextlib.suppress(_Discarded):
            self._stack.__exit__(_Discarded, _Discarded(), None)

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def _write_records(self, *, before_us: int | None) -> None:
        """Write the records older than before_us (all when None) in stable timestamp order."""
        if not self._times_us:
            return
        times = np.array(self._times_us, dtype=np.uint64)
        if before_us is None:
            out = np.argsort(times, kind="stable")
            kept: list[int] = []
        else:
            older = times < np.uint64(before_us)
            out = np.flatnonzero(older)
            out = out[np.argsort(times[out], kind="stable")]
            kept = np.flatnonzero(~older).tolist()
        stamps = times[out].astype(">u8").tobytes()
        frames = self._frames
        write = self._file.write  # type: ignore[union-attr]
        for k, i in enumerate(out.tolist()):
            write(stamps[_TIMESTAMP_BYTES * k : _TIMESTAMP_BYTES * (k + 1)])
            write(frames[i])
        self.records_written += int(out.size)
        self._times_us = [self._times_us[i] for i in kept]
        self._frames = [frames[i] for i in kept]

    def _checked_time(self, time_us: Any) -> int:
        if isinstance(time_us, bool) or not isinstance(time_us, int | np.integer):
            raise ValueError(f"tlog time_us = {time_us!r}: must be an integer count of microseconds")
        time_us = int(time_us)
        if not 0 <= time_us <= _U64_MAX:
            raise ValueError(f"tlog time_us = {time_us!r}: must lie in [0, 2**64 - 1]")
        if time_us < self._flushed_until_us:
            raise ValueError(
                f"tlog time_us = {time_us!r}: records before {self._flushed_until_us} were already written "
                "(flush_until), and a tlog is in time order"
            )
        return time_us


class _Discarded(Exception):
    """Thrown into the atomic writer so that it removes its temporary file."""


def read_tlog(path: str | Path, *, signing: SigningConfig | None = None) -> list[tuple[int, Any]]:
    """Every record of a tlog as (time_us, pymavlink message), in file order.

    With ``signing``, every frame's signature is checked with pymavlink against that key (unsigned frames
    pass only when ``signing.allow_unsigned``; a wrongly signed one never does). An empty file is an
    empty log. Raises ValueError naming the problem and its byte offset: not a tlog (the first record
    holds no MAVLink frame), truncated (the file ends inside a record), or a corrupt record (bad CRC,
    unknown message id, failed signature).
    """
    path = Path(path)
    data = path.read_bytes()
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    if signing is not None:
        mav.signing.secret_key = signing.secret_key
        if signing.allow_unsigned:
            mav.signing.allow_unsigned_callback = _accept_any
    records: list[tuple[int, Any]] = []
    size = len(data)
    pos = 0
    while pos < size:
        start = pos
        head = data[pos + _TIMESTAMP_BYTES : pos + _TIMESTAMP_BYTES + _FRAME_HEAD_BYTES]
        if head[:1] not in _MARKERS:
            if head or not records:
                raise _not_a_frame(path, records, start, "no MAVLink frame marker after the timestamp")
        if len(head) < _FRAME_HEAD_BYTES:
            raise _truncated(
                path, records, start, "the file ends inside a record's timestamp or frame header"
            )
        (time_us,) = _TIMESTAMP.unpack_from(data, pos)
        pos += _TIMESTAMP_BYTES + _FRAME_HEAD_BYTES
        msg = mav.parse_char(head)
        if msg is None:
            need = mav.bytes_needed()
            if size - pos < need:
                raise _truncated(
                    path, records, start, f"the file ends {need - (size - pos)} bytes short of a frame"
                )
            msg = mav.parse_char(data[pos : pos + need])
            pos += need
        if msg is None or mav.buf_len() != 0:
            raise _not_a_frame(path, records, start, "pymavlink did not frame exactly one message")
        if isinstance(msg, mavlink2.MAVLink_bad_data):
            if msg.reason == _REASON_BAD_SIGNATURE:
                raise _signature_failed(path, records, start)
            raise _not_a_frame(path, records, start, f"bad frame: {msg.reason}")
        if isinstance(msg, mavlink2.MAVLink_unknown):
            raise _not_a_frame(
                path,
                records,
                start,
                f"{msg.get_type()}: message id unknown to {mavlink2.DIALECT}, CRC uncheckable",
            )
        if signing is not None and not msg.get_signed():
            frame = msg.get_msgbuf()
            if frame[0] == mavlink2.PROTOCOL_MARKER_V2 and frame[2] & mavlink2.MAVLINK_IFLAG_SIGNED:
                raise _signature_failed(path, records, start)
        records.append((time_us, msg))
    return records


_MARKERS = (bytes([mavlink2.PROTOCOL_MARKER_V2]), bytes([mavlink2.PROTOCOL_MARKER_V1]))


def _not_a_frame(path: Path, records: list, offset: int, what: str) -> ValueError:
    if not records:
        return ValueError(f"{path} is not a MAVLink tlog: first record (byte 0): {what}")
    return ValueError(f"{path}: corrupt tlog record {len(records)} at byte {offset}: {what}")


def _signature_failed(path: Path, records: list, offset: int) -> ValueError:
    return ValueError(
        f"{path}: tlog record {len(records)} at byte {offset}: signature check failed "
        "(unsigned, signed with another key, or a timestamp that does not increase)"
    )


def _truncated(path: Path, records: list, offset: int, what: str) -> ValueError:
    return ValueError(f"{path} is a truncated tlog: record {len(records)} at byte {offset}: {what}")


def _accept_any(mav: Any, msg_id: int) -> bool:
    return True
