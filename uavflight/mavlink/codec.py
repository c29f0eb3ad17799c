"""Which codec packs and parses the frames on the in-memory links between the ground station and the vehicles.

pymavlink defines every byte; the compiled codec (``uavflight.mavlink.fastcodec``, through
``uavflight.mavlink.batch``) writes exactly the frames pymavlink writes and reads exactly what it reads, many
links per call. It speaks unsigned MAVLink 2 on MemoryPipe links only: with signing, a tlog recorder or any other
link the chain speaks through pymavlink (``uses_compiled``).
"""

from __future__ import annotations

from enum import Enum


class MavlinkCodec(Enum):
    """pymavlink's Python codec per frame, or the compiled codec in batches (the same bytes)."""

    PYMAVLINK = "pymavlink"
    COMPILED = "compiled"


def uses_compiled(codec: MavlinkCodec, *, signed: bool, recorded: bool) -> bool:
    """Whether a chain configured with ``codec`` speaks through the compiled codec: only unsigned and unrecorded
    (MAVLink 2 signing and tlogs stay with pymavlink)."""
    if not isinstance(codec, MavlinkCodec):
        raise ValueError(f"codec = {codec!r}: must be a MavlinkCodec ({', '.join(c.value for c in MavlinkCodec)})")
    return codec is MavlinkCodec.COMPILED and not signed and not recorded
