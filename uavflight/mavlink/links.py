"""Byte transports for MAVLink: an in-memory pipe (the default in training) and UDP.

A link moves opaque bytes; it knows nothing of MAVLink. Both kinds share one small interface, so the
endpoint in ``uavflight.mavlink.endpoint`` runs the same code over either:

    send(data: bytes) -> None     queue one chunk (one MAVLink frame) for the other end
    recv() -> bytes               everything that arrived since the last call, b"" if nothing did
    close() -> None               release the link; later send/recv raise ValueError

A MemoryEnd also has ``recv_chunks() -> list[bytes]``: the same bytes as the chunks they were sent in,
which lets the endpoint decode whole frames without pymavlink's byte-stream parser. ``ByteStream`` hides
it, for an endpoint that should parse the pipe's bytes as a stream, as it would a UDP link's.

Neither is thread-safe: the simulator drives every link from one thread.
"""

from __future__ import annotations

import select
import socket
from typing import Protocol

#: Largest UDP payload; a read of this size never truncates a datagram.
_MAX_DATAGRAM_BYTES = 65535


class Link(Protocol):
    """What a MAVLink endpoint needs from a byte transport."""

    def send(self, data: bytes) -> None: ...

    def recv(self) -> bytes: ...

    def close(self) -> None: ...


class MemoryEnd:
    """One end of a MemoryPipe: what it sends, the other end receives, in order."""

    __slots__ = ("_closed", "_inbox", "_peer")

    def __init__(self) -> None:
        self._inbox: list[bytes] = []
        self._peer: MemoryEnd = self
        self._closed = False

    def send(self, data: bytes) -> None:
        """Queue ``data`` for the other end (a bytearray or memoryview is copied, so later edits by the
        caller cannot reach the receiver)."""
        if self._closed:
            raise ValueError("send on a closed MemoryPipe end")
        if type(data) is not bytes:
            data = bytes(data)
        self._peer._inbox.append(data)

    def recv(self) -> bytes:
        """Everything the other end sent since the last call, joined; b"" if nothing."""
        if self._closed:
            raise ValueError("recv on a closed MemoryPipe end")
        inbox = self._inbox
        if not inbox:
            return b""
        # join of a single bytes object returns that object: no copy in the common one-frame case
        data = b"".join(inbox)
        inbox.clear()
        return data

    def recv_chunks(self) -> list[bytes]:
        """What recv would join, as the chunks the other end sent, in order; [] if nothing."""
        if self._closed:
            raise ValueError("recv on a closed MemoryPipe end")
        chunks = self._inbox
        if not chunks:
            return []
        self._inbox = []
        return chunks

    def pending_bytes(self) -> int:
        """Bytes waiting to be received at this end."""
        return sum(len(chunk) for chunk in self._inbox)

    def close(self) -> None:
        """Close this end; bytes still queued for it are dropped. Closing twice is allowed."""
        self._closed = True
        self._inbox.clear()


class ByteStream:
    """A link seen through send / recv / close only (no recv_chunks): its endpoint parses a byte stream."""

    __slots__ = ("close", "recv", "send")

    def __init__(self, link: Link) -> None:
        self.send, self.recv, self.close = link.send, link.recv, link.close


class MemoryPipe:
    """An in-memory byte pipe with two ends, ``ground`` and ``vehicle``."""

    __slots__ = ("ground", "vehicle")

    def __init__(self) -> None:
        self.ground = MemoryEnd()
        self.vehicle = MemoryEnd()
        self.ground._peer = self.vehicle
        self.vehicle._peer = self.ground

    def close(self) -> None:
        """Close both ends."""
        self.ground.close()
        self.vehicle.close()


class UdpLink:
    """The link interface over one UDP socket: bound to a local port, sending to one remote address.

    Each ``send`` is one datagram (one MAVLink frame, as MAVProxy and ArduPilot SITL send them).
    ``recv`` drains every datagram queued on the socket without blocking, from any sender, joined in
    arrival order. The socket is not ``connect``-ed, so an absent peer does not turn into
    ConnectionRefusedError on a later call (Linux reports ICMP errors only on connected UDP sockets).

    local_port 0 lets the system pick a free port; ``local_address`` tells which. The remote may be
    given later with ``set_remote`` (two links that must know each other's ports).
    """

    __slots__ = ("_remote", "_sock")

    def __init__(
        self,
        local_port: int = 0,
        remote: tuple[str, int] | None = None,
        *,
        local_host: str = "127.0.0.1",
    ) -> None:
        _require_port("local_port", local_port, allow_zero=True)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((local_host, local_port))
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        self._sock: socket.socket | None = sock
        self._remote: tuple[str, int] | None = None
        if remote is not None:
            self.set_remote(*remote)

    @property
    def local_address(self) -> tuple[str, int]:
        """(host, port) the socket is bound to."""
        return self._open().getsockname()

    @property
    def remote_address(self) -> tuple[str, int] | None:
        """(host, port) datagrams go to, or None before ``set_remote``."""
        return self._remote

    def set_remote(self, host: str, port: int) -> None:
        """Send to (host, port) from now on."""
        _require_port("port", port, allow_zero=False)
        if not isinstance(host, str) or not host:
            raise ValueError(f"UdpLink remote host {host!r}: must be a non-empty string")
        self._remote = (host, port)

    def send(self, data: bytes) -> None:
        """Send ``data`` as one datagram to the remote address."""
        if self._remote is None:
            raise ValueError("UdpLink.send before set_remote: no remote address to send to")
        self._open().sendto(data, self._remote)

    def recv(self) -> bytes:
        """Every datagram queued on the socket, joined; b"" if none."""
        sock = self._open()
        chunks: list[bytes] = []
        while True:
            try:
                chunks.append(sock.recv(_MAX_DATAGRAM_BYTES))
            except BlockingIOError:
                break
        return b"".join(chunks)

    def wait(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` seconds for a datagram; True when one is waiting."""
        if not timeout_s >= 0:
            raise ValueError(f"UdpLink.wait timeout_s = {timeout_s!r}: must be a number >= 0")
        readable, _, _ = select.select([self._open()], [], [], timeout_s)
        return bool(readable)

    def close(self) -> None:
        """Close the socket. Closing twice is allowed."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> UdpLink:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _open(self) -> socket.socket:
        if self._sock is None:
            raise ValueError("UdpLink is closed")
        return self._sock


def _require_port(name: str, port: int, *, allow_zero: bool) -> None:
    low = 0 if allow_zero else 1
    if isinstance(port, bool) or not isinstance(port, int) or not low <= port <= 65535:
        raise ValueError(f"UdpLink {name} = {port!r}: must be an integer in [{low}, 65535]")
