"""N MAVLink 2 speakers on N in-memory links, packing and parsing with the compiled codec, many links per call.

``MemoryEndpoints`` is what N ``MavEndpoint``s on MemoryPipe ends are, unsigned and without a recorder: the same
frames on the links (``fastcodec`` writes pymavlink's bytes, with each speaker's own sequence numbers), the same
messages out of what arrives, the same ``LinkStats``. ``send`` packs one message type for many links in one call
(from the value columns the batch builders of ``uavflight.mavlink.batch_messages`` fill; ``send_records`` from
wire records); ``poll`` parses everything pending on every link in one call and returns the good frames as a
``FrameBatch``: header arrays, and payload records per message type (numpy structured arrays in the message's
wire layout, holding the field values pymavlink's decode gives).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from uavflight.mavlink import fastcodec
from uavflight.mavlink.endpoint import LinkStats
from uavflight.mavlink.fastcodec import MessageLayout, ParsedFrames, SenderTable
from uavflight.mavlink.links import MemoryEnd


class FrameBatch:
    """The good frames of one poll, link after link, each link's in arrival order: what the endpoints' polls
    return, as arrays. link: the link index; msgid; seq; sysid, compid: the sender (srcSystem, srcComponent)."""

    __slots__ = ("parsed",)

    def __init__(self, parsed: ParsedFrames) -> None:
        self.parsed = parsed

    def __len__(self) -> int:
        return int(self.parsed.good.shape[0])

    @property
    def link(self) -> NDArray[np.int64]:
        return self.parsed.good[:, fastcodec.LINK]

    @property
    def msgid(self) -> NDArray[np.int64]:
        return self.parsed.good[:, fastcodec.MSGID]

    @property
    def seq(self) -> NDArray[np.int64]:
        return self.parsed.good[:, fastcodec.SEQ_NO]

    @property
    def sysid(self) -> NDArray[np.int64]:
        return self.parsed.good[:, fastcodec.SRC_SYSTEM]

    @property
    def compid(self) -> NDArray[np.int64]:
        return self.parsed.good[:, fastcodec.SRC_COMPONENT]

    def select(self, layout: MessageLayout) -> tuple[NDArray[np.int64], NDArray]:
        """(rows of this batch, their payload records) of the frames of ``layout``'s message."""
        rows = np.flatnonzero(self.msgid == layout.msgid)
        return rows, fastcodec.payload_records(layout, self.parsed, rows)

    def decode(self, layout: MessageLayout, spec: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """(rows of this batch, values) of the frames of ``layout``'s message: the columns ``spec``
        (``layout.spec_of(...)``) as float64, one row per frame."""
        return fastcodec.decode_columns(layout, self.parsed, spec)

    def frame(self, row: int) -> bytes:
        """The bytes of good frame ``row``."""
        return self.parsed.frame(row)


_EMPTY = FrameBatch(ParsedFrames(np.zeros(0, np.uint8), np.zeros((0, 9), np.int64)))


class MemoryEndpoints:
    """N unsigned MAVLink 2 speakers, speaker i as (sysids[i], compids[i]) on links[i] (module docstring)."""

    def __init__(self, links: Sequence[MemoryEnd], sysids: Sequence[int], compids: Sequence[int]) -> None:
        links = list(links)
        for link in links:
            if not isinstance(link, MemoryEnd):
                raise ValueError(f"MemoryEndpoints link {link!r}: the compiled codec speaks on MemoryPipe ends only")
        if not len(links) == len(sysids) == len(compids):
            raise ValueError(f"{len(links)} links, {len(sysids)} sysids and {len(compids)} compids: one each per link")
        self.num_links = len(links)
        self.links = links
        self.senders = SenderTable(list(sysids), list(compids))
        self._send = [link.send for link in links]
        self._recv = [link.recv_chunks for link in links]
        self._counts = np.zeros((self.num_links, 5), np.int64)
        self._bytes_received = np.zeros(self.num_links, np.int64)
        self._leftover: dict[int, bytes] = {}

    def send(self, layout: MessageLayout, values: NDArray[np.float64], links: NDArray[np.int64] | None = None) -> None:
        """Send value row k (``fastcodec.encode_columns``) on link links[k] (default: row i on link i)."""
        senders = self.senders.everyone if links is None else links
        self._deliver(*fastcodec.encode_columns(layout, values, senders, self.senders), senders)

    def send_records(self, layout: MessageLayout, records: NDArray, links: NDArray[np.int64] | None = None) -> None:
        """Send wire record k (``fastcodec.encode``) on link links[k] (default: record i on link i)."""
        senders = self.senders.everyone if links is None else links
        self._deliver(*fastcodec.encode(layout, records, senders, self.senders), senders)

    def _deliver(self, data: NDArray[np.uint8], offsets: NDArray[np.int64], senders: NDArray[np.int64]) -> None:
        blob = data.tobytes()
        off = offsets.tolist()
        if senders is self.senders.everyone:
            for send, start, stop in zip(self._send, off[:-1], off[1:], strict=True):
                send(blob[start:stop])
            return
        send = self._send
        for k, i in enumerate(np.asarray(senders).tolist()):
            send[i](blob[off[k] : off[k + 1]])

    def poll(self) -> FrameBatch:
        """Parse everything pending on every link; the good frames. Never raises on bad bytes: they are counted
        (``link_stats``). A frame cut at the end of what arrived waits for the rest."""
        # A link's chunks are parsed as one: chunk boundaries change no frame and no LinkStats counter (they
        # only split a run of junk bytes into more of pymavlink's bad-prefix messages, which count its bytes).
        # Per link only C-level list work here; the parsing is one kernel call for every link.
        arrived = [b"".join(chunks) for chunks in [recv() for recv in self._recv]]
        data = b"".join(arrived)
        if not data:
            return _EMPTY
        if self._leftover:
            held_now, self._leftover = self._leftover, {}
            for i, held in held_now.items():
                if arrived[i]:
                    arrived[i] = held + arrived[i]  # pymavlink holds these bytes: what arrived continues them
                    self._bytes_received[i] -= len(held)  # counted when they arrived
                else:
                    self._leftover[i] = held
            data = b"".join(arrived)
        sizes = np.fromiter(map(len, arrived), np.int64, self.num_links)
        parsed, rest = fastcodec.parse(data, sizes, self._counts, self._bytes_received)
        # a link whose bytes end inside a frame keeps them for what arrives next
        for i, start, stop in rest.tolist():
            self._leftover[i] = data[start:stop]
        return FrameBatch(parsed) if len(parsed.good) else _EMPTY

    def link_stats(self) -> list[LinkStats]:
        """Each link's counters, as ``MavEndpoint.stats`` counts them."""
        sent = self.senders.table.tolist()
        got = self._counts.tolist()
        received = self._bytes_received.tolist()
        return [
            LinkStats(
                frames_sent=s[fastcodec.FRAMES_SENT],
                bytes_sent=s[fastcodec.BYTES_SENT],
                frames_ok=c[fastcodec.FRAMES_OK],
                bytes_received=received[i],
                frames_bad=c[fastcodec.FRAMES_BAD],
                junk_bytes=c[fastcodec.JUNK_BYTES],
            )
            for i, (s, c) in enumerate(zip(sent, got, strict=True))
        ]

    def parser_totals(self) -> tuple[list[int], list[int]]:
        """Per link, pymavlink's total_packets_received and total_receive_errors for the same bytes, each poll's
        fed to it at once (as ``parse_buffer`` of what ``MemoryEnd.recv`` joins)."""
        return self._counts[:, fastcodec.PACKETS].tolist(), self._counts[:, fastcodec.RECEIVE_ERRORS].tolist()

    def pending_bytes(self) -> list[int]:
        """Per link, the bytes of a frame begun but not complete (what pymavlink's buf_len() holds)."""
        return [len(self._leftover.get(i, b"")) for i in range(self.num_links)]
