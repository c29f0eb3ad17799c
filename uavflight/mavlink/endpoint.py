"""One MAVLink 2 speaker on one link: pymavlink packs every frame sent and parses every frame received.

``send`` is ``MAVLink.send``; ``poll`` is one ``MAVLink.parse_buffer`` over everything pending, or over a
MemoryPipe, whose chunks are whole frames, ``MAVLink.decode`` of each (``_decode_whole_frames``). Time:
``time_us`` arguments are microseconds since the Unix epoch on the simulated clock (the tlog's timestamp
convention), which also drives the signing clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from uavflight.mavlink.links import Link
from uavflight.mavlink.messages import PACK_ERRORS, mavlink2, pack_error
from uavflight.mavlink.signing import SIGNING_EPOCH_UNIX_US, SIGNING_TICK_US, SigningConfig, accept_failed_signature
from uavflight.mavlink.tlog import TlogWriter

_U8_MAX = 0xFF
_BadData = mavlink2.MAVLink_bad_data
_Unknown = mavlink2.MAVLink_unknown
# pymavlink's MAVLink_bad_data reasons that are not malformed frames.
_REASON_BAD_PREFIX = "Bad prefix"
_REASON_BAD_SIGNATURE = "Invalid signature"
_V2_FRAME_OVERHEAD = mavlink2.HEADER_LEN_V2 + 2  # header and checksum around the payload


@dataclass(frozen=True)
class LinkStats:
    """Counters of one endpoint (a snapshot; ``MavEndpoint.stats`` makes a new one per read).

    frames_ok: good frames returned by poll. frames_bad: frames with a bad CRC, a bad length or flags,
    or a message id unknown to the dialect. junk_bytes: bytes skipped because they start no frame.
    frames_unsigned_rejected / frames_bad_signature: frames refused by signing (no signature; a wrong
    key, a replayed or stale timestamp). frames_unsigned_accepted: unsigned frames let through by
    allow_unsigned.
    """

    frames_sent: int = 0
    bytes_sent: int = 0
    frames_ok: int = 0
    bytes_received: int = 0
    frames_bad: int = 0
    junk_bytes: int = 0
    frames_unsigned_rejected: int = 0
    frames_bad_signature: int = 0
    frames_unsigned_accepted: int = 0


class _LinkWriter:
    """The ``file`` pymavlink's MAVLink.send writes to: the link, and the tlog when one is set."""

    __slots__ = ("recorder", "time_us", "write")

    def __init__(self, link: Link, recorder: TlogWriter | None) -> None:
        self.recorder = recorder
        self.time_us = 0
        if recorder is None:
            self.write = link.send
        else:
            send = link.send

            def write(frame: bytes) -> None:
                send(frame)
                recorder.append(self.time_us, frame)

            self.write = write


class MavEndpoint:
    """One MAVLink 2 speaker (sysid, compid) on one link.

    send packs a message with pymavlink (MAVLink 2, signed when signing is set), writes the frame to
    the link and, with a recorder, to the tlog. poll parses every pending byte and returns the good
    messages; bad input never raises, it is counted in ``stats``. With a recorder, received frames are
    logged too, so ground endpoints that share one TlogWriter log both directions of every link (give
    the vehicles no recorder, or each frame is logged twice).
    """

    def __init__(
        self,
        link: Link,
        sysid: int,
        compid: int,
        *,
        signing: SigningConfig | None = None,
        recorder: TlogWriter | None = None,
    ) -> None:
        for name, value in (("sysid", sysid), ("compid", compid)):
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= _U8_MAX:
                raise ValueError(f"MavEndpoint {name} = {value!r}: must be an integer in [1, 255]")
        if not (callable(getattr(link, "send", None)) and callable(getattr(link, "recv", None))):
            raise ValueError(f"MavEndpoint link {link!r}: must have send(bytes) and recv() -> bytes")
        if signing is not None and not isinstance(signing, SigningConfig):
            raise ValueError(f"MavEndpoint signing = {signing!r}: must be a SigningConfig or None")
        if recorder is not None and not isinstance(recorder, TlogWriter):
            raise ValueError(f"MavEndpoint recorder = {recorder!r}: must be a TlogWriter or None")
        self.link = link
        self.sysid = sysid
        self.compid = compid
        self.signing = signing
        self.recorder = recorder
        self._writer = _LinkWriter(link, recorder)
        mav = mavlink2.MAVLink(self._writer, srcSystem=sysid, srcComponent=compid)
        # Bad input becomes MAVLink_bad_data messages instead of a MAVError that would lose the rest of
        # the batch; on good frames it costs nothing (measured).
        mav.robust_parsing = True
        if signing is not None:
            mav.signing.secret_key = signing.secret_key
            mav.signing.link_id = signing.link_id
            mav.signing.sign_outgoing = True
            if signing.allow_unsigned:
                mav.signing.allow_unsigned_callback = accept_failed_signature
        self.mav = mav
        self._recv = link.recv
        self._recv_chunks = getattr(link, "recv_chunks", None)
        self._frames_ok = 0
        self._frames_bad = 0
        self._junk_bytes = 0
        self._unsigned_rejected = 0
        self._bad_signature = 0
        self._unsigned_accepted = 0

    @property
    def stats(self) -> LinkStats:
        """A snapshot of the counters."""
        mav = self.mav
        return LinkStats(
            frames_sent=mav.total_packets_sent,
            bytes_sent=mav.total_bytes_sent,
            frames_ok=self._frames_ok,
            bytes_received=mav.total_bytes_received,
            frames_bad=self._frames_bad,
            junk_bytes=self._junk_bytes,
            frames_unsigned_rejected=self._unsigned_rejected,
            frames_bad_signature=self._bad_signature,
            frames_unsigned_accepted=self._unsigned_accepted,
        )

    def send(self, msg: Any, time_us: int) -> None:
        """Pack ``msg`` (a pymavlink message) as MAVLink 2 and send it; ``time_us`` stamps the tlog record
        and the signature (microseconds since the Unix epoch on the simulated clock)."""
        if type(time_us) is not int or time_us < 0:
            time_us = _checked_time_us(time_us)
        mav = self.mav
        if self.signing is not None:
            stamp = (time_us - SIGNING_EPOCH_UNIX_US) // SIGNING_TICK_US
            if stamp < 0:
                raise ValueError(f"send time_us = {time_us}: signing needs a time after 2015-01-01 (Unix us)")
            # Several frames in one microsecond: pymavlink adds one tick per signed frame, keep its lead.
            if stamp > mav.signing.timestamp:
                mav.signing.timestamp = stamp
        self._writer.time_us = time_us
        try:
            mav.send(msg)
        except PACK_ERRORS as exc:
            # what struct and pymavlink raise for a field that does not fit; errors of the link pass
            raise pack_error(msg, exc) from exc

    def poll(self, time_us: int | None = None) -> list:
        """Parse everything pending on the link; return the good messages in arrival order.

        ``time_us`` (required with a recorder) stamps the logged frames and, with signing, advances this
        endpoint's signing clock, against which pymavlink rejects streams that start over a minute late.
        Never raises on bad bytes: they are counted in ``stats``. A frame cut at the end of the pending
        bytes waits inside pymavlink for the rest.
        """
        if time_us is not None:
            if type(time_us) is not int or time_us < 0:
                time_us = _checked_time_us(time_us)
            if self.signing is not None:
                stamp = (time_us - SIGNING_EPOCH_UNIX_US) // SIGNING_TICK_US
                if stamp > self.mav.signing.timestamp:
                    self.mav.signing.timestamp = stamp
        elif self.recorder is not None:
            raise ValueError("MavEndpoint.poll: time_us is required when a recorder is set")
        if self._recv_chunks is not None:
            msgs = _decode_whole_frames(self.mav, self._recv_chunks())
        else:
            data = self._recv()
            msgs = self.mav.parse_buffer(data) if data else None
        if not msgs:
            return []
        good = []
        for m in msgs:
            cls = type(m)
            if cls is _BadData:
                self._count_bad(m)
            elif cls is _Unknown:
                self._frames_bad += 1
            else:
                good.append(m)
        if self.signing is not None and self.signing.allow_unsigned:
            good = self._screen_unsigned(good)
        self._frames_ok += len(good)
        recorder = self.recorder
        if recorder is not None:
            for m in good:
                recorder.append(time_us, m.get_msgbuf())  # type: ignore[arg-type]
        return good

    def _count_bad(self, m: Any) -> None:
        reason = m.reason
        if reason == _REASON_BAD_PREFIX:
            self._junk_bytes += len(m.data)
        elif reason == _REASON_BAD_SIGNATURE:
            if _flagged_signed(m.data):
                self._bad_signature += 1
            else:
                self._unsigned_rejected += 1
        else:
            self._frames_bad += 1

    def _screen_unsigned(self, good: list) -> list:
        # pymavlink's allow_unsigned_callback also lets wrongly signed frames through; drop those.
        kept = []
        for m in good:
            if not m.get_signed():
                if _flagged_signed(m.get_msgbuf()):
                    self._bad_signature += 1
                    continue
                self._unsigned_accepted += 1
            kept.append(m)
        return kept


def _decode_whole_frames(mav: Any, chunks: list[bytes]) -> list:
    """The messages, and the counters, that pymavlink's parse_buffer gives these chunks one at a time,
    for chunks that are mostly one whole frame each (a MemoryPipe's). Such a chunk goes straight to
    MAVLink.decode, with the bookkeeping and the robust-parsing outcome that MAVLink.parse_char gives
    it, which skips the byte-stream parser's 7 us a frame (a third of a frame's parse). Any other chunk,
    or any chunk while pymavlink holds the start of a frame, goes through parse_buffer itself. A test
    holds the two to the same messages and counters on random mixes of good, signed, corrupt, cut and
    junk chunks."""
    out: list = []
    for chunk in chunks:
        n = len(chunk)
        whole = (
            n >= _V2_FRAME_OVERHEAD
            and chunk[0] == mavlink2.PROTOCOL_MARKER_V2
            and chunk[2] & ~mavlink2.MAVLINK_IFLAG_SIGNED == 0
            and n == chunk[1] + _V2_FRAME_OVERHEAD + (mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN if chunk[2] else 0)
        )
        if not whole or mav.buf_len() != 0:
            got = mav.parse_buffer(chunk)
            if got:
                out.extend(got)
            continue
        # What parse_char and its __parse_char_legacy do with one whole frame in an empty buffer.
        mav.total_bytes_received += n
        mav.have_prefix_error = False
        mav.expected_length = _V2_FRAME_OVERHEAD
        frame = bytearray(chunk)
        try:
            m = mav.decode(frame)
        except mavlink2.MAVError as reason:
            m = _BadData(frame, reason.message)
            mav.total_receive_errors += 1
        mav.total_packets_received += 1
        out.append(m)
    return out


def _flagged_signed(frame: bytes | bytearray) -> bool:
    return (
        len(frame) > 2
        and frame[0] == mavlink2.PROTOCOL_MARKER_V2
        and bool(frame[2] & mavlink2.MAVLINK_IFLAG_SIGNED)
    )


def _checked_time_us(time_us: Any) -> int:
    if isinstance(time_us, bool) or not hasattr(time_us, "__index__"):
        raise ValueError(f"time_us = {time_us!r}: must be an integer count of microseconds")
    value = int(time_us)
    if value < 0:
        raise ValueError(f"time_us = {value}: must be >= 0")
    return value


def addressed_to(msg: Any, sysid: int) -> bool:
    """Whether a received message is for system ``sysid``: its target_system is sysid or 0 (broadcast, as
    MAVLink routing defines it); messages without a target_system are for everyone."""
    target = getattr(msg, "target_system", 0)
    return target == 0 or target == sysid
