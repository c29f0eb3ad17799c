"""``python -m missions.replay mission.tlog --to udpout:HOST:PORT [--speed X]``: send a tlog to a MAVLink endpoint.

Every frame goes out as one UDP datagram through pymavlink (``mavutil.mavlink_connection("udpout:...")``),
in file order, at its recorded time: a frame recorded t seconds after the first one is sent t / X seconds
after the replay starts (X = ``--speed``, > 0; frames of one instant go out together). A ground station
listening there (QGroundControl on 14550, MAVProxy with ``--master udp:HOST:PORT``) sees the mission as
if it were live. The replay ends by itself when the log does, and in any case after ``--max-seconds`` of
wall time (default 600), leaving the rest unsent; it prints what it sent, per message type.

Signing. Without ``--signing-key`` the frames go out byte for byte as recorded (signed frames keep their
recorded signatures). Recorded signatures carry the simulated clock (2025-01-01 onwards), and a MAVLink 2
receiver refuses a new signed stream whose timestamp is more than a minute behind its own clock, so a
keyed ground station would drop them. With ``--signing-key FILE`` every MAVLink 2 frame is therefore
re-signed for the target with that key: the same message, sequence number and source, a fresh signature
whose timestamps start at the wall clock now and increase frame by frame (pymavlink's signing).
MAVLink 1 frames cannot be signed and go out as recorded.

Exit status (mec.cli) 0 when the replay ran (complete or stopped at the bound: the summary says which), 2
when the tlog cannot be read or the arguments are wrong, 1 for any other failure (the network's, say).
"""

from __future__ import annotations

import argparse
import re
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from mec.cli import parse_positive_number, run_cli
from uavflight.mavlink.messages import mavlink2
from uavflight.mavlink.signing import SIGNING_EPOCH_UNIX_US, SigningConfig
from uavflight.mavlink.tlog import read_tlog

DEFAULT_MAX_SECONDS = 600.0
_TARGET = re.compile(r"^udpout:(?P<host>[^:\s]+):(?P<port>\d{1,5})$")


@dataclass(frozen=True)
class ReplayResult:
    """What a replay sent."""

    target: str
    frames_total: int
    frames_sent: int
    bytes_sent: int
    by_type: dict[str, int]
    wall_s: float
    log_s: float
    speed: float
    resigned: bool
    complete: bool
    unsigned_v1: int = 0  # MAVLink 1 frames sent as recorded although re-signing was asked for

    def describe(self) -> str:
        counts = ", ".join(f"{kind} {n}" for kind, n in sorted(self.by_type.items()))
        state = (
            "complete"
            if self.complete
            else f"stopped at --max-seconds, {self.frames_total - self.frames_sent} not sent"
        )
        signing = "re-signed" if self.resigned else "as recorded"
        return (
            f"sent {self.frames_sent} of {self.frames_total} frames ({self.bytes_sent} bytes, {signing}) to "
            f"{self.target} in {self.wall_s:.2f} s ({self.log_s:.1f} s of log at x{self.speed:g}); {state}\n"
            f"  {counts}"
        )


@dataclass
class _Resigner:
    """Packs each message again with its own source and sequence number, signed with a fresh timestamp."""

    signing: SigningConfig
    packer: Any = field(init=False)

    def __post_init__(self) -> None:
        self.packer = mavlink2.MAVLink(None)
        self.packer.signing.secret_key = self.signing.secret_key
        self.packer.signing.link_id = self.signing.link_id
        self.packer.signing.sign_outgoing = True

    def frame(self, msg: Any, now_unix_us: int) -> bytes | None:
        """The re-signed frame, or None for a MAVLink 1 frame (which has no signature)."""
        if msg.get_msgbuf()[0] != mavlink2.PROTOCOL_MARKER_V2:
            return None
        p = self.packer
        stamp = (now_unix_us - SIGNING_EPOCH_UNIX_US) // 10  # MAVLink 2 signing ticks are 10 us
        p.signing.timestamp = max(p.signing.timestamp, stamp)
        p.srcSystem, p.srcComponent, p.seq = msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq()
        return bytes(msg.pack(p))


def parse_target(target: str) -> tuple[str, int]:
    """(host, port) of 'udpout:HOST:PORT' (ValueError naming what does not fit)."""
    match = _TARGET.match(target)
    if match is None:
        raise ValueError(f"--to {target!r}: expected udpout:HOST:PORT, e.g. udpout:127.0.0.1:14550")
    port = int(match.group("port"))
    if not 1 <= port <= 65535:
        raise ValueError(f"--to {target!r}: port {port} is not in [1, 65535]")
    return match.group("host"), port


def replay_tlog(
    path: str | Path,
    target: str,
    *,
    speed: float = 1.0,
    max_seconds: float = DEFAULT_MAX_SECONDS,
    signing: SigningConfig | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> ReplayResult:
    """Send a tlog's frames to ``target`` ('udpout:HOST:PORT') with their recorded timing scaled by 1 / speed.

    signing: re-sign every MAVLink 2 frame with this key (module docstring); None sends the bytes as
    recorded. clock, sleep: the time source (seconds) and the wait, replaceable in tests.
    ValueError for a bad target, speed or bound, or a tlog that cannot be read; OSError for a file that
    cannot be opened.
    """
    parse_target(target)
    if not (isinstance(speed, int | float) and speed > 0 and speed < float("inf")):
        raise ValueError(f"speed = {speed!r}: must be a finite number > 0")
    if not (isinstance(max_seconds, int | float) and max_seconds > 0):
        raise ValueError(f"max_seconds = {max_seconds!r}: must be a number > 0")
    records = read_tlog(path)
    resigner = None if signing is None else _Resigner(signing)
    by_type: Counter[str] = Counter()
    sent = sent_bytes = unsigned_v1 = 0
    complete = True
    connection = mavutil.mavlink_connection(target)
    start = clock()
    try:
        first_us = records[0][0] if records else 0
        for time_us, msg in records:
            due_s = (time_us - first_us) / 1e6 / speed
            if due_s > max_seconds or clock() - start > max_seconds:
                complete = False
                break
            wait = due_s - (clock() - start)
            if wait > 0:
                sleep(wait)
            frame = None if resigner is None else resigner.frame(msg, time.time_ns() // 1000)
            if frame is None:
                frame = bytes(msg.get_msgbuf())
                unsigned_v1 += resigner is not None
            connection.write(frame)
            by_type[msg.get_type()] += 1
            sent += 1
            sent_bytes += len(frame)
    finally:
        connection.close()
    log_s = (records[-1][0] - records[0][0]) / 1e6 if records else 0.0
    return ReplayResult(
        target=target,
        frames_total=len(records),
        frames_sent=sent,
        bytes_sent=sent_bytes,
        by_type=dict(by_type),
        wall_s=clock() - start,
        log_s=log_s,
        speed=float(speed),
        resigned=resigner is not None,
        complete=complete,
        unsigned_v1=unsigned_v1,
    )


def _target(text: str) -> str:
    try:
        parse_target(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m missions.replay", description=__doc__.split("\n\n")[0])
    p.add_argument("tlog", type=Path, help="the tlog to send")
    p.add_argument("--to", type=_target, required=True, help="udpout:HOST:PORT, e.g. udpout:127.0.0.1:14550")
    p.add_argument(
        "--speed", type=parse_positive_number, default=1.0, help="time scale: 2 replays twice as fast (default 1)"
    )
    p.add_argument(
        "--max-seconds",
        type=parse_positive_number,
        default=DEFAULT_MAX_SECONDS,
        help=f"stop after this much wall time (default {DEFAULT_MAX_SECONDS:g})",
    )
    p.add_argument("--signing-key", type=Path, help="re-sign every frame for the target with this key file")
    return p


def _run(args: argparse.Namespace) -> int:
    signing = None if args.signing_key is None else SigningConfig.from_key_file(args.signing_key)
    result = replay_tlog(args.tlog, args.to, speed=args.speed, max_seconds=args.max_seconds, signing=signing)
    print(result.describe())
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, _run)


if __name__ == "__main__":
    raise SystemExit(main())
