"""MAVLink 2 message signing (pymavlink's implementation) on one endpoint, keyed from a passphrase file.

Signing derives its timestamp (10 us units since 2015-01-01) from the simulated clock's Unix microseconds, so
two runs of one seed produce byte-identical signed logs.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uavflight.checks import require_int_at_least

#: 2015-01-01T00:00:00Z in Unix microseconds: the zero of MAVLink 2 signing timestamps.
SIGNING_EPOCH_UNIX_US = 1_420_070_400 * 1_000_000
#: One tick of a MAVLink 2 signing timestamp, microseconds.
SIGNING_TICK_US = 10
_LINK_ID_MAX = 0xFF


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 signing on one endpoint.

    secret_key: the 32-byte shared key (never printed: it is left out of repr and of error messages).
    link_id: the signature's link id (0..255). A receiver keeps one timestamp stream per (link_id,
        sysid, compid) and rejects a timestamp that does not increase, so endpoints that share sysid and
        compid (the ground side's one per UAV link) need distinct link ids wherever one receiver sees
        several of them (a signed tlog of the whole fleet read back with read_tlog(signing=...)).
    allow_unsigned: accept frames that fail the signature check instead of rejecting them (pymavlink's
        allow_unsigned_callback); wrongly signed frames are still rejected, see MavEndpoint.poll.
    """

    secret_key: bytes = field(repr=False)
    link_id: int = 0
    allow_unsigned: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.secret_key, bytes) or len(self.secret_key) != 32:
            size = len(self.secret_key) if isinstance(self.secret_key, bytes | bytearray) else None
            raise ValueError(
                f"SigningConfig.secret_key: must be 32 bytes, got {type(self.secret_key).__name__}"
                + (f" of {size} bytes" if size is not None else "")
            )
        require_int_at_least(self, "link_id", 0)
        if self.link_id > _LINK_ID_MAX:
            raise ValueError(f"SigningConfig.link_id = {self.link_id!r}: must be <= 255")
        if not isinstance(self.allow_unsigned, bool):
            raise ValueError(f"SigningConfig.allow_unsigned = {self.allow_unsigned!r}: must be True or False")

    @classmethod
    def from_passphrase(
        cls, passphrase: str, *, link_id: int = 0, allow_unsigned: bool = False
    ) -> SigningConfig:
        """The key MAVProxy's ``signing setup PASSPHRASE`` makes: SHA-256 of the ASCII passphrase."""
        if not isinstance(passphrase, str) or not passphrase:
            raise ValueError("signing passphrase: must be a non-empty string")
        if not passphrase.isascii() or any(c.isspace() for c in passphrase):
            raise ValueError("signing passphrase: must be ASCII without spaces (one MAVProxy command word)")
        return cls(hashlib.sha256(passphrase.encode("ascii")).digest(), link_id, allow_unsigned)

    @classmethod
    def from_key_file(
        cls, path: str | Path, *, link_id: int = 0, allow_unsigned: bool = False
    ) -> SigningConfig:
        """Read a key file: one line holding a passphrase (ASCII, no spaces; a final newline is allowed).

        The key is SHA-256 of the passphrase, as MAVProxy's ``signing setup`` computes it, so a vehicle
        or ground station set up in MAVProxy with the same passphrase verifies these frames.
        """
        path = Path(path)
        raw = path.read_bytes()
        text = raw[:-1] if raw.endswith(b"\n") else raw
        text = text[:-1] if text.endswith(b"\r") else text
        if b"\n" in text or b"\r" in text:
            raise ValueError(f"signing key file {path}: must hold one line (the passphrase)")
        try:
            passphrase = text.decode("ascii")
        except UnicodeDecodeError:
            raise ValueError(f"signing key file {path}: the passphrase must be ASCII") from None
        try:
            return cls.from_passphrase(passphrase, link_id=link_id, allow_unsigned=allow_unsigned)
        except ValueError as exc:
            raise ValueError(f"signing key file {path}: {exc}") from None


def accept_failed_signature(mav: Any, msg_id: int) -> bool:
    return True
