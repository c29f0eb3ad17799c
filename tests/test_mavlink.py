"""The MAVLink layer: builders -> pymavlink -> links -> pymavlink -> decoders, signing, tlogs."""

from __future__ import annotations

import hashlib
import math
import random
import re
import struct
import subprocess
import sys
import time
from collections import Counter

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink import mavextra
from pymavlink.dialects.v20 import development

from uavflight.frames import GeoHome, ned_to_xyz, xyz_to_ned
from uavflight.mavlink.endpoint import MavEndpoint, addressed_to
from uavflight.mavlink.links import ByteStream, MemoryEnd, MemoryPipe, UdpLink
from uavflight.mavlink.messages import (
    GROUND_COMPID,
    GROUND_SYSID,
    MAV_FRAME_LOCAL_NED,
    TYPE_MASK_POS_ONLY,
    TYPE_MASK_POS_VEL,
    TYPE_MASK_POS_VEL_ACC,
    TYPE_MASK_VEL_ONLY,
    VEHICLE_COMPID,
    attitude,
    attitude_from_msg,
    battery_from_msg,
    battery_status,
    global_position_from_msg,
    global_position_int,
    global_position_int_geodetic,
    heartbeat_from_msg,
    heartbeat_ground,
    heartbeat_vehicle,
    local_position_from_msg,
    local_position_ned,
    mavlink2,
    named_value_float,
    named_value_from_msg,
    position_target_from_msg,
    position_target_local_ned,
    setpoint_from_msg,
    setpoint_local_ned,
)
from uavflight.mavlink.signing import SIGNING_EPOCH_UNIX_US, SigningConfig
from uavflight.mavlink.tlog import TlogWriter, read_tlog

# 2025-01-01T00:00:00Z: a simulated clock start after the 2015 signing epoch.
T0_US = 1_735_689_600_000_000
KEY_A = hashlib.sha256(b"alpha").digest()
KEY_B = hashlib.sha256(b"bravo").digest()


def f32(x: float) -> float:
    """x as float32 holds it: what a MAVLink float field gives back."""
    return float(np.float32(x))


def pair(sysid: int = 1, **ground_kwargs):
    pipe = MemoryPipe()
    ground = MavEndpoint(pipe.ground, GROUND_SYSID, GROUND_COMPID, **ground_kwargs)
    vehicle = MavEndpoint(pipe.vehicle, sysid, VEHICLE_COMPID)
    return pipe, ground, vehicle


def through(msg, *, sysid: int = 1):
    """Send msg vehicle -> ground and return what the ground parsed."""
    _, ground, vehicle = pair(sysid)
    vehicle.send(msg, T0_US)
    out = ground.poll()
    assert len(out) == 1
    return out[0]


def sample_setpoint(time_boot_ms: int = 100, target: int = 1):
    return setpoint_local_ned(
        target, time_boot_ms, [1.5, -2.25, -30.0], [0.1, 0.2, -0.3], [0.01, 0.02, 0.03]
    )


# --------------------------------------------------------------------------------------------------
# Constants


def test_constants_come_from_pymavlink_enums():
    d = mavlink2
    assert GROUND_SYSID == 255
    assert GROUND_COMPID == d.MAV_COMP_ID_MISSIONPLANNER == 190
    assert VEHICLE_COMPID == d.MAV_COMP_ID_AUTOPILOT1 == 1
    assert MAV_FRAME_LOCAL_NED == d.MAV_FRAME_LOCAL_NED == 1
    # position, velocity, acceleration used: exactly the two yaw bits set (1024 + 2048)
    assert TYPE_MASK_POS_VEL_ACC == 3072
    assert TYPE_MASK_POS_VEL == 3072 + 64 + 128 + 256
    assert TYPE_MASK_POS_ONLY == 3072 + 8 + 16 + 32 + 64 + 128 + 256
    assert TYPE_MASK_VEL_ONLY == 3072 + 1 + 2 + 4 + 64 + 128 + 256
    assert SIGNING_EPOCH_UNIX_US == 1420070400 * 10**6  # 2015-01-01T00:00:00Z


# --------------------------------------------------------------------------------------------------
# Round trips of every message type through a MemoryPipe


def test_setpoint_round_trip_ned_and_float32():
    _, ground, vehicle = pair()
    pos_xyz = np.array([40.0, 25.0, 100.0])  # MEC: 40 m east, 25 m north, 100 m up
    pos_ned = xyz_to_ned(pos_xyz).tolist()
    assert pos_ned == [25.0, 40.0, -100.0]
    ground.send(setpoint_local_ned(1, 1234, pos_ned, [3.0, -4.0, 0.5], [0.25, 0.0, -1.0]), T0_US)
    (msg,) = vehicle.poll()
    assert msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert msg.get_msgbuf()[0] == 0xFD  # MAVLink 2
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (255, 190)
    assert (msg.target_system, msg.target_component) == (1, 1)
    assert msg.coordinate_frame == MAV_FRAME_LOCAL_NED
    assert msg.type_mask == TYPE_MASK_POS_VEL_ACC
    assert (msg.yaw, msg.yaw_rate) == (0.0, 0.0)
    t_ms, pos, vel, acc = setpoint_from_msg(msg)
    assert t_ms == 1234
    assert pos == (25.0, 40.0, -100.0)
    assert vel == (3.0, -4.0, 0.5)
    assert acc == (0.25, 0.0, -1.0)
    np.testing.assert_array_equal(ned_to_xyz(pos), pos_xyz)
    # values that float32 cannot hold come back rounded to float32, not to anything else
    ground.send(setpoint_local_ned(1, 0, [0.1, 1e-3, 123.456], [0.3, 0, 0], [0, 0, 0]), T0_US)
    _, pos, vel, _ = setpoint_from_msg(vehicle.poll()[0])
    assert pos == (f32(0.1), f32(1e-3), f32(123.456)) and vel[0] == f32(0.3)


def test_setpoint_accepts_tuples_lists_and_array_rows():
    rows = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    a = setpoint_local_ned(1, 1, rows[0], rows[1], (0.0, 0.0, 0.0))
    b = setpoint_local_ned(1, 1, rows.tolist()[0], rows.tolist()[1], [0.0, 0.0, 0.0])
    mav = mavlink2.MAVLink(None, 255, 190)
    frame_a = a.pack(mav)
    assert frame_a == b.pack(mav)


def test_local_position_round_trip():
    msg = through(local_position_ned(5000, [10.0, -20.0, -50.0], [1.0, 2.0, -0.5]))
    assert msg.get_type() == "LOCAL_POSITION_NED"
    assert local_position_from_msg(msg) == (5000, (10.0, -20.0, -50.0), (1.0, 2.0, -0.5))


def test_position_target_round_trip():
    msg = through(position_target_local_ned(77, [1.0, 2.0, -3.0], [0.5, 0.0, 0.0], [0.0, 0.125, 0.0]))
    assert msg.get_type() == "POSITION_TARGET_LOCAL_NED"
    assert msg.coordinate_frame == MAV_FRAME_LOCAL_NED and msg.type_mask == TYPE_MASK_POS_VEL_ACC
    assert position_target_from_msg(msg) == (77, (1.0, 2.0, -3.0), (0.5, 0.0, 0.0), (0.0, 0.125, 0.0))


def test_attitude_round_trip():
    msg = through(attitude(9, 0.1, -0.2, math.pi / 2, 0.01, -0.02, 0.5))
    t_ms, angles, rates = attitude_from_msg(msg)
    assert t_ms == 9
    assert angles == (f32(0.1), f32(-0.2), f32(math.pi / 2))
    assert rates == (f32(0.01), f32(-0.02), 0.5)


def test_global_position_int_units_against_pymavlink_gps_offset():
    home = GeoHome()
    north, east, down = 300.0, -150.0, -120.0
    msg = through(global_position_int(42, [north, east, down], [1.237, -2.5, 0.333], -math.pi / 2, home))
    assert msg.get_type() == "GLOBAL_POSITION_INT"
    # an independent reference: pymavlink's great-circle offset (agrees with the flat-earth one to ~mm here)
    lat_ref, lon_ref = mavextra.gps_offset(home.lat_deg, home.lon_deg, east, north)
    assert abs(msg.lat - lat_ref * 1e7) <= 2 and abs(msg.lon - lon_ref * 1e7) <= 2  # degE7, 1e-7 deg ~ 1 cm
    assert msg.alt == round((home.alt_msl_m + 120.0) * 1000)  # mm above mean sea level
    assert msg.relative_alt == 120_000  # mm above home
    assert (msg.vx, msg.vy, msg.vz) == (124, -250, 33)  # cm/s, rounded to nearest
    assert msg.hdg == 27000  # yaw -90 deg: heading west, 270.00 deg
    t_ms, lat, lon, alt, rel, vel, yaw = global_position_from_msg(msg)
    assert t_ms == 42 and rel == 120.0 and vel == (1.24, -2.5, 0.33)
    assert yaw == pytest.approx(3 * math.pi / 2)
    assert lat == pytest.approx(lat_ref, abs=2e-7) and lon == pytest.approx(lon_ref, abs=2e-7)
    assert alt == pytest.approx(home.alt_msl_m + 120.0, abs=1e-3)


def test_global_position_int_geodetic_and_heading_wrap():
    msg = through(
        global_position_int_geodetic(1, -35.0, 149.0, 600.0, 16.0, [0, 0, 0], 2 * math.pi - 1e-6)
    )
    assert (msg.lat, msg.lon, msg.alt, msg.relative_alt) == (-350_000_000, 1_490_000_000, 600_000, 16_000)
    assert msg.hdg == 0  # 359.99994 deg rounds to 36000 cdeg, which is heading 0
    assert through(global_position_int_geodetic(1, 0, 0, 0, 0, [0, 0, 0], 2.5 * math.pi)).hdg == 9000


def test_battery_status_units():
    msg = through(
        battery_status(12345.6, 22.2, 6.789, 0.734, charge_consumed_c=3600.0, time_remaining_s=600)
    )
    assert msg.get_type() == "BATTERY_STATUS"
    assert msg.energy_consumed == 123  # hJ
    assert msg.voltages == [22200] + [65535] * 9  # mV, unused cells UINT16_MAX
    assert msg.current_battery == 679  # cA
    assert msg.battery_remaining == 73  # %
    assert msg.current_consumed == 1000  # mAh: 3600 C = 1 Ah
    assert msg.time_remaining == 600
    assert msg.temperature == 32767  # unknown
    assert msg.battery_function == mavlink2.MAV_BATTERY_FUNCTION_ALL
    assert msg.type == mavlink2.MAV_BATTERY_TYPE_LIPO
    assert battery_from_msg(msg) == (12300.0, 22.2, 6.79, 0.73)


def test_battery_status_unknowns_and_high_voltage_split():
    msg = through(battery_status(0.0, 70.0, None, None))
    # MAVLink: above 65.534 V, cell 0 holds 65534 mV and cell 1 the rest
    assert msg.voltages[:3] == [65534, 4466, 65535]
    assert (msg.current_battery, msg.battery_remaining, msg.current_consumed, msg.time_remaining) == (
        -1,
        -1,
        -1,
        0,
    )
    assert battery_from_msg(msg) == (0.0, 70.0, None, None)
    assert battery_from_msg(through(battery_status(0.0, 65.534, 0.0, 1.0)))[1:] == (65.534, 0.0, 1.0)


def test_heartbeats():
    msg = through(heartbeat_vehicle())
    d = mavlink2
    assert heartbeat_from_msg(msg) == (
        d.MAV_TYPE_QUADROTOR,
        d.MAV_AUTOPILOT_ARDUPILOTMEGA,
        d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | d.MAV_MODE_FLAG_GUIDED_ENABLED | d.MAV_MODE_FLAG_SAFETY_ARMED,
        4,  # ArduCopter GUIDED
        d.MAV_STATE_ACTIVE,
    )
    assert msg.mavlink_version == 3
    assert heartbeat_from_msg(through(heartbeat_ground()))[:2] == (
        d.MAV_TYPE_GCS,
        d.MAV_AUTOPILOT_INVALID,
    )


def test_named_value_float_round_trip_and_name_limit():
    msg = through(named_value_float(3, "energy_j", 1234.5))
    assert named_value_from_msg(msg) == (3, "energy_j", 1234.5)
    assert named_value_from_msg(through(named_value_float(3, "abcdefghij", -1.0)))[1] == "abcdefghij"
    for bad in ("abcdefghijk", "", "naïve", "a\x00b"):
        with pytest.raises(ValueError, match=r"NAMED_VALUE_FLOAT\.name"):
            named_value_float(3, bad, 1.0)


def test_into_reuses_the_message_and_packs_identical_frames():
    fresh_mav = mavlink2.MAVLink(None, 255, 190)
    reuse_mav = mavlink2.MAVLink(None, 255, 190)
    reused = None
    first_frame = None
    for k in range(3):
        args = (2, 10 * k, [k, 2.0 * k, -3.0], [0.5, 0.0, k], [0.0, 0.1, 0.0])
        fresh = setpoint_local_ned(*args)
        out = setpoint_local_ned(*args, into=reused)
        if reused is not None:
            assert out is reused
        reused = out
        frame = reused.pack(reuse_mav)
        first_frame = frame if first_frame is None else first_frame
        assert frame == fresh.pack(fresh_mav)
    # frames already packed are immutable bytes: later updates cannot reach them
    assert first_frame == setpoint_local_ned(2, 0, [0, 0, -3.0], [0.5, 0.0, 0], [0.0, 0.1, 0.0]).pack(
        mavlink2.MAVLink(None, 255, 190)
    )
    lp = local_position_ned(1, [1, 2, 3], [4, 5, 6])
    assert local_position_ned(2, [7, 8, 9], [0, 0, 0], into=lp) is lp and (lp.time_boot_ms, lp.x) == (2, 7)
    with pytest.raises(ValueError, match="into"):
        local_position_ned(1, [1, 2, 3], [4, 5, 6], into=sample_setpoint())


def test_addressed_to_lets_a_vehicle_ignore_other_sysids():
    _, ground, vehicle = pair(sysid=1)
    ground.send(sample_setpoint(target=1), T0_US)
    ground.send(sample_setpoint(target=2), T0_US)  # wrongly routed onto vehicle 1's link
    ground.send(sample_setpoint(target=0), T0_US)  # broadcast
    msgs = vehicle.poll()
    assert [m.target_system for m in msgs] == [1, 2, 0]
    assert [addressed_to(m, 1) for m in msgs] == [True, False, True]
    assert addressed_to(heartbeat_vehicle(), 7)  # no target: for everyone


# --------------------------------------------------------------------------------------------------
# Bad input


def test_out_of_range_values_raise_naming_the_field():
    cases = [
        (
            lambda: global_position_int_geodetic(1, 0, 0, 0, 0, [327.68, 0, 0], 0.0),
            r"GLOBAL_POSITION_INT\.vx",
        ),
        (
            lambda: global_position_int_geodetic(1, 0, 0, 0, 0, [0, -400, 0], 0.0),
            r"GLOBAL_POSITION_INT\.vy",
        ),
        (
            lambda: global_position_int_geodetic(1, 91, 0, 0, 0, [0, 0, 0], 0.0),
            r"GLOBAL_POSITION_INT\.lat",
        ),
        (
            lambda: global_position_int_geodetic(1, 0, 0, 3e6, 0, [0, 0, 0], 0.0),
            r"GLOBAL_POSITION_INT\.alt",
        ),
        (
            lambda: global_position_int_geodetic(1, 0, 0, 0, 0, [0, 0, 0], math.nan),
            r"GLOBAL_POSITION_INT\.hdg",
        ),
        (lambda: setpoint_local_ned(1, 0, [math.nan, 0, 0], [0, 0, 0], [0, 0, 0]), r"LOCAL_NED\.x = nan"),
        (lambda: setpoint_local_ned(1, 0, [0, 0, 0], [0, 1e39, 0], [0, 0, 0]), r"LOCAL_NED\.vy"),
        (lambda: setpoint_local_ned(1, 0, [0, 0, 0], [0, 0, 0], [0, 0, math.inf]), r"LOCAL_NED\.afz"),
        (lambda: setpoint_local_ned(1, -1, [0, 0, 0], [0, 0, 0], [0, 0, 0]), r"time_boot_ms = -1"),
        (lambda: setpoint_local_ned(1, 2**32, [0, 0, 0], [0, 0, 0], [0, 0, 0]), r"time_boot_ms"),
        (lambda: setpoint_local_ned(1, 1.5, [0, 0, 0], [0, 0, 0], [0, 0, 0]), r"time_boot_ms = 1.5"),
        (lambda: setpoint_local_ned(256, 0, [0, 0, 0], [0, 0, 0], [0, 0, 0]), r"target_system"),
        (
            lambda: setpoint_local_ned(1, 0, [0, 0, 0], [0, 0, 0], [0, 0, 0], type_mask=1 << 13),
            r"type_mask",
        ),
        (lambda: setpoint_local_ned(1, 0, [0, 0], [0, 0, 0], [0, 0, 0]), r"pos_ned_m"),
        (lambda: local_position_ned(0, [0, 0, 0], None), r"vel_ned_mps"),
        (lambda: attitude(0, 0, 0, 0, 0, 0, math.nan), r"ATTITUDE\.yawspeed"),
        (lambda: battery_status(-1.0, 22.0, 1.0, 0.5), r"BATTERY_STATUS\.energy_consumed"),
        (lambda: battery_status(0.0, 22.0, 400.0, 0.5), r"BATTERY_STATUS\.current_battery"),
        (lambda: battery_status(0.0, 22.0, 1.0, 1.5), r"BATTERY_STATUS\.battery_remaining"),
        (lambda: battery_status(0.0, 700.0, 1.0, 0.5), r"BATTERY_STATUS\.voltages"),
        (lambda: named_value_float(0, "x", math.inf), r"NAMED_VALUE_FLOAT\.value"),
    ]
    for build, pattern in cases:
        with pytest.raises(ValueError, match=pattern):
            build()


@given(st.floats(min_value=-330.0, max_value=330.0))
def test_int16_velocity_rounds_to_nearest_or_raises(v_mps):
    cm_per_s = round(v_mps * 100)
    if -32768 <= cm_per_s <= 32767:
        msg = global_position_int_geodetic(0, 0.0, 0.0, 0.0, 0.0, [v_mps, 0.0, 0.0], 0.0)
        assert msg.vx == cm_per_s
        assert abs(msg.vx / 100 - v_mps) <= 0.005 + 1e-12
    else:
        with pytest.raises(ValueError, match=r"GLOBAL_POSITION_INT\.vx"):
            global_position_int_geodetic(0, 0.0, 0.0, 0.0, 0.0, [v_mps, 0.0, 0.0], 0.0)


def test_send_names_the_field_pymavlink_cannot_pack():
    _, ground, _ = pair()
    bad = mavlink2.MAVLink_heartbeat_message(2, 3, 137, -4, 4, 3)  # custom_mode is uint32
    with pytest.raises(ValueError, match=r"HEARTBEAT\.custom_mode"):
        ground.send(bad, T0_US)
    with pytest.raises(ValueError, match="time_us"):
        ground.send(heartbeat_vehicle(), 1.5)
    assert ground.stats.frames_sent == 0


def test_endpoint_refuses_bad_ids_and_requires_time_with_recorder(tmp_path):
    pipe = MemoryPipe()
    for sysid in (0, 256, True, 1.0):
        with pytest.raises(ValueError, match="sysid"):
            MavEndpoint(pipe.ground, sysid, 190)
    with pytest.raises(ValueError, match="link"):
        MavEndpoint(object(), 1, 1)
    rec = TlogWriter(tmp_path / "a.tlog")
    ep = MavEndpoint(pipe.ground, 255, 190, recorder=rec)
    with pytest.raises(ValueError, match="time_us is required"):
        ep.poll()
    rec.abort()


@given(st.binary(max_size=300))
def test_random_bytes_never_raise_and_are_counted(data):
    _, ground, vehicle = pair()
    ground.link.send(data)
    out = vehicle.poll()
    s = vehicle.stats
    assert s.bytes_received == len(data)
    assert len(out) == s.frames_ok
    if 0xFD not in data and 0xFE not in data:
        assert out == [] and s.junk_bytes == len(data)


def test_truncated_frames_are_counted_and_the_stream_recovers():
    mav = mavlink2.MAVLink(None, 255, 190)
    good = [sample_setpoint(time_boot_ms=k).pack(mav) for k in range(12)]
    for cut in (1, 2, 3, 10, len(good[0]) - 1):
        _, ground, vehicle = pair()
        ground.link.send(good[0][:cut])
        got = []
        for frame in good:
            ground.link.send(frame)
            got += vehicle.poll()
        # the cut frame's header claims bytes of the frames after it, which are lost with it; the parser
        # then resynchronises and every later frame arrives
        ks = [m.time_boot_ms for m in got]
        assert ks and ks == list(range(ks[0], 12)) and ks[0] <= 6, (cut, ks)
        assert vehicle.stats.frames_bad >= 1
        assert vehicle.stats.frames_ok == len(got)


def test_corrupt_and_unknown_frames_are_counted():
    _, ground, vehicle = pair()
    mav = mavlink2.MAVLink(None, 255, 190)
    good = [sample_setpoint(time_boot_ms=k).pack(mav) for k in range(3)]
    flipped = bytearray(good[0])
    flipped[20] ^= 0x10  # a payload bit: the CRC no longer matches
    ground.link.send(bytes(flipped) + good[1])
    assert [m.time_boot_ms for m in vehicle.poll()] == [1]
    assert vehicle.stats.frames_bad == 1
    # a valid frame of a message id the ardupilotmega dialect does not know
    dev = development.MAVLink(None, 255, 190)
    unknown = development.MAVLink_mission_checksum_message(0, 12345).pack(dev)
    assert unknown[7] == 53 and 53 not in mavlink2.mavlink_map
    ground.link.send(unknown + good[2])
    assert [m.time_boot_ms for m in vehicle.poll()] == [2]
    assert vehicle.stats.frames_bad == 2 and vehicle.stats.frames_ok == 2
    # cut frames and junk between good frames: never raises, every byte is counted as received
    rng = random.Random(3)
    sent = 0
    for _ in range(200):
        chunk = good[rng.randrange(3)][: rng.randrange(1, 60)] + rng.randbytes(5) + good[0]
        ground.link.send(chunk)
        sent += len(chunk)
        vehicle.poll()
    assert vehicle.stats.bytes_received == sent + len(flipped) + len(good[1]) + len(unknown) + len(good[2])
    assert vehicle.stats.frames_ok > 2 and vehicle.stats.junk_bytes > 0


def _chunk_pool() -> list[bytes]:
    plain = mavlink2.MAVLink(None, 255, 190)
    frames = [sample_setpoint(time_boot_ms=k).pack(plain) for k in range(3)]
    frames.append(local_position_ned(7, [1.0, 2.0, -3.0], [0.5, 0.0, 0.1]).pack(plain))
    signed = []
    for key, link_id in ((KEY_A, 1), (KEY_B, 2)):
        mav = mavlink2.MAVLink(None, 255, 190)
        mav.signing.secret_key, mav.signing.link_id, mav.signing.sign_outgoing = key, link_id, True
        mav.signing.timestamp = (T0_US - SIGNING_EPOCH_UNIX_US) // 10
        signed += [sample_setpoint(time_boot_ms=10 + k).pack(mav) for k in range(2)]
    dev = development.MAVLink(None, 255, 190)
    unknown = development.MAVLink_mission_checksum_message(0, 12345).pack(dev)
    flipped = bytearray(frames[0])
    flipped[20] ^= 0x10
    bad_flags = bytearray(frames[1])
    bad_flags[2] = 0x02
    return [
        *frames,
        *signed,
        unknown,
        bytes(flipped),
        bytes(bad_flags),
        frames[0][:9],  # cut inside the header
        frames[1][:30],  # cut inside the payload
        frames[2] + frames[3],  # two frames in one chunk
        b"\x00\x13junk",
        frames[3][5:],  # the tail of a frame without its start
    ]


_POOL = _chunk_pool()


@given(
    st.lists(st.tuples(st.integers(0, len(_POOL) - 1), st.booleans()), max_size=40),
    st.sampled_from(["none", "key", "key_allow_unsigned"]),
)
def test_whole_frame_decoding_gives_the_stream_parser_s_messages_and_counters(chunks, signing):
    # A MemoryPipe endpoint decodes each whole-frame chunk directly (mavlink._decode_whole_frames).
    # Against pymavlink's byte-stream parser fed the same chunks one at a time, every message and every
    # counter is the same; against the stream parser fed the chunks joined (as the endpoint did before),
    # the good messages and the endpoint's stats are (pymavlink splits a run of junk bytes into as many
    # bad-prefix messages as it got calls, so its own message counters depend on the chunking).
    def signing_config():
        return {
            "none": None,
            "key": SigningConfig(KEY_A),
            "key_allow_unsigned": SigningConfig(KEY_A, allow_unsigned=True),
        }[signing]

    pipes = [MemoryPipe() for _ in range(3)]
    fast = MavEndpoint(pipes[0].vehicle, 1, 1, signing=signing_config())
    per_chunk = MavEndpoint(ByteStream(pipes[1].vehicle), 1, 1, signing=signing_config())
    joined = MavEndpoint(ByteStream(pipes[2].vehicle), 1, 1, signing=signing_config())

    def seen(msgs):
        return [(type(m).__name__, bytes(m.get_msgbuf()), m.get_signed()) for m in msgs]

    got_fast, got_per_chunk, got_joined = [], [], []
    for index, poll_now in [*chunks, (0, True)]:
        for pipe in pipes:
            pipe.ground.send(_POOL[index])
        got_per_chunk += seen(per_chunk.poll(T0_US))
        if poll_now:
            got_fast += seen(fast.poll(T0_US))
            got_joined += seen(joined.poll(T0_US))
    assert got_fast == got_per_chunk == got_joined
    assert fast.stats == per_chunk.stats == joined.stats
    for name in (
        "total_bytes_received",
        "total_packets_received",
        "total_receive_errors",
        "expected_length",
        "have_prefix_error",
    ):
        assert getattr(fast.mav, name) == getattr(per_chunk.mav, name), name
    for name in ("sig_count", "goodsig_count", "badsig_count", "unsigned_count", "reject_count", "stream_timestamps"):
        assert getattr(fast.mav.signing, name) == getattr(per_chunk.mav.signing, name), name


# --------------------------------------------------------------------------------------------------
# Links


def test_memory_pipe_order_copy_and_close():
    pipe = MemoryPipe()
    assert pipe.vehicle.recv() == b""
    buf = bytearray(b"abc")
    pipe.ground.send(buf)
    buf[0] = ord("z")  # the pipe holds a copy
    pipe.ground.send(b"def")
    pipe.vehicle.send(b"up")
    assert pipe.vehicle.pending_bytes() == 6
    assert pipe.vehicle.recv() == b"abcdef"
    assert pipe.vehicle.recv() == b""
    assert pipe.ground.recv() == b"up"
    # The same bytes as the chunks they were sent in, each chunk once.
    assert pipe.vehicle.recv_chunks() == []
    pipe.ground.send(bytearray(b"gh"))
    pipe.ground.send(b"ijk")
    assert pipe.vehicle.recv_chunks() == [b"gh", b"ijk"]
    assert pipe.vehicle.recv_chunks() == [] and pipe.vehicle.recv() == b""
    pipe.ground.close()
    with pytest.raises(ValueError, match="closed"):
        pipe.ground.send(b"x")
    with pytest.raises(ValueError, match="closed"):
        pipe.ground.recv()
    with pytest.raises(ValueError, match="closed"):
        pipe.ground.recv_chunks()


def test_udp_delivers_a_bounded_number_of_frames_in_order():
    n = 60
    with UdpLink() as ground_link, UdpLink(remote=ground_link.local_address) as vehicle_link:
        ground_link.set_remote(*vehicle_link.local_address)
        ground = MavEndpoint(ground_link, GROUND_SYSID, GROUND_COMPID)
        vehicle = MavEndpoint(vehicle_link, 1, VEHICLE_COMPID)
        for k in range(n):
            ground.send(sample_setpoint(time_boot_ms=k), T0_US + 100_000 * k)
        got = []
        deadline = time.monotonic() + 5.0
        while len(got) < n and time.monotonic() < deadline:
            vehicle_link.wait(0.05)
            got += vehicle.poll()
        assert [m.time_boot_ms for m in got] == list(range(n))
        assert [m.get_seq() for m in got] == list(range(n))
        # and back: telemetry on the same pair of sockets
        vehicle.send(local_position_ned(7, [1, 2, 3], [0, 0, 0]), T0_US)
        back = []
        deadline = time.monotonic() + 5.0
        while not back and time.monotonic() < deadline:
            ground_link.wait(0.05)
            back = ground.poll()
        assert [m.get_type() for m in back] == ["LOCAL_POSITION_NED"]
        assert vehicle.stats.frames_bad == 0 and vehicle.stats.frames_ok == n
    with pytest.raises(ValueError, match="closed"):
        ground_link.recv()
    with UdpLink() as lonely, pytest.raises(ValueError, match="set_remote"):
        lonely.send(b"x")
    with pytest.raises(ValueError, match="port"):
        UdpLink(local_port=70000)


# --------------------------------------------------------------------------------------------------
# Signing


class Tap:
    """A link that keeps a copy of every chunk it sends."""

    def __init__(self, end: MemoryEnd) -> None:
        self.end = end
        self.sent: list[bytes] = []

    def send(self, data: bytes) -> None:
        self.sent.append(data)
        self.end.send(data)

    def recv(self) -> bytes:
        return self.end.recv()

    def close(self) -> None:
        self.end.close()


def signed_pair(sender_key, receiver: SigningConfig | None, *, link_id: int = 0):
    pipe = MemoryPipe()
    send_cfg = None if sender_key is None else SigningConfig(sender_key, link_id=link_id)
    ground = MavEndpoint(Tap(pipe.ground), 255, 190, signing=send_cfg)
    vehicle = MavEndpoint(pipe.vehicle, 1, 1, signing=receiver)
    return ground, vehicle


def test_signed_frames_accepted_by_a_keyed_receiver_with_reproducible_timestamps():
    ground, vehicle = signed_pair(KEY_A, SigningConfig(KEY_A), link_id=7)
    for k in range(3):
        ground.send(sample_setpoint(time_boot_ms=k), T0_US + 1000 * k)
    ground.send(sample_setpoint(time_boot_ms=3), T0_US + 2000)  # same instant as the last: one tick later
    frames = ground.link.sent
    out = vehicle.poll(T0_US + 3000)
    assert [m.time_boot_ms for m in out] == [0, 1, 2, 3]
    assert all(m.get_signed() and m.get_link_id() == 7 for m in out)
    assert vehicle.stats.frames_ok == 4 and vehicle.stats.frames_bad_signature == 0
    stamps = [int.from_bytes(f[-12:-6], "little") for f in frames]
    base = (T0_US - SIGNING_EPOCH_UNIX_US) // 10
    assert stamps == [base, base + 100, base + 200, base + 201]
    # the same run again gives the same bytes: the signature depends on simulated time only
    ground2, _ = signed_pair(KEY_A, None, link_id=7)
    for k, t in enumerate([T0_US, T0_US + 1000, T0_US + 2000, T0_US + 2000]):
        ground2.send(sample_setpoint(time_boot_ms=k), t)
    assert ground2.link.sent == frames


def test_unsigned_wrong_key_and_replayed_frames_are_rejected_and_counted():
    ground, vehicle = signed_pair(None, SigningConfig(KEY_A))
    for k in range(3):
        ground.send(sample_setpoint(time_boot_ms=k), T0_US)
    assert vehicle.poll(T0_US) == []
    assert vehicle.stats.frames_unsigned_rejected == 3 and vehicle.stats.frames_ok == 0

    ground, vehicle = signed_pair(KEY_B, SigningConfig(KEY_A))
    for k in range(2):
        ground.send(sample_setpoint(time_boot_ms=k), T0_US + k)
    assert vehicle.poll(T0_US) == []
    assert vehicle.stats.frames_bad_signature == 2 and vehicle.stats.frames_unsigned_rejected == 0

    ground, vehicle = signed_pair(KEY_A, SigningConfig(KEY_A))
    ground.send(sample_setpoint(), T0_US)
    (frame,) = ground.link.sent
    assert len(vehicle.poll(T0_US)) == 1
    ground.link.send(frame)  # a replay: its timestamp is not newer than the stream's last
    assert vehicle.poll(T0_US) == [] and vehicle.stats.frames_bad_signature == 1


def test_allow_unsigned_accepts_unsigned_but_not_wrongly_signed():
    ground, vehicle = signed_pair(None, SigningConfig(KEY_A, allow_unsigned=True))
    ground.send(sample_setpoint(), T0_US)
    (msg,) = vehicle.poll(T0_US)
    assert not msg.get_signed() and vehicle.stats.frames_unsigned_accepted == 1
    ground, vehicle = signed_pair(KEY_B, SigningConfig(KEY_A, allow_unsigned=True))
    ground.send(sample_setpoint(), T0_US)
    assert vehicle.poll(T0_US) == [] and vehicle.stats.frames_bad_signature == 1


def test_signing_needs_a_time_after_2015():
    ground, _ = signed_pair(KEY_A, None)
    with pytest.raises(ValueError, match="2015"):
        ground.send(heartbeat_ground(), 5_000_000)


def test_signing_config_validation_and_key_file(tmp_path):
    with pytest.raises(ValueError, match="32 bytes, got bytes of 31") as info:
        SigningConfig(KEY_A[:31])
    assert KEY_A[:31].hex() not in str(info.value)
    assert "secret_key" not in repr(SigningConfig(KEY_A))
    with pytest.raises(ValueError, match="link_id"):
        SigningConfig(KEY_A, link_id=256)
    key_file = tmp_path / "key.txt"
    key_file.write_text("sekrit-pass\n")
    cfg = SigningConfig.from_key_file(key_file, link_id=2)
    assert cfg.secret_key == hashlib.sha256(b"sekrit-pass").digest() and cfg.link_id == 2
    assert SigningConfig.from_passphrase("sekrit-pass") == SigningConfig(cfg.secret_key)
    for text, why in (("a\nb\n", "one line"), ("", "non-empty"), ("two words", "spaces")):
        key_file.write_text(text)
        with pytest.raises(ValueError, match=why):
            SigningConfig.from_key_file(key_file)
    key_file.write_bytes("pässword".encode())
    with pytest.raises(ValueError, match="ASCII"):
        SigningConfig.from_key_file(key_file)


# --------------------------------------------------------------------------------------------------
# Tlogs


def fly_and_record(path, *, num_uavs: int = 2, slots: int = 2, signing_key=None):
    """Ground endpoints of num_uavs links share one recorder; UAV after UAV within each slot."""
    counts: Counter = Counter()
    with TlogWriter(path) as rec:
        pipes = [MemoryPipe() for _ in range(num_uavs)]
        # one signing link id per link: the ground endpoints share sysid and compid, so their streams
        # stay apart (and monotonic) only by link id
        cfgs = [
            None if signing_key is None else SigningConfig(signing_key, link_id=i) for i in range(num_uavs)
        ]
        ground = [
            MavEndpoint(p.ground, 255, 190, recorder=rec, signing=c)
            for p, c in zip(pipes, cfgs, strict=True)
        ]
        vehicles = [MavEndpoint(p.vehicle, i + 1, 1, signing=cfgs[i]) for i, p in enumerate(pipes)]
        home = GeoHome()
        for slot in range(slots):
            for i in range(num_uavs):
                t_slot = T0_US + slot * 1_000_000
                for k in range(10):
                    t = t_slot + 100_000 * k
                    ground[i].send(sample_setpoint(slot * 1000 + 100 * k, target=i + 1), t)
                    counts[(255, "SET_POSITION_TARGET_LOCAL_NED")] += 1
                got = vehicles[i].poll(t_slot + 999_000)
                assert len(got) == 10 and all(addressed_to(m, i + 1) for m in got)
                t_end = t_slot + 1_000_000 - 1
                boot_ms = (slot + 1) * 1000
                telemetry = [
                    heartbeat_vehicle(),
                    local_position_ned(boot_ms, [1.0, 2.0, -3.0], [0.1, 0.0, 0.0]),
                    global_position_int(boot_ms, [1.0, 2.0, -3.0], [0.1, 0.0, 0.0], 0.0, home),
                    attitude(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                    battery_status(100.0 * slot, 22.2, 6.0, 0.9),
                    position_target_local_ned(boot_ms, [1.0, 2.0, -3.0], [0.1, 0.0, 0.0], [0, 0, 0]),
                    named_value_float(boot_ms, "reward", 0.5),
                ]
                for msg in telemetry:
                    vehicles[i].send(msg, t_end)
                    counts[(i + 1, msg.get_type())] += 1
                assert len(ground[i].poll(t_end)) == len(telemetry)
    return counts


def test_tlog_read_back_by_mavlogdump_counts_every_type_per_system(tmp_path):
    path = tmp_path / "mission.tlog"
    expected = fly_and_record(path)
    result = subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavlogdump", "--show-source", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    line_re = re.compile(r"^\S+ \S+: (\w+) \{.*\} srcSystem=(\d+) srcComponent=(\d+)$")
    dumped: Counter = Counter()
    for line in result.stdout.splitlines():
        match = line_re.match(line)
        assert match, line
        dumped[(int(match.group(2)), match.group(1))] += 1
    assert dumped == expected
    assert dumped[(1, "HEARTBEAT")] == 2 and dumped[(255, "SET_POSITION_TARGET_LOCAL_NED")] == 40


def test_tlog_records_in_time_order_and_read_tlog_matches(tmp_path):
    path = tmp_path / "m.tlog"
    expected = fly_and_record(path)
    records = read_tlog(path)
    assert sum(expected.values()) == len(records)
    times = [t for t, _ in records]
    assert times == sorted(times)  # UAV after UAV was appended; the file is in time order
    assert times[0] == T0_US
    # each record is 8 bytes of big-endian microseconds, then the frame
    data = path.read_bytes()
    assert struct.unpack(">Q", data[:8])[0] == T0_US and data[8] == 0xFD
    first = records[0][1]
    assert first.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and first.target_system == 1


def test_signed_tlog_verifies_with_its_key_only(tmp_path):
    path = tmp_path / "signed.tlog"
    fly_and_record(path, num_uavs=2, slots=2, signing_key=KEY_A)
    records = read_tlog(path, signing=SigningConfig(KEY_A))
    assert records and all(m.get_signed() for _, m in records)
    with pytest.raises(ValueError, match="record 0 at byte 0: signature check failed"):
        read_tlog(path, signing=SigningConfig(KEY_B))
    assert len(read_tlog(path)) == len(records)  # no key: signatures are not checked


def test_tlog_writer_leaves_no_file_when_the_block_raises(tmp_path):
    path = tmp_path / "crash.tlog"
    with pytest.raises(RuntimeError, match="boom"):
        with TlogWriter(path) as rec:
            rec.append(T0_US, sample_setpoint().pack(mavlink2.MAVLink(None, 255, 190)))
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    rec = TlogWriter(path)
    rec.append(T0_US, b"\xfd")
    assert not path.exists()  # only close puts it in place
    rec.close()
    assert path.read_bytes() == struct.pack(">Q", T0_US) + b"\xfd"
    with pytest.raises(ValueError, match="closed"):
        rec.append(T0_US, b"\xfd")


def test_tlog_writer_flush_until_and_time_checks(tmp_path):
    path = tmp_path / "f.tlog"
    mav = mavlink2.MAVLink(None, 255, 190)
    frames = [sample_setpoint(time_boot_ms=k).pack(mav) for k in range(4)]
    with TlogWriter(path) as rec:
        rec.append(T0_US + 30, frames[3])
        rec.append(T0_US + 10, frames[1])
        rec.flush_until(T0_US + 20)
        assert rec.records_written == 1
        with pytest.raises(ValueError, match="already written"):
            rec.append(T0_US + 5, frames[0])
        rec.append(T0_US + 20, frames[2])
        for bad in (-1, 2**64, 1.5, "1"):
            with pytest.raises(ValueError, match="time_us"):
                rec.append(bad, frames[0])
        rec.append(np.int64(T0_US + 40), frames[0])
    assert [(t, m.time_boot_ms) for t, m in read_tlog(path)] == [
        (T0_US + 10, 1),
        (T0_US + 20, 2),
        (T0_US + 30, 3),
        (T0_US + 40, 0),
    ]


def test_read_tlog_refuses_truncated_non_tlog_and_corrupt_files(tmp_path):
    good = tmp_path / "good.tlog"
    fly_and_record(good, num_uavs=1, slots=1)
    data = good.read_bytes()
    n = len(read_tlog(good))
    cases = {
        "cut_frame.tlog": (data[:-5], "truncated tlog"),
        "cut_stamp.tlog": (data + data[:4], "truncated tlog"),
        "text.tlog": (b"this is not a tlog, it is a text file\n", "not a MAVLink tlog"),
        "tiny.tlog": (b"\x00\x01", "not a MAVLink tlog"),
    }
    first_record_bytes = 8 + len(read_tlog(good)[0][1].get_msgbuf())
    corrupt = bytearray(data)
    corrupt[first_record_bytes + 8 + 12] ^= 0xFF  # a payload byte of the second record's frame
    for name, (content, pattern) in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(ValueError, match=pattern):
            read_tlog(tmp_path / name)
    (tmp_path / "corrupt.tlog").write_bytes(bytes(corrupt))
    with pytest.raises(ValueError, match=f"corrupt tlog record 1 at byte {first_record_bytes}: bad frame"):
        read_tlog(tmp_path / "corrupt.tlog")
    (tmp_path / "empty.tlog").write_bytes(b"")
    assert read_tlog(tmp_path / "empty.tlog") == []
    assert n == 17
