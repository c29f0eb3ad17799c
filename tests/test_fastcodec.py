"""The compiled MAVLink 2 codec against pymavlink, which defines every byte: the same frames out (layouts, payload
truncation, CRC_EXTRA, sequence numbers), the same values and counters in (good, corrupt, cut, unknown and junk
input), and the same bytes on every link of a whole RUCKIG flight with either codec."""

from __future__ import annotations

import dataclasses
import math
import random
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import development

from uavflight.fleet.config import FleetConfig, FlightMode
from uavflight.fleet.fleet import Fleet
from uavflight.frames import GeoHome, ned_to_geodetic
from uavflight.guidance.limits import KinematicLimits
from uavflight.mavlink import batch_messages, fastcodec, messages
from uavflight.mavlink.batch import MemoryEndpoints
from uavflight.mavlink.codec import MavlinkCodec, uses_compiled
from uavflight.mavlink.endpoint import MavEndpoint
from uavflight.mavlink.links import ByteStream, MemoryEnd, MemoryPipe
from uavflight.mavlink.messages import mavlink2
from uavflight.mavlink.signing import SIGNING_EPOCH_UNIX_US

T0_US = 1_735_689_600_000_000
CHAIN = (
    "SET_POSITION_TARGET_LOCAL_NED",
    "LOCAL_POSITION_NED",
    "GLOBAL_POSITION_INT",
    "ATTITUDE",
    "BATTERY_STATUS",
    "POSITION_TARGET_LOCAL_NED",
    "HEARTBEAT",
    "NAMED_VALUE_FLOAT",
)


def pymavlink_frame(msg, seq: int, sysid: int, compid: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return msg.pack(mav)


def message_from_values(lay: fastcodec.MessageLayout, values: dict):
    """The pymavlink message of these field values (constructor order)."""
    return lay.message_class(*(values[name] for name in lay.fieldnames))


def records_from_values(lay: fastcodec.MessageLayout, values: dict) -> np.ndarray:
    rec = lay.records(1)
    for name in lay.dtype.names:
        rec[name] = values[name]
    return rec


def same_value(a, b) -> bool:
    """Equal, NaN for NaN of the same bits (float64), lists element by element."""
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) or isinstance(b, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    return a == b


def decoded_values(lay: fastcodec.MessageLayout, record) -> dict:
    """A payload record's fields as Python values: what pymavlink's decode hands its message constructor."""
    return {name: record[name].tolist() for name in lay.dtype.names}


def pymavlink_values(lay: fastcodec.MessageLayout, msg) -> dict:
    out = {}
    for name in lay.dtype.names:
        raw = getattr(msg, f"_{name}_raw", None)  # NAMED_VALUE_FLOAT keeps the raw bytes beside its str
        out[name] = raw if isinstance(raw, bytes) else getattr(msg, name)
    return out


# --------------------------------------------------------------------------------------------------
# Layouts: read from pymavlink's generated classes


@pytest.mark.parametrize("name", CHAIN)
def test_layout_is_pymavlink_s(name):
    cls = mavlink2.mavlink_map[getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")]
    lay = fastcodec.layout(name)
    assert (lay.msgid, lay.crc_extra, lay.size) == (cls.id, cls.crc_extra, cls.unpacker.size)
    assert list(lay.dtype.names) == cls.ordered_fieldnames
    assert lay.fieldnames == tuple(cls.fieldnames)
    # the wire layout's bytes are struct's: pack the same values both ways
    rng = np.random.default_rng(1)
    rec = lay.records(1)
    rec.view(np.uint8)[:] = rng.integers(0, 256, lay.size)
    for name_f in lay.dtype.names:  # no NaN patterns: struct would quiet a signalling one
        if lay.dtype.fields[name_f][0].base.kind == "f":
            rec[name_f] = rng.normal(size=rec[name_f].shape)
    flat = []
    for name_f in lay.dtype.names:
        value = rec[name_f][0].tolist()
        flat += value if isinstance(value, list) else [value]
    assert rec.tobytes() == cls.unpacker.pack(*flat)


def test_every_message_of_the_dialect_packs_and_parses_as_pymavlink():
    """All 300-odd layouts, from one record of random values each: the frame is pymavlink's and reads back to
    pymavlink's values."""
    rng = random.Random(0)
    table = fastcodec.SenderTable([42], [7])
    for msgid, cls in sorted(mavlink2.mavlink_map.items()):
        lay = fastcodec.layout(cls.msgname)
        values = {}
        rec = lay.records(1)
        for name in lay.dtype.names:
            kind = lay.dtype.fields[name][0]
            base, shape = kind.base, kind.shape
            if base.kind == "S":
                values[name] = bytes(rng.randrange(1, 128) for _ in range(rng.randrange(base.itemsize + 1)))
            else:
                count = int(np.prod(shape)) if shape else 1
                if base.kind == "f":
                    items = [float(base.type(rng.uniform(-1e6, 1e6))) for _ in range(count)]
                else:
                    info = np.iinfo(base)
                    items = [rng.randint(int(info.min), int(info.max)) for _ in range(count)]
                values[name] = items if shape else items[0]
            rec[name] = values[name]
        seq = int(table.table[0, fastcodec.SEQ])
        frame, _ = fastcodec.encode(lay, rec, np.zeros(1, np.int64), table)
        expected = pymavlink_frame(message_from_values(lay, values), seq, 42, 7)
        assert frame.tobytes() == expected, cls.msgname
        counts = np.zeros((1, 5), np.int64)
        parsed, _ = fastcodec.parse(expected, np.array([len(expected)]), counts, np.zeros(1, np.int64))
        (got,) = fastcodec.payload_records(lay, parsed, np.arange(1))
        msg = mavlink2.MAVLink(None).decode(bytearray(expected))
        assert msgid == msg.get_msgId()
        mine, theirs = decoded_values(lay, got), pymavlink_values(lay, msg)
        assert all(same_value(mine[n], theirs[n]) for n in mine), cls.msgname


# --------------------------------------------------------------------------------------------------
# Random messages of the chain's types: the same bytes, the same values


def _field_strategy(kind: np.dtype) -> st.SearchStrategy:
    base, shape = kind.base, kind.shape
    if base.kind == "S":
        return st.binary(max_size=base.itemsize).map(lambda b: b.rstrip(b"\x00"))
    if base.kind == "f":
        one = st.floats(width=32, allow_nan=True, allow_infinity=True)
    else:
        info = np.iinfo(base)
        one = st.integers(int(info.min), int(info.max))
    if shape:
        return st.lists(one, min_size=shape[0], max_size=shape[0])
    return one


@st.composite
def chain_message(draw):
    lay = fastcodec.layout(draw(st.sampled_from(CHAIN)))
    values = {name: draw(_field_strategy(lay.dtype.fields[name][0])) for name in lay.dtype.names}
    # zero payload tails: the fields after a cut point (in wire order) are all zero, so MAVLink 2 truncates
    cut = draw(st.integers(0, len(lay.dtype.names)))
    for name in lay.dtype.names[cut:]:
        value = values[name]
        values[name] = b"" if isinstance(value, bytes) else [0] * len(value) if isinstance(value, list) else 0
    return lay, values


@given(chain_message(), st.integers(0, 255), st.integers(1, 255), st.integers(1, 255))
def test_random_messages_pack_to_pymavlink_s_bytes_and_parse_to_its_values(drawn, seq, sysid, compid):
    lay, values = drawn
    expected = pymavlink_frame(message_from_values(lay, values), seq, sysid, compid)
    table = fastcodec.SenderTable([sysid], [compid])
    table.table[0, fastcodec.SEQ] = seq
    frame, offsets = fastcodec.encode(lay, records_from_values(lay, values), np.zeros(1, np.int64), table)
    assert frame.tobytes() == expected
    assert offsets.tolist() == [0, len(expected)]
    assert table.table[0].tolist() == [(seq + 1) % 256, sysid, compid, 1, len(expected)]
    # and back: the values pymavlink's decode gives, the header it reads
    counts = np.zeros((1, 5), np.int64)
    parsed, left = fastcodec.parse(expected, np.array([len(expected)]), counts, np.zeros(1, np.int64))
    assert left.size == 0 and counts[0].tolist() == [1, 0, 0, 1, 0]
    good = parsed.good[0]
    assert good[[fastcodec.MSGID, fastcodec.SEQ_NO, fastcodec.SRC_SYSTEM, fastcodec.SRC_COMPONENT]].tolist() == [
        lay.msgid,
        seq,
        sysid,
        compid,
    ]
    msg = mavlink2.MAVLink(None).decode(bytearray(expected))
    (got,) = fastcodec.payload_records(lay, parsed, np.arange(1))
    mine, theirs = decoded_values(lay, got), pymavlink_values(lay, msg)
    assert all(same_value(mine[n], theirs[n]) for n in lay.dtype.names)
    # the float64 columns hold the same values, one scalar (or byte of a char array) per column
    rows, columns = fastcodec.decode_columns(lay, parsed, lay.spec_of(*lay.dtype.names))
    assert rows.tolist() == [0]
    flat: list = []
    for name in lay.dtype.names:
        value = theirs[name]
        if isinstance(value, bytes):
            width = lay.dtype.fields[name][0].itemsize
            value = list(value.ljust(width, b"\x00"))
        flat += value if isinstance(value, list) else [value]
    assert all(same_value(float(a), float(b)) for a, b in zip(columns[0].tolist(), flat, strict=True))


@given(chain_message(), st.integers(0, 255))
def test_value_columns_pack_what_records_pack_and_refuse_what_builders_refuse(drawn, seq):
    lay, values = drawn
    rec = records_from_values(lay, values)
    columns = np.zeros((1, lay.num_columns))
    k = 0
    for name in lay.dtype.names:
        value = rec[name][0].tolist()
        if isinstance(value, bytes):
            width = lay.dtype.fields[name][0].itemsize
            value = list(value.ljust(width, b"\x00"))
        for v in value if isinstance(value, list) else [value]:
            columns[0, k] = v
            k += 1
    assert k == lay.num_columns
    table_a, table_b = (fastcodec.SenderTable([1], [1]) for _ in range(2))
    table_a.table[0, fastcodec.SEQ] = table_b.table[0, fastcodec.SEQ] = seq
    frame, _ = fastcodec.encode(lay, rec, np.zeros(1, np.int64), table_a)
    floats = [n for n in lay.dtype.names if lay.dtype.fields[n][0].base.kind == "f"]
    finite = all(np.isfinite(rec[n]).all() for n in floats)
    if finite:
        got, _ = fastcodec.encode_columns(lay, columns, table_b.everyone, table_b)
        assert got.tobytes() == frame.tobytes()
    else:  # the builders refuse a float that is not finite; so do the value columns, naming the field
        with pytest.raises(ValueError, match=rf"{lay.name}\.({'|'.join(floats)}) = "):
            fastcodec.encode_columns(lay, columns, table_b.everyone, table_b)
        assert table_b.table[0, fastcodec.FRAMES_SENT] == 0


def test_value_columns_refuse_integers_that_do_not_fit():
    lay = batch_messages.SETPOINT
    table = fastcodec.SenderTable([1], [1])
    for field_name, bad in (("target_system", 256.0), ("type_mask", -1.0), ("time_boot_ms", 0.5)):
        values = np.zeros((1, lay.num_columns))
        values[0, lay.column(field_name)] = bad
        with pytest.raises(ValueError, match=rf"SET_POSITION_TARGET_LOCAL_NED\.{field_name} = {bad!r}"):
            fastcodec.encode_columns(lay, values, table.everyone, table)
    assert table.table[0, fastcodec.FRAMES_SENT] == 0


def test_sequence_numbers_wrap_at_256_per_sender_as_pymavlink_s():
    pipes = [MemoryPipe(), MemoryPipe()]
    fast = MemoryEndpoints([p.ground for p in pipes], [255, 255], [190, 190])
    slow = [MavEndpoint(MemoryPipe().ground, 255, 190) for _ in range(2)]
    taps = [[], []]
    for k, ep in enumerate(slow):
        ep._writer.write = taps[k].append  # what pymavlink's send writes
    heartbeat = messages.heartbeat_ground()
    rows = batch_messages.heartbeats(heartbeat, 2)
    for k in range(600):
        fast.send(batch_messages.HEARTBEAT, rows)
        slow[0].send(heartbeat, T0_US)
        slow[1].send(heartbeat, T0_US)
        if k % 3 == 0:  # a second message type on link 1 only: the sequence is the sender's, over every type
            fast.send(batch_messages.HEARTBEAT, rows[:1], links=np.array([1]))
            slow[1].send(heartbeat, T0_US)
    for k, pipe in enumerate(pipes):
        got = pipe.vehicle.recv_chunks()
        assert got == taps[k]
        assert [frame[4] for frame in got[:258]] == [*range(256), 0, 1]
    assert fast.link_stats() == [ep.stats for ep in slow]


# --------------------------------------------------------------------------------------------------
# The batch builders are the builders of uavflight.mavlink.messages


def _compiled_frames(lay, columns, sysid=1, compid=1) -> list[bytes]:
    table = fastcodec.SenderTable([sysid] * len(columns), [compid] * len(columns))
    data, offsets = fastcodec.encode_columns(lay, columns, table.everyone, table)
    blob = data.tobytes()
    return [blob[a:b] for a, b in zip(offsets[:-1].tolist(), offsets[1:].tolist(), strict=True)]


finite = st.floats(min_value=-1e6, max_value=1e6)
vec = st.tuples(finite, finite, finite)


@given(st.lists(st.tuples(st.integers(1, 255), vec, vec, vec, vec), min_size=1, max_size=5), st.integers(0, 2**32 - 1))
def test_batch_builders_give_the_builders_frames(rows, time_boot_ms):
    sysids = np.array([r[0] for r in rows])
    pos, vel, acc, ang = (np.array([r[k] for r in rows]) for k in (1, 2, 3, 4))
    ang = np.clip(ang / 1e5, -10, 10)
    home = GeoHome()
    lat, lon, alt = ned_to_geodetic(pos / 10, home)
    gp_vel = np.clip(vel / 1e4, -300, 300)
    cases = [
        (
            batch_messages.setpoints(sysids, time_boot_ms, pos, vel, acc),
            [
                messages.setpoint_local_ned(int(s), time_boot_ms, p, v, a)
                for s, p, v, a in zip(sysids, pos, vel, acc, strict=True)
            ],
        ),
        (
            batch_messages.position_targets(time_boot_ms, pos, vel, acc),
            [messages.position_target_local_ned(time_boot_ms, p, v, a) for p, v, a in zip(pos, vel, acc, strict=True)],
        ),
        (
            batch_messages.local_positions(time_boot_ms, pos, vel),
            [messages.local_position_ned(time_boot_ms, p, v) for p, v in zip(pos, vel, strict=True)],
        ),
        (
            batch_messages.attitudes(time_boot_ms, ang, ang[:, ::-1]),
            [messages.attitude(time_boot_ms, *a, *a[::-1]) for a in ang.tolist()],
        ),
        (
            batch_messages.global_positions(time_boot_ms, lat, lon, alt, -pos[:, 2] / 10, gp_vel, ang[:, 2]),
            [
                messages.global_position_int_geodetic(time_boot_ms, *row)
                for row in zip(
                    lat.tolist(), lon.tolist(), alt.tolist(), (-pos[:, 2] / 10).tolist(), gp_vel.tolist(),
                    ang[:, 2].tolist(), strict=True,
                )
            ],
        ),
        (
            batch_messages.named_values(time_boot_ms, "energy_j", pos[:, 0]),
            [messages.named_value_float(time_boot_ms, "energy_j", v) for v in pos[:, 0].tolist()],
        ),
    ]
    for columns, msgs in cases:
        lay = fastcodec.layout(msgs[0].get_type())
        assert _compiled_frames(lay, columns) == [pymavlink_frame(m, 0, 1, 1) for m in msgs], lay.name


@given(
    st.lists(
        st.tuples(
            st.floats(0, 1e9), st.floats(0, 655.34), st.floats(0, 327.0), st.floats(0, 1), st.floats(0, 7e9)
        ),
        min_size=1,
        max_size=5,
    )
)
def test_batch_batteries_are_the_builder_s(rows):
    e, v, i, r, c = (np.array([row[k] for row in rows]) for k in range(5))
    msgs = [
        messages.battery_status(*row[:4], charge_consumed_c=row[4]) for row in rows
    ]
    assert _compiled_frames(batch_messages.BATTERY, batch_messages.batteries(e, v, i, r, c)) == [
        pymavlink_frame(m, 0, 1, 1) for m in msgs
    ]


def test_batch_builders_refuse_what_the_builders_refuse():
    ok = np.zeros((2, 3))
    bad = ok.copy()
    bad[1, 0] = math.nan
    with pytest.raises(ValueError, match=r"SET_POSITION_TARGET_LOCAL_NED\.x"):
        _compiled_frames(batch_messages.SETPOINT, batch_messages.setpoints(np.array([1, 2]), 0, bad, ok, ok))
    with pytest.raises(ValueError, match="time_boot_ms = -1"):
        batch_messages.local_positions(-1, ok, ok)
    with pytest.raises(ValueError, match=r"GLOBAL_POSITION_INT\.lat"):
        batch_messages.global_positions(0, np.array([91.0]), np.zeros(1), np.zeros(1), np.zeros(1), ok[:1], np.zeros(1))
    with pytest.raises(ValueError, match=r"BATTERY_STATUS\.current_battery"):
        one = np.ones(1)
        batch_messages.batteries(one, one, -one, one / 2, one)
    with pytest.raises(ValueError, match=r"GLOBAL_POSITION_INT\.vx"):
        columns = batch_messages.global_positions(
            0, np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), np.array([[400.0, 0, 0]]), np.zeros(1)
        )
        _compiled_frames(batch_messages.GLOBAL_POSITION, columns)


# --------------------------------------------------------------------------------------------------
# Bad input: the same messages and counters as pymavlink's parser


def _chunk_pool() -> list[bytes]:
    mav = mavlink2.MAVLink(None, 255, 190)
    frames = [messages.setpoint_local_ned(1, k, [k, 2.0, -3.0], [0.5, 0, 0], [0, 0, 0]).pack(mav) for k in range(3)]
    frames.append(messages.local_position_ned(7, [1.0, 2.0, -3.0], [0.5, 0.0, 0.1]).pack(mav))
    frames.append(messages.heartbeat_vehicle().pack(mav))  # a 9-byte payload whose zero tail is cut
    other = mavlink2.MAVLink(None, 3, 1)
    frames.append(messages.attitude(5, 0.1, 0.2, 0.3, 0, 0, 0).pack(other))  # from another system
    v1 = messages.heartbeat_ground().pack(mav, force_mavlink1=True)
    signer = mavlink2.MAVLink(None, 255, 190)
    signer.signing.secret_key, signer.signing.sign_outgoing = b"k" * 32, True
    signer.signing.timestamp = (T0_US - SIGNING_EPOCH_UNIX_US) // 10
    signed = messages.heartbeat_ground().pack(signer)
    sys_status = mavlink2.MAVLink_sys_status_message(1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13).pack(mav)
    unknown = development.MAVLink_mission_checksum_message(0, 12345).pack(development.MAVLink(None, 255, 190))
    flipped = bytearray(frames[0])
    flipped[20] ^= 0x10
    bad_flags = bytearray(frames[1])
    bad_flags[2] = 0x02
    return [
        *frames,
        v1,
        signed,
        sys_status,  # a message of the dialect the chain does not use: good, and passed on
        unknown,
        bytes(flipped),
        bytes(bad_flags),
        frames[0][:9],  # cut inside the header
        frames[1][:30],  # cut inside the payload
        frames[2] + frames[3],  # two frames in one chunk
        b"\x00\x13junk",
        b"\xfd",
        b"\xfe\x05",
        frames[3][5:],  # the tail of a frame without its start
        bytes(range(200, 256)),
    ]


_POOL = _chunk_pool()


def _seen(msgs) -> list[tuple]:
    return [(bytes(m.get_msgbuf()), m.get_msgId(), m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) for m in msgs]


def _seen_batch(batch, link: int) -> list[tuple]:
    out = []
    for row in np.flatnonzero(batch.link == link).tolist():
        header = (int(batch.msgid[row]), int(batch.sysid[row]), int(batch.compid[row]), int(batch.seq[row]))
        out.append((batch.frame(row), *header))
    return out


@given(st.lists(st.tuples(st.integers(0, 2), st.integers(0, len(_POOL) - 1), st.booleans()), max_size=60))
def test_corrupt_cut_unknown_and_junk_input_gives_pymavlink_s_messages_and_stats(events):
    """Three links, chunks from the pool in random order, polled at random moments: the compiled endpoints give,
    per link, the good frames (bytes, id, sender, sequence) and the LinkStats of a pymavlink endpoint on the same
    chunks, and pymavlink's own packet and error totals for the bytes of each poll fed to it at once."""
    fast_pipes = [MemoryPipe() for _ in range(3)]
    slow_pipes = [MemoryPipe() for _ in range(3)]
    stream_pipes = [MemoryPipe() for _ in range(3)]
    fast = MemoryEndpoints([p.vehicle for p in fast_pipes], [1, 2, 3], [1, 1, 1])
    slow = [MavEndpoint(p.vehicle, i + 1, 1) for i, p in enumerate(slow_pipes)]
    stream = [MavEndpoint(ByteStream(p.vehicle), i + 1, 1) for i, p in enumerate(stream_pipes)]
    got_fast, got_slow, got_stream = ([[] for _ in range(3)] for _ in range(3))
    for link, index, poll_now in [*events, (0, 0, True)]:
        for pipes in (fast_pipes, slow_pipes, stream_pipes):
            pipes[link].ground.send(_POOL[index])
        if poll_now:
            batch = fast.poll()
            for i in range(3):
                got_fast[i] += _seen_batch(batch, i)
                got_slow[i] += _seen(slow[i].poll(T0_US))
                got_stream[i] += _seen(stream[i].poll(T0_US))
    assert got_fast == got_slow == got_stream
    assert fast.link_stats() == [ep.stats for ep in slow]
    packets, errors = fast.parser_totals()
    assert packets == [ep.mav.total_packets_received for ep in stream]
    assert errors == [ep.mav.total_receive_errors for ep in stream]
    assert fast.pending_bytes() == [ep.mav.buf_len() for ep in stream]


def test_a_frame_cut_between_polls_waits_for_its_rest():
    pipe = MemoryPipe()
    fast = MemoryEndpoints([pipe.vehicle], [1], [1])
    frame = _POOL[0]
    pipe.ground.send(frame[:7])
    assert len(fast.poll()) == 0 and fast.pending_bytes() == [7]
    pipe.ground.send(frame[7:] + _POOL[1])
    batch = fast.poll()
    assert [batch.frame(0), batch.frame(1)] == [frame, _POOL[1]]
    assert fast.pending_bytes() == [0]
    assert fast.link_stats()[0].frames_ok == 2 and fast.link_stats()[0].bytes_received == len(frame) + len(_POOL[1])


def test_compiled_endpoints_speak_on_memory_pipes_only_and_check_ids():
    with pytest.raises(ValueError, match="MemoryPipe ends only"):
        MemoryEndpoints([ByteStream(MemoryPipe().ground)], [1], [1])
    with pytest.raises(ValueError, match="sysid = 0"):
        MemoryEndpoints([MemoryPipe().ground], [0], [1])
    with pytest.raises(ValueError, match="one each per link"):
        MemoryEndpoints([MemoryPipe().ground], [1, 2], [1])
    with pytest.raises(ValueError, match="not in pymavlink"):
        fastcodec.layout("NO_SUCH_MESSAGE")
    assert uses_compiled(MavlinkCodec.COMPILED, signed=False, recorded=False)
    assert not uses_compiled(MavlinkCodec.COMPILED, signed=True, recorded=False)
    assert not uses_compiled(MavlinkCodec.COMPILED, signed=False, recorded=True)
    assert not uses_compiled(MavlinkCodec.PYMAVLINK, signed=False, recorded=False)
    with pytest.raises(ValueError, match="MavlinkCodec"):
        uses_compiled("compiled", signed=False, recorded=False)
    with pytest.raises(ValueError, match="codec"):
        FleetConfig(codec="compiled")


# --------------------------------------------------------------------------------------------------
# A whole RUCKIG flight: the same bytes on every link with either codec


@pytest.fixture
def link_taps(monkeypatch):
    """Every chunk any MemoryEnd sends, by the sending end."""
    sent: dict[MemoryEnd, list[bytes]] = {}
    send = MemoryEnd.send

    def tapped(self, data):
        sent.setdefault(self, []).append(bytes(data))
        send(self, data)

    monkeypatch.setattr(MemoryEnd, "send", tapped)
    return sent


def _fly(sent, codec: MavlinkCodec, worlds: int, uavs: int, slots: int, seed: int) -> dict:
    sent.clear()
    limits = KinematicLimits()
    rng = np.random.default_rng(seed)
    fleet = Fleet(worlds, uavs, limits=limits, config=FleetConfig(mode=FlightMode.RUCKIG, codec=codec))
    try:
        fleet.reset(rng.uniform(200, 800, (worlds, uavs, 2)), seed=seed)
        chain = fleet._backend
        assert (chain.ground.bank is not None) == (codec is MavlinkCodec.COMPILED)
        flown = []
        for slot in range(slots):
            mag = rng.uniform(0, limits.accel_max_mps2, (worlds, uavs))
            ang = rng.uniform(0, 2 * np.pi, (worlds, uavs))
            flight = fleet.step(np.stack((mag * np.cos(ang), mag * np.sin(ang)), axis=-1))
            flown.append({f.name: getattr(flight, f.name) for f in dataclasses.fields(flight) if f.name != "reference"})
            if slot % 7 == 3:
                fleet.send_named_values({"reward": rng.normal(size=(worlds, uavs)), "e_fly_j": flight.energy_fly_j})
        links = [(sent.get(p.ground, []), sent.get(p.vehicle, [])) for p in chain._pipes]
        return {"links": links, "flown": flown, "counts": fleet.link_counts()}
    finally:
        fleet.close()


def _same_flight(a: dict, b: dict) -> None:
    assert len(a["links"]) == len(b["links"])
    for (up_a, down_a), (up_b, down_b) in zip(a["links"], b["links"], strict=True):
        assert up_a == up_b  # ground -> vehicle, chunk for chunk
        assert down_a == down_b  # vehicle -> ground
        assert up_a and down_a
    for slot_a, slot_b in zip(a["flown"], b["flown"], strict=True):
        for name, value in slot_a.items():
            np.testing.assert_array_equal(np.asarray(value), np.asarray(slot_b[name]), err_msg=name)
    for name, value in a["counts"].items():
        np.testing.assert_array_equal(value, b["counts"][name], err_msg=name)


def test_a_ruckig_flight_puts_the_same_bytes_on_every_link_with_either_codec(link_taps):
    slow = _fly(link_taps, MavlinkCodec.PYMAVLINK, worlds=1, uavs=2, slots=20, seed=3)
    fast = _fly(link_taps, MavlinkCodec.COMPILED, worlds=1, uavs=2, slots=20, seed=3)
    _same_flight(slow, fast)
    assert fast["counts"]["setpoints_accepted"].sum() == 2 * 20 * 10
    kinds = {frame[7] for up, down in fast["links"] for frame in up + down}
    assert kinds == {0, 30, 32, 33, 84, 85, 147, 251}  # every message type the chain sends (and NAMED_VALUE_FLOAT)


@pytest.mark.slow
def test_a_whole_ruckig_episode_puts_the_same_bytes_on_every_link_with_either_codec(link_taps):
    slots = 200  # the paper's episode
    slow = _fly(link_taps, MavlinkCodec.PYMAVLINK, worlds=2, uavs=5, slots=slots, seed=11)
    fast = _fly(link_taps, MavlinkCodec.COMPILED, worlds=2, uavs=5, slots=slots, seed=11)
    _same_flight(slow, fast)
    # the episode outlives the 8-bit sequence numbers many times over
    assert max(len(up) for up, _ in fast["links"]) > 8 * 256


def test_signed_or_recorded_chains_speak_through_pymavlink(tmp_path):
    key = tmp_path / "key"
    key.write_text("passphrase\n")
    fleet = Fleet(1, 2, limits=KinematicLimits(), config=FleetConfig(mode=FlightMode.RUCKIG, signing_key_file=key))
    try:
        fleet.reset(np.full((1, 2, 2), 500.0), seed=0)
        chain = fleet._backend
        assert chain.ground.bank is None and chain.vehicles.bank is None
        fleet.step(np.zeros((1, 2, 2)))
        assert fleet.link_counts()["setpoints_accepted"].sum() == 20
    finally:
        fleet.close()
