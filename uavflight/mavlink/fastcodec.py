"""A compiled MAVLink 2 codec: the frames pymavlink writes, packed and parsed many at a time.

pymavlink defines every byte (docs/design.md); this module does the same work in numba kernels, for the in-memory
links between the ground station and the simulated vehicles (``uavflight.mavlink.batch``). Everything it knows of
a message comes from pymavlink's generated dialect at import time: the message id, CRC_EXTRA, the payload's field
order (MAVLink sorts fields by type size: ``ordered_fieldnames``), the field types and array lengths
(``unpacker.format``, ``array_lengths``) and the payload size. Nothing here is typed in by hand.

Packing writes what ``MAVLink.send`` writes, unsigned: the payload with its trailing zero bytes cut (at least one
byte kept), the header (0xFD, payload length, flags 0, 0, the sender's sequence number, system and component id,
the 24-bit message id), then the X.25 CRC of header and payload followed by CRC_EXTRA. Each sender's sequence
number advances by one per frame and wraps at 256, as pymavlink's. Two inputs: payload records (``encode``: a
numpy structured array in the message's wire layout, any values), or a float64 matrix with one column per scalar
of the wire layout (``encode_columns``: what the batch builders fill; integers must be whole and within their
type, floats finite and within float32, as the builders of ``uavflight.mavlink.messages`` require).

Parsing (``parse``) gives what pymavlink's robust parser (``MAVLink.parse_buffer``) gives for a link's bytes:
good frames, frames of message ids the dialect does not know, frames with a bad CRC or bad incompatibility flags,
runs of bytes that start no frame, and the start of a frame cut at the end, which waits for the rest. MAVLink 1
frames are parsed as pymavlink parses them; a signed MAVLink 2 frame is taken as pymavlink takes it without a key (its
signature unchecked). Payloads are read as pymavlink reads them: zero-padded (or cut) to the message's size, in
its wire layout (``payload_records``).
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from functools import cache

import numba
import numpy as np
from numpy.typing import NDArray

from uavflight.mavlink.messages import mavlink2

_V1 = mavlink2.PROTOCOL_MARKER_V1
_V2 = mavlink2.PROTOCOL_MARKER_V2
_V2_HEADER = mavlink2.HEADER_LEN_V2
_V1_HEADER = mavlink2.HEADER_LEN_V1
_SIGNATURE = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN
_IFLAG_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
#: Header and CRC around an unsigned MAVLink 2 payload.
FRAME_OVERHEAD = _V2_HEADER + 2
_MIN_FRAME = _V1_HEADER + 2

# struct format letters -> little-endian numpy types (pymavlink's dialects use these, and 's' for char arrays)
_STRUCT_TO_NUMPY = {
    "B": "u1", "b": "i1", "H": "u2", "h": "i2", "I": "u4", "i": "i4", "Q": "u8", "q": "i8", "f": "f4", "d": "f8",
    "c": "S1",
}  # fmt: skip
_TOKEN = re.compile(r"(\d*)([a-zA-Z])")
# column kinds of encode_columns; 64-bit integers are not exact in float64 columns and have none
_UNSIGNED, _FLOAT32, _FLOAT64, _SIGNED, _NO_COLUMN = 0, 1, 2, 3, -1
_F32_MAX = float(np.finfo(np.float32).max)
_F64_MAX = float(np.finfo(np.float64).max)

# sender table columns (SenderTable.table)
SEQ, SYSID, COMPID, FRAMES_SENT, BYTES_SENT = range(5)
# counts columns of parse, per link
FRAMES_OK, FRAMES_BAD, JUNK_BYTES, PACKETS, RECEIVE_ERRORS = range(5)
# good-frame table columns of parse
LINK, MSGID, SEQ_NO, SRC_SYSTEM, SRC_COMPONENT, PAYLOAD_START, PAYLOAD_LEN, FRAME_START, FRAME_LEN = range(9)


@dataclass(frozen=True)
class MessageLayout:
    """One message's wire layout, read from its pymavlink class.

    dtype: the payload as a numpy structured dtype, fields in wire order (``ordered_fieldnames``), little-endian,
    no padding; arrays as subarrays, char arrays as fixed-length bytes. size: the untruncated payload's bytes.
    fieldnames: the fields in the message's own order (its constructor's). Columns (``encode_columns``): one per
    scalar of the wire layout in wire order, an array's elements and a char array's bytes one column each;
    ``columns(name, ...)`` says where a field's go.
    """

    msgid: int
    name: str
    crc_extra: int
    dtype: np.dtype
    size: int
    fieldnames: tuple[str, ...]
    message_class: type
    column_spec: NDArray[np.int64] = field(repr=False)  # per column: byte offset, width, kind
    column_bounds: NDArray[np.float64] = field(repr=False)  # per column: the values it may hold, low and high
    column_fields: tuple[str, ...] = field(repr=False)
    #: whether float64 columns hold every field exactly (no 64-bit integer fields)
    columns_exact: bool = True

    @property
    def num_columns(self) -> int:
        return int(self.column_spec.shape[0])

    def records(self, n: int) -> NDArray:
        """n zeroed payload records."""
        return np.zeros(n, dtype=self.dtype)

    def spec_of(self, *names: str) -> NDArray[np.int64]:
        """The column spec (rows of column_spec) of these fields' columns, for ``decode_columns``."""
        cols = self.columns(*names)
        if not self.columns_exact:
            raise ValueError(f"{self.name}: 64-bit integer fields do not fit float64 columns")
        return np.ascontiguousarray(self.column_spec[cols])

    def column(self, name: str) -> int:
        """The one column of scalar field ``name``."""
        cols = self.columns(name)
        if not isinstance(cols, slice) or cols.stop - cols.start != 1:
            raise ValueError(f"{self.name}.{name} is not a scalar field")
        return cols.start

    def columns(self, *names: str) -> slice | NDArray[np.int64]:
        """The columns of these fields, in the order given: a slice where they are consecutive."""
        cols: list[int] = []
        for name in names:
            got = [k for k, f in enumerate(self.column_fields) if f == name]
            if not got:
                raise ValueError(f"{self.name} has no field {name!r}")
            cols += got
        if cols == list(range(cols[0], cols[0] + len(cols))):
            return slice(cols[0], cols[0] + len(cols))
        return np.array(cols, dtype=np.int64)


def _wire_dtype(cls: type) -> np.dtype:
    fmt = cls.unpacker.format
    if fmt[:1] != "<":
        raise ValueError(f"{cls.msgname}: pymavlink's format {fmt!r} is not little-endian")
    tokens = [(int(count) if count else 1, letter) for count, letter in _TOKEN.findall(fmt[1:])]
    names, formats = [], []
    k = 0
    for name, array_length in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
        count, letter = tokens[k]
        k += 1
        if letter == "s":
            if count != array_length:
                raise ValueError(f"{cls.msgname}.{name}: char array of {array_length} packed as {count}s")
            formats.append(f"S{count}")
        elif array_length == 0:
            if count != 1:
                raise ValueError(f"{cls.msgname}.{name}: a scalar packed as {count}{letter}")
            formats.append("<" + _STRUCT_TO_NUMPY[letter])
        else:
            # pymavlink packs an array as one counted letter ("10H") or as that many letters
            while count < array_length and k < len(tokens) and tokens[k][1] == letter:
                count += tokens[k][0]
                k += 1
            if count != array_length:
                raise ValueError(f"{cls.msgname}.{name}: array of {array_length} packed as {count}{letter}")
            formats.append(("<" + _STRUCT_TO_NUMPY[letter], (array_length,)))
        names.append(name)
    if k != len(tokens):
        raise ValueError(f"{cls.msgname}: {len(tokens) - k} packed items beyond its fields")
    dtype = np.dtype({"names": names, "formats": formats})
    if dtype.itemsize != cls.unpacker.size:
        raise ValueError(f"{cls.msgname}: wire layout of {dtype.itemsize} bytes, pymavlink packs {cls.unpacker.size}")
    return dtype


def _columns(dtype: np.dtype) -> tuple[NDArray[np.int64], NDArray[np.float64], tuple[str, ...]]:
    spec, bounds, fields = [], [], []
    for name in dtype.names:
        sub, offset = dtype.fields[name][:2]
        base, shape = (sub.base, sub.shape) if sub.subdtype is not None else (sub, ())
        if base.kind == "S":  # a char array: one unsigned byte per column
            base, shape = np.dtype("u1"), (base.itemsize,)
        if base.kind == "f":
            kind = _FLOAT32 if base.itemsize == 4 else _FLOAT64
            high = _F32_MAX if base.itemsize == 4 else _F64_MAX
            low = -high
        else:
            kind = (_SIGNED if base.kind == "i" else _UNSIGNED) if base.itemsize <= 4 else _NO_COLUMN
            low, high = float(np.iinfo(base).min), float(np.iinfo(base).max)
        for j in range(int(np.prod(shape)) if shape else 1):
            spec.append((offset + j * base.itemsize, base.itemsize, kind))
            bounds.append((low, high))
            fields.append(name)
    return np.array(spec, np.int64).reshape(-1, 3), np.array(bounds, np.float64).reshape(-1, 2), tuple(fields)


@cache
def layout(name: str) -> MessageLayout:
    """The layout of the dialect's message ``name`` (e.g. "SET_POSITION_TARGET_LOCAL_NED")."""
    msgid = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}", None)
    if msgid is None or msgid not in mavlink2.mavlink_map:
        raise ValueError(f"MAVLink message {name!r}: not in pymavlink's {mavlink2.DIALECT} dialect")
    cls = mavlink2.mavlink_map[msgid]
    dtype = _wire_dtype(cls)
    spec, bounds, fields = _columns(dtype)
    return MessageLayout(
        msgid=msgid,
        name=name,
        crc_extra=cls.crc_extra,
        dtype=dtype,
        size=cls.unpacker.size,
        fieldnames=tuple(cls.fieldnames),
        message_class=cls,
        column_spec=spec,
        column_bounds=bounds,
        column_fields=fields,
        columns_exact=bool((spec[:, 2] != _NO_COLUMN).all()),
    )


def _crc_extra_table() -> NDArray[np.int64]:
    """CRC_EXTRA by message id, -1 for an id the dialect does not know."""
    table = np.full(max(mavlink2.mavlink_map) + 1, -1, dtype=np.int64)
    for msgid, cls in mavlink2.mavlink_map.items():
        table[msgid] = cls.crc_extra
    return table


_CRC_EXTRA = _crc_extra_table()
#: pymavlink's MAV_IGNORE_CRC: with it set, frames with a bad CRC are taken as good, here too.
_IGNORE_CRC = bool(mavlink2.MAVLINK_IGNORE_CRC)


# --------------------------------------------------------------------------------------------------
# Kernels


def _x25_table() -> NDArray[np.int64]:
    """MAVLink's X.25 step (pymavlink's x25crc.accumulate of one byte) as a table: one byte b moves crc to
    (crc >> 8) ^ table[(crc ^ b) & 0xFF]."""
    t = np.arange(256, dtype=np.int64)
    t = (t ^ (t << 4)) & 0xFF
    return (t << 8) ^ (t << 3) ^ (t >> 4)


_X25 = _x25_table()


@numba.njit(cache=True, nogil=True)
def _x25(buf: NDArray[np.uint8], start: int, stop: int, crc: int) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25) of buf[start:stop], continuing from crc."""
    table = _X25
    for i in range(start, stop):
        crc = (crc >> 8) ^ table[(crc ^ buf[i]) & 0xFF]
    return crc


@numba.njit(cache=True, nogil=True)
def _x25_byte(crc: int, byte: int) -> int:
    return (crc >> 8) ^ _X25[(crc ^ byte) & 0xFF]


@numba.njit(cache=True, nogil=True)
def _frame(
    out: NDArray[np.uint8], o: int, payload: NDArray[np.uint8], table: NDArray[np.int64], s: int, msgid: int,
    crc_extra: int,
) -> int:  # fmt: skip
    """One unsigned MAVLink 2 frame of ``payload`` from sender s at out[o:]; its length."""
    plen = payload.shape[0]
    while plen > 1 and payload[plen - 1] == 0:
        plen -= 1
    out[o] = _V2
    out[o + 1] = plen
    out[o + 2] = 0
    out[o + 3] = 0
    out[o + 4] = table[s, SEQ]
    out[o + 5] = table[s, SYSID]
    out[o + 6] = table[s, COMPID]
    out[o + 7] = msgid & 0xFF
    out[o + 8] = (msgid >> 8) & 0xFF
    out[o + 9] = (msgid >> 16) & 0xFF
    for j in range(plen):
        out[o + _V2_HEADER + j] = payload[j]
    crc = _x25_byte(_x25(out, o + 1, o + _V2_HEADER + plen, 0xFFFF), crc_extra)
    out[o + _V2_HEADER + plen] = crc & 0xFF
    out[o + _V2_HEADER + plen + 1] = crc >> 8
    n = plen + FRAME_OVERHEAD
    table[s, SEQ] = (table[s, SEQ] + 1) & 0xFF
    table[s, FRAMES_SENT] += 1
    table[s, BYTES_SENT] += n
    return n


@numba.njit(cache=True, nogil=True)
def _encode_records(
    payload: NDArray[np.uint8], senders: NDArray[np.int64], table: NDArray[np.int64], msgid: int, crc_extra: int
) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
    k_rows, size = payload.shape
    out = np.empty(k_rows * (size + FRAME_OVERHEAD), np.uint8)
    offsets = np.empty(k_rows + 1, np.int64)
    o = 0
    for k in range(k_rows):
        offsets[k] = o
        o += _frame(out, o, payload[k], table, senders[k], msgid, crc_extra)
    offsets[k_rows] = o
    return out[:o], offsets


@numba.njit(cache=True, nogil=True)
def _pack_columns(
    values: NDArray[np.float64], spec: NDArray[np.int64], bounds: NDArray[np.float64], size: int
) -> tuple[NDArray[np.uint8], int]:
    """The payloads of value rows; the second result is -1, or row * columns + column of the first value that
    does not fit its type (and the payloads are not made)."""
    k_rows, n_cols = values.shape
    for k in range(k_rows):
        for c in range(n_cols):
            v = values[k, c]
            kind = spec[c, 2]
            if not (bounds[c, 0] <= v <= bounds[c, 1]) or ((kind == 0 or kind == 3) and np.floor(v) != v):
                return np.empty((0, size), np.uint8), k * n_cols + c
    f32 = np.empty(1, np.float32)
    u32 = f32.view(np.uint32)
    f64 = np.empty(1, np.float64)
    u64 = f64.view(np.uint64)
    payload = np.empty((k_rows, size), np.uint8)
    for k in range(k_rows):
        for c in range(n_cols):
            v = values[k, c]
            at, width, kind = spec[c, 0], spec[c, 1], spec[c, 2]
            if kind == 1:
                f32[0] = v
                bits = np.int64(u32[0])
            elif kind == 2:
                f64[0] = v
                bits = np.int64(u64[0])
            else:
                bits = np.int64(v)
            for b in range(width):
                payload[k, at + b] = (bits >> (8 * b)) & 0xFF
    return payload, -1


@numba.njit(cache=True, nogil=True)
def _parse(
    data: NDArray[np.uint8],
    sizes: NDArray[np.int64],
    crc_extra: NDArray[np.int64],
    ignore_crc: bool,
    counts: NDArray[np.int64],
    received: NDArray[np.int64],
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """pymavlink's __parse_char_legacy, run over each link's bytes (link lk's are the sizes[lk] after those of
    the links before it) until it wants more. Returns the good frames (rows of LINK ... FRAME_LEN, in arrival
    order) and the links whose bytes end inside a frame, with where those bytes start and stop (rows of link,
    start, stop); counts[lk] accumulates FRAMES_OK ... RECEIVE_ERRORS and received[lk] the link's bytes."""
    good = np.empty((data.shape[0] // _MIN_FRAME + 1, 9), np.int64)
    leftover = np.empty((sizes.shape[0], 3), np.int64)
    n_left = 0
    g = 0
    end = 0
    for lk in range(sizes.shape[0]):
        pos = end
        end = pos + sizes[lk]
        received[lk] += sizes[lk]
        while pos < end:
            b0 = data[pos]
            if b0 != _V1 and b0 != _V2:
                # "Bad prefix": every byte up to the next marker, within what has arrived
                j = pos + 1
                while j < end and data[j] != _V1 and data[j] != _V2:
                    j += 1
                counts[lk, JUNK_BYTES] += j - pos
                counts[lk, PACKETS] += 1
                counts[lk, RECEIVE_ERRORS] += 1
                pos = j
                continue
            if end - pos < 3:
                break
            mlen = np.int64(data[pos + 1])
            flags = np.int64(data[pos + 2])
            v2 = b0 == _V2
            head = _V2_HEADER if v2 else _V1_HEADER
            sig = _SIGNATURE if v2 and (flags & _IFLAG_SIGNED) != 0 else 0
            expected = mlen + head + 2 + sig
            if end - pos < expected:
                break
            f0 = pos
            pos += expected
            counts[lk, PACKETS] += 1
            if v2 and (flags & ~_IFLAG_SIGNED) != 0:
                counts[lk, FRAMES_BAD] += 1
                counts[lk, RECEIVE_ERRORS] += 1
                continue
            if v2:
                mid = np.int64(data[f0 + 7]) | (np.int64(data[f0 + 8]) << 8) | (np.int64(data[f0 + 9]) << 16)
            else:
                mid = np.int64(data[f0 + 5])
            if mid >= crc_extra.shape[0] or crc_extra[mid] < 0:
                counts[lk, FRAMES_BAD] += 1  # MAVLink_unknown: not an error to pymavlink, a bad frame to us
                continue
            crc_at = f0 + expected - sig - 2
            got = np.int64(data[crc_at]) | (np.int64(data[crc_at + 1]) << 8)
            if got != _x25_byte(_x25(data, f0 + 1, crc_at, 0xFFFF), crc_extra[mid]) and not ignore_crc:
                counts[lk, FRAMES_BAD] += 1
                counts[lk, RECEIVE_ERRORS] += 1
                continue
            counts[lk, FRAMES_OK] += 1
            good[g, LINK] = lk
            good[g, MSGID] = mid
            if v2:
                good[g, SEQ_NO] = data[f0 + 4]
                good[g, SRC_SYSTEM] = data[f0 + 5]
                good[g, SRC_COMPONENT] = data[f0 + 6]
            else:
                good[g, SEQ_NO] = data[f0 + 2]
                good[g, SRC_SYSTEM] = data[f0 + 3]
                good[g, SRC_COMPONENT] = data[f0 + 4]
            good[g, PAYLOAD_START] = f0 + head
            good[g, PAYLOAD_LEN] = mlen
            good[g, FRAME_START] = f0
            good[g, FRAME_LEN] = expected
            g += 1
        if pos < end:
            leftover[n_left, 0] = lk
            leftover[n_left, 1] = pos
            leftover[n_left, 2] = end
            n_left += 1
    return good[:g], leftover[:n_left]


@numba.njit(cache=True, nogil=True)
def columns_kernel(
    data: NDArray[np.uint8], good: NDArray[np.int64], msgid: int, spec: NDArray[np.int64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The good frames of msgid (their rows) and the values of the columns ``spec`` in them, read as pymavlink's
    decode reads them: the payload zero-padded to its size. A kernel for other kernels (``decode_columns`` is
    its Python face)."""
    n_rows = 0
    for g in range(good.shape[0]):
        if good[g, MSGID] == msgid:
            n_rows += 1
    rows = np.empty(n_rows, np.int64)
    out = np.empty((n_rows, spec.shape[0]), np.float64)
    f32 = np.empty(1, np.float32)
    u32 = f32.view(np.uint32)
    f64 = np.empty(1, np.float64)
    u64 = f64.view(np.uint64)
    k = 0
    for g in range(good.shape[0]):
        if good[g, MSGID] != msgid:
            continue
        rows[k] = g
        start, plen = good[g, PAYLOAD_START], good[g, PAYLOAD_LEN]
        for c in range(spec.shape[0]):
            at, width, kind = spec[c, 0], spec[c, 1], spec[c, 2]
            bits = np.uint64(0)
            for b in range(width):
                if at + b < plen:  # beyond the (truncated) payload: pymavlink's zero padding
                    bits |= np.uint64(data[start + at + b]) << np.uint64(8 * b)
            if kind == 1:
                u32[0] = np.uint32(bits)
                out[k, c] = f32[0]
            elif kind == 2:
                u64[0] = bits
                out[k, c] = f64[0]
            elif kind == 3 and bits >= np.uint64(1) << np.uint64(8 * width - 1):
                out[k, c] = float(np.int64(bits) - (np.int64(1) << np.int64(8 * width)))
            else:
                out[k, c] = float(bits)
        k += 1
    return rows, out


# --------------------------------------------------------------------------------------------------
# Python side


class SenderTable:
    """The senders of one side: per sender (row) its next sequence number, system and component id, and its counts
    of frames and bytes sent (columns SEQ ... BYTES_SENT)."""

    def __init__(self, sysids: list[int], compids: list[int]) -> None:
        if len(sysids) != len(compids):
            raise ValueError(f"{len(sysids)} sysids but {len(compids)} compids")
        for what, ids in (("sysid", sysids), ("compid", compids)):
            for value in ids:
                if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 1 <= value <= 255:
                    raise ValueError(f"{what} = {value!r}: must be an integer in [1, 255]")
        self.table = np.zeros((len(sysids), 5), np.int64)
        self.table[:, SYSID] = sysids
        self.table[:, COMPID] = compids
        #: senders 0 .. n - 1 in order (one frame each, checked once here)
        self.everyone = np.arange(len(sysids), dtype=np.int64)

    def __len__(self) -> int:
        return int(self.table.shape[0])


def encode(
    layout: MessageLayout, records: NDArray, senders: NDArray[np.int64], table: SenderTable
) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
    """Frames of ``records[k]`` (any values) sent by sender ``senders[k]``, in order: (bytes, offsets), frame k at
    bytes[offsets[k]:offsets[k + 1]]. Advances the senders' sequence numbers and counts."""
    if records.dtype != layout.dtype:
        raise ValueError(f"{layout.name}: records of dtype {records.dtype}, the wire layout is {layout.dtype}")
    k = records.shape[0]
    senders = _checked_senders(layout, senders, k, table)
    payload = np.ascontiguousarray(records).view(np.uint8).reshape(k, layout.size)
    return _encode_records(payload, senders, table.table, layout.msgid, layout.crc_extra)


def encode_columns(
    layout: MessageLayout, values: NDArray[np.float64], senders: NDArray[np.int64], table: SenderTable
) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
    """``encode`` of value rows (one column per scalar of the wire layout, ``MessageLayout.columns``); a value
    that does not fit its field (an integer that is not whole or out of its type's range, a float that is not
    finite or beyond float32) is refused with a ValueError naming the field, and nothing is sent."""
    if values.dtype != np.float64 or values.ndim != 2 or values.shape[1] != layout.num_columns:
        raise ValueError(
            f"{layout.name}: values of {values.dtype} {values.shape}, need (k, {layout.num_columns}) float64"
        )
    if not layout.columns_exact:
        raise ValueError(f"{layout.name}: 64-bit integer fields do not fit float64 columns; use encode")
    if senders is not table.everyone:
        senders = _checked_senders(layout, senders, values.shape[0], table)
    elif values.shape[0] != len(table):
        raise ValueError(f"{layout.name}: {values.shape[0]} rows for {len(table)} senders")
    values = values if values.flags.c_contiguous else np.ascontiguousarray(values)
    payload, bad = _pack_columns(values, layout.column_spec, layout.column_bounds, layout.size)
    if bad >= 0:
        row, col = divmod(bad, layout.num_columns)
        field_name = layout.column_fields[col]
        cls = layout.message_class
        mavlink_type = cls.fieldtypes[cls.fieldnames.index(field_name)]
        raise ValueError(
            f"{layout.name}.{field_name} = {float(values[row, col])!r} (row {row}): does not fit MAVLink "
            f"{mavlink_type} (an integer in its range; a finite float within float32)"
        )
    return _encode_records(payload, senders, table.table, layout.msgid, layout.crc_extra)


def _checked_senders(layout: MessageLayout, senders: NDArray, k: int, table: SenderTable) -> NDArray[np.int64]:
    senders = np.asarray(senders, dtype=np.int64)
    if senders.shape != (k,):
        raise ValueError(f"{layout.name}: {k} rows but senders of shape {senders.shape}")
    if k and not (0 <= senders.min() and senders.max() < len(table)):
        raise ValueError(f"{layout.name}: senders must index the {len(table)} senders")
    return senders


@dataclass(frozen=True)
class ParsedFrames:
    """The good frames ``parse`` found: ``good`` has a row per frame (columns LINK ... FRAME_LEN) into ``data``."""

    data: NDArray[np.uint8]
    good: NDArray[np.int64]

    def frame(self, row: int) -> bytes:
        """The bytes of good frame ``row``."""
        s = int(self.good[row, FRAME_START])
        return self.data[s : s + int(self.good[row, FRAME_LEN])].tobytes()


def parse(
    data: bytes, sizes: NDArray[np.int64], counts: NDArray[np.int64], received: NDArray[np.int64]
) -> tuple[ParsedFrames, NDArray[np.int64]]:
    """Parse ``data``, the bytes of several links one after the other (link i's are the sizes[i] after the links'
    before it, beginning with what it had left over), as pymavlink's parser, fed each link's bytes at once,
    parses them. counts (links, 5) accumulates per link FRAMES_OK, FRAMES_BAD (bad CRC, bad flags, unknown
    message id), JUNK_BYTES and pymavlink's own total_packets_received and total_receive_errors; received
    (links,) the bytes. Returns the good frames and the bytes a link has left inside a frame not yet complete:
    rows of (link, start, stop)."""
    buf = np.frombuffer(data, dtype=np.uint8)
    good, leftover = _parse(buf, sizes, _CRC_EXTRA, _IGNORE_CRC, counts, received)
    return ParsedFrames(buf, good), leftover


def decode_columns(
    layout: MessageLayout, parsed: ParsedFrames, spec: NDArray[np.int64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """(rows of ``parsed.good``, values) of the frames of layout's message: the columns ``spec`` (rows of
    ``layout.column_spec``, e.g. ``layout.spec_of("x", "y")``) as pymavlink reads them, as float64."""
    return columns_kernel(parsed.data, parsed.good, layout.msgid, spec)


def payload_records(layout: MessageLayout, parsed: ParsedFrames, rows: NDArray[np.int64]) -> NDArray:
    """The payload records of good frames ``rows`` (frames of layout's message), as pymavlink reads them."""
    out = np.zeros((rows.size, layout.size), np.uint8)
    for k, row in enumerate(rows.tolist()):  # the generic path (the chain's readers decode columns in kernels)
        start, n = int(parsed.good[row, PAYLOAD_START]), min(int(parsed.good[row, PAYLOAD_LEN]), layout.size)
        out[k, :n] = parsed.data[start : start + n]
    return out.view(layout.dtype).reshape(rows.size)


def warm_up() -> float:
    """Compile (or load from numba's cache) every kernel; the seconds it took."""
    t0 = time.perf_counter()
    lay = layout("HEARTBEAT")
    table = SenderTable([1], [1])
    data, _ = encode(lay, lay.records(1), np.zeros(1, np.int64), table)
    more, _ = encode_columns(lay, np.zeros((1, lay.num_columns)), table.everyone, table)
    counts = np.zeros((1, 5), np.int64)
    parsed, _ = parse(
        data.tobytes() + more.tobytes(), np.array([data.size + more.size]), counts, np.zeros(1, np.int64)
    )
    payload_records(lay, parsed, np.arange(len(parsed.good)))
    decode_columns(lay, parsed, lay.spec_of(*lay.dtype.names))
    return time.perf_counter() - t0
