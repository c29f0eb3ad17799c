"""MAVLink 2 messages of the chain: named constants, SET_POSITION_TARGET type masks, builders and decoders.

Builders take SI numbers in the local NED frame (``pos_ned_m``: north, east, down) and return pymavlink message
objects in MAVLink's own units, refusing with a ValueError that names the field any value that does not fit it
(nothing is clamped); decoders are the plain attribute reads that turn received messages back into SI tuples.
Every byte is pymavlink's: the endpoint (``uavflight.mavlink.endpoint``) packs and parses these objects.

Units on the wire, as MAVLink defines them: ms (time_boot_ms), m, m/s, m/s/s and rad, rad/s in the float
messages; degE7 (degrees times 1e7), mm, cm/s and cdeg (centidegrees) in GLOBAL_POSITION_INT; mV, cA
(centiamperes), mAh, hJ (hectojoules) and % in BATTERY_STATUS. Integer fields are rounded to nearest.

Speed: a builder costs about one pymavlink message constructor (or none, with ``into=``, which updates a message
made earlier by the same builder and is safe because ``send`` packs it at once). Vectors are read by unpacking,
so pass Python sequences (rows of ``ndarray.tolist()`` of a whole batch, not rows of an ndarray, whose unpacking
costs more than the checks).
"""

from __future__ import annotations

import math
import struct
from typing import Any

# ArduPilot's dialect: a superset of common.xml that also names the ArduCopter flight modes.
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavflight.frames import GeoHome, ned_to_geodetic

# --------------------------------------------------------------------------------------------------
# Constants

#: The ground station's system id (MAVProxy and Mission Planner use 255 by convention).
GROUND_SYSID = 255
GROUND_COMPID = mavlink2.MAV_COMP_ID_MISSIONPLANNER
VEHICLE_COMPID = mavlink2.MAV_COMP_ID_AUTOPILOT1
MAV_FRAME_LOCAL_NED = mavlink2.MAV_FRAME_LOCAL_NED
#: ArduCopter's GUIDED flight mode number (HEARTBEAT.custom_mode).
COPTER_MODE_GUIDED = mavlink2.COPTER_MODE_GUIDED

#: The type-mask bits that tell a receiver to ignore the position, velocity, acceleration, yaw fields.
IGNORE_POS = (
    mavlink2.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_Z_IGNORE
)
IGNORE_VEL = (
    mavlink2.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_VZ_IGNORE
)
IGNORE_ACC = (
    mavlink2.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AZ_IGNORE
)
IGNORE_YAW = mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
#: Position, velocity and acceleration used; yaw and yaw rate ignored.
TYPE_MASK_POS_VEL_ACC = IGNORE_YAW
TYPE_MASK_POS_VEL = IGNORE_ACC | IGNORE_YAW
TYPE_MASK_POS_ONLY = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW
TYPE_MASK_VEL_ONLY = IGNORE_POS | IGNORE_ACC | IGNORE_YAW
_TYPE_MASK_ALL_BITS = (
    IGNORE_POS | IGNORE_VEL | IGNORE_ACC | IGNORE_YAW | mavlink2.POSITION_TARGET_TYPEMASK_FORCE_SET
)

#: 2015-01-01T00:00:00Z in Unix microseconds: the zero of MAVLink 2 signing timestamps.

_F32_MAX = 3.4028234663852886e38
_U8_MAX = 0xFF
_U16_MAX = 0xFFFF
_U32_MAX = 0xFFFFFFFF
_I16_MIN, _I16_MAX = -(2**15), 2**15 - 1
_I32_MIN, _I32_MAX = -(2**31), 2**31 - 1
_CDEG_PER_TURN = 36000
_BATTERY_CELL_SLOTS = 10

_SetpointMsg = mavlink2.MAVLink_set_position_target_local_ned_message
_PositionTargetMsg = mavlink2.MAVLink_position_target_local_ned_message
_LocalPositionMsg = mavlink2.MAVLink_local_position_ned_message
_GlobalPositionMsg = mavlink2.MAVLink_global_position_int_message
_AttitudeMsg = mavlink2.MAVLink_attitude_message
_BatteryMsg = mavlink2.MAVLink_battery_status_message
_HeartbeatMsg = mavlink2.MAVLink_heartbeat_message
_NamedValueFloatMsg = mavlink2.MAVLink_named_value_float_message
#: What struct and pymavlink raise when a field does not fit its MAVLink type.
PACK_ERRORS = (struct.error, OverflowError, TypeError, AttributeError)


# --------------------------------------------------------------------------------------------------
# Builders


def _pos_vel_acc(name: str, pos_ned_m: Any, vel_ned_mps: Any, acc_ned_mps2: Any) -> tuple[float, ...]:
    """The nine numbers of a position + velocity + acceleration target, each fitting float32."""
    try:
        x, y, z = pos_ned_m
        vx, vy, vz = vel_ned_mps
        ax, ay, az = acc_ned_mps2
    except (TypeError, ValueError):
        raise _vectors_error(
            name, pos_ned_m=pos_ned_m, vel_ned_mps=vel_ned_mps, acc_ned_mps2=acc_ned_mps2
        ) from None
    f = _F32_MAX
    if not (
        -f <= x <= f
        and -f <= y <= f
        and -f <= z <= f
        and -f <= vx <= f
        and -f <= vy <= f
        and -f <= vz <= f
        and -f <= ax <= f
        and -f <= ay <= f
        and -f <= az <= f
    ):
        _f32_error(name, _POS_VEL_ACC_FIELDS, (x, y, z, vx, vy, vz, ax, ay, az))
    return x, y, z, vx, vy, vz, ax, ay, az


def setpoint_local_ned(
    target_sysid: int,
    time_boot_ms: int,
    pos_ned_m: Any,
    vel_ned_mps: Any,
    acc_ned_mps2: Any,
    *,
    type_mask: int = TYPE_MASK_POS_VEL_ACC,
    target_compid: int = VEHICLE_COMPID,
    into: Any = None,
) -> Any:
    """SET_POSITION_TARGET_LOCAL_NED for ``target_sysid`` in MAV_FRAME_LOCAL_NED.

    pos_ned_m (m), vel_ned_mps (m/s), acc_ned_mps2 (m/s/s): 3 numbers each, north, east, down; sent as
    float32 x, y, z, vx, vy, vz, afx, afy, afz. time_boot_ms: uint32 ms. yaw and yaw_rate are 0 and,
    with the default type mask, ignored. into: a message this function returned before, updated in
    place and returned instead of a new one.
    """
    name = "SET_POSITION_TARGET_LOCAL_NED"
    x, y, z, vx, vy, vz, ax, ay, az = _pos_vel_acc(name, pos_ned_m, vel_ned_mps, acc_ned_mps2)
    if not (type(time_boot_ms) is int and 0 <= time_boot_ms <= _U32_MAX):
        time_boot_ms = _uint(name, "time_boot_ms", time_boot_ms, _U32_MAX)
    if not (
        type(target_sysid) is int
        and 0 <= target_sysid <= _U8_MAX
        and type(target_compid) is int
        and 0 <= target_compid <= _U8_MAX
        and type(type_mask) is int
        and type_mask & ~_TYPE_MASK_ALL_BITS == 0
    ):
        _check_setpoint_ids(name, target_sysid, target_compid, type_mask)
    if into is None:
        return _SetpointMsg(
            time_boot_ms, target_sysid, target_compid, MAV_FRAME_LOCAL_NED, type_mask,
            x, y, z, vx, vy, vz, ax, ay, az, 0.0, 0.0,
        )  # fmt: skip
    if type(into) is not _SetpointMsg:
        raise _into_error(name, into)
    into.time_boot_ms = time_boot_ms
    into.target_system = target_sysid
    into.target_component = target_compid
    into.coordinate_frame = MAV_FRAME_LOCAL_NED
    into.type_mask = type_mask
    into.x, into.y, into.z = x, y, z
    into.vx, into.vy, into.vz = vx, vy, vz
    into.afx, into.afy, into.afz = ax, ay, az
    into.yaw = into.yaw_rate = 0.0
    return into


def position_target_local_ned(
    time_boot_ms: int,
    pos_ned_m: Any,
    vel_ned_mps: Any,
    acc_ned_mps2: Any,
    *,
    type_mask: int = TYPE_MASK_POS_VEL_ACC,
    into: Any = None,
) -> Any:
    """POSITION_TARGET_LOCAL_NED: the vehicle's echo of the setpoint it is flying (fields and units as
    in setpoint_local_ned)."""
    name = "POSITION_TARGET_LOCAL_NED"
    x, y, z, vx, vy, vz, ax, ay, az = _pos_vel_acc(name, pos_ned_m, vel_ned_mps, acc_ned_mps2)
    if not (type(time_boot_ms) is int and 0 <= time_boot_ms <= _U32_MAX):
        time_boot_ms = _uint(name, "time_boot_ms", time_boot_ms, _U32_MAX)
    if not (type(type_mask) is int and type_mask & ~_TYPE_MASK_ALL_BITS == 0):
        _check_setpoint_ids(name, 0, 0, type_mask)
    if into is None:
        return _PositionTargetMsg(
            time_boot_ms, MAV_FRAME_LOCAL_NED, type_mask, x, y, z, vx, vy, vz, ax, ay, az, 0.0, 0.0
        )
    if type(into) is not _PositionTargetMsg:
        raise _into_error(name, into)
    into.time_boot_ms = time_boot_ms
    into.coordinate_frame = MAV_FRAME_LOCAL_NED
    into.type_mask = type_mask
    into.x, into.y, into.z = x, y, z
    into.vx, into.vy, into.vz = vx, vy, vz
    into.afx, into.afy, into.afz = ax, ay, az
    into.yaw = into.yaw_rate = 0.0
    return into


def local_position_ned(time_boot_ms: int, pos_ned_m: Any, vel_ned_mps: Any, *, into: Any = None) -> Any:
    """LOCAL_POSITION_NED: position (m) and velocity (m/s), north, east, down, as float32."""
    name = "LOCAL_POSITION_NED"
    try:
        x, y, z = pos_ned_m
        vx, vy, vz = vel_ned_mps
    except (TypeError, ValueError):
        raise _vectors_error(name, pos_ned_m=pos_ned_m, vel_ned_mps=vel_ned_mps) from None
    if not (type(time_boot_ms) is int and 0 <= time_boot_ms <= _U32_MAX):
        time_boot_ms = _uint(name, "time_boot_ms", time_boot_ms, _U32_MAX)
    f = _F32_MAX
    if not (
        -f <= x <= f and -f <= y <= f and -f <= z <= f and -f <= vx <= f and -f <= vy <= f and -f <= vz <= f
    ):
        _f32_error(name, _POS_VEL_ACC_FIELDS[:6], (x, y, z, vx, vy, vz))
    if into is None:
        return _LocalPositionMsg(time_boot_ms, x, y, z, vx, vy, vz)
    if type(into) is not _LocalPositionMsg:
        raise _into_error(name, into)
    into.time_boot_ms = time_boot_ms
    into.x, into.y, into.z = x, y, z
    into.vx, into.vy, into.vz = vx, vy, vz
    return into


def attitude(
    time_boot_ms: int,
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    p: float,
    q: float,
    r: float,
    *,
    into: Any = None,
) -> Any:
    """ATTITUDE: roll, pitch, yaw (rad, the NED body angles) and body rates p, q, r (rad/s), as float32."""
    name = "ATTITUDE"
    if not (type(time_boot_ms) is int and 0 <= time_boot_ms <= _U32_MAX):
        time_boot_ms = _uint(name, "time_boot_ms", time_boot_ms, _U32_MAX)
    f = _F32_MAX
    if not (
        -f <= roll_rad <= f
        and -f <= pitch_rad <= f
        and -f <= yaw_rad <= f
        and -f <= p <= f
        and -f <= q <= f
        and -f <= r <= f
    ):
        _f32_error(name, _ATTITUDE_FIELDS, (roll_rad, pitch_rad, yaw_rad, p, q, r))
    if into is None:
        return _AttitudeMsg(time_boot_ms, roll_rad, pitch_rad, yaw_rad, p, q, r)
    if type(into) is not _AttitudeMsg:
        raise _into_error(name, into)
    into.time_boot_ms = time_boot_ms
    into.roll, into.pitch, into.yaw = roll_rad, pitch_rad, yaw_rad
    into.rollspeed, into.pitchspeed, into.yawspeed = p, q, r
    return into


def global_position_int(
    time_boot_ms: int, pos_ned_m: Any, vel_ned_mps: Any, yaw_rad: float, home: GeoHome, *, into: Any = None
) -> Any:
    """GLOBAL_POSITION_INT of a local NED position, placed on the globe by ``frames.ned_to_geodetic``.

    Costs one small numpy call per frame; a caller with a batch converts it with ned_to_geodetic at
    once and calls global_position_int_geodetic instead. relative_alt is the height above home (-down).
    """
    try:
        north, east, down = pos_ned_m
    except (TypeError, ValueError):
        raise _vectors_error("GLOBAL_POSITION_INT", pos_ned_m=pos_ned_m) from None
    if not (
        -_F32_MAX <= north <= _F32_MAX and -_F32_MAX <= east <= _F32_MAX and -_F32_MAX <= down <= _F32_MAX
    ):
        _f32_error(
            "GLOBAL_POSITION_INT", ("pos_ned_m[0]", "pos_ned_m[1]", "pos_ned_m[2]"), (north, east, down)
        )
    lat_deg, lon_deg, alt_msl_m = ned_to_geodetic((north, east, down), home)
    return global_position_int_geodetic(
        time_boot_ms, float(lat_deg), float(lon_deg), float(alt_msl_m), -down, vel_ned_mps, yaw_rad, into=into
    )


def global_position_int_geodetic(
    time_boot_ms: int,
    lat_deg: float,
    lon_deg: float,
    alt_msl_m: float,
    relative_alt_m: float,
    vel_ned_mps: Any,
    yaw_rad: float,
    *,
    into: Any = None,
) -> Any:
    """GLOBAL_POSITION_INT from geodetic numbers.

    lat, lon: degE7 (int32); alt (above mean sea level), relative_alt (above home): mm (int32);
    vx, vy, vz: north, east, down velocity in cm/s (int16, so |v| < 327.68 m/s per axis);
    hdg: yaw as a heading in cdeg, 0..35999 (yaw 0 = north, positive towards east).
    """
    name = "GLOBAL_POSITION_INT"
    try:
        vn, ve, vd = vel_ned_mps
    except (TypeError, ValueError):
        raise _vectors_error(name, vel_ned_mps=vel_ned_mps) from None
    if not (type(time_boot_ms) is int and 0 <= time_boot_ms <= _U32_MAX):
        time_boot_ms = _uint(name, "time_boot_ms", time_boot_ms, _U32_MAX)
    if not -90.0 <= lat_deg <= 90.0:
        raise _field_error(name, "lat", lat_deg, "latitude must lie in [-90, 90] degrees")
    if not -180.0 <= lon_deg <= 180.0:
        raise _field_error(name, "lon", lon_deg, "longitude must lie in [-180, 180] degrees")
    if not -_F32_MAX <= yaw_rad <= _F32_MAX:
        raise _field_error(name, "hdg", yaw_rad, "yaw_rad must be a finite number")
    lat = round(lat_deg * 1e7)
    lon = round(lon_deg * 1e7)
    alt = _scaled_int(name, "alt", alt_msl_m, 1e3, _I32_MIN, _I32_MAX, "mm")
    relative_alt = _scaled_int(name, "relative_alt", relative_alt_m, 1e3, _I32_MIN, _I32_MAX, "mm")
    vx = _scaled_int(name, "vx", vn, 100.0, _I16_MIN, _I16_MAX, "cm/s")
    vy = _scaled_int(name, "vy", ve, 100.0, _I16_MIN, _I16_MAX, "cm/s")
    vz = _scaled_int(name, "vz", vd, 100.0, _I16_MIN, _I16_MAX, "cm/s")
    # a heading is an angle: reduce it to one turn after rounding, so that 359.999 deg reads 0
    hdg = round(math.degrees(yaw_rad) * 100.0) % _CDEG_PER_TURN
    if into is None:
        return _GlobalPositionMsg(time_boot_ms, lat, lon, alt, relative_alt, vx, vy, vz, hdg)
    if type(into) is not _GlobalPositionMsg:
        raise _into_error(name, into)
    into.time_boot_ms = time_boot_ms
    into.lat, into.lon, into.alt, into.relative_alt = lat, lon, alt, relative_alt
    into.vx, into.vy, into.vz, into.hdg = vx, vy, vz, hdg
    return into


def battery_status(
    energy_consumed_j: float,
    voltage_v: float,
    current_a: float | None,
    remaining_frac: float | None,
    *,
    charge_consumed_c: float | None = None,
    time_remaining_s: float | None = None,
    battery_id: int = 0,
) -> Any:
    """BATTERY_STATUS of one LiPo battery that feeds everything (MAV_BATTERY_FUNCTION_ALL).

    energy_consumed_j (J, >= 0) -> energy_consumed in hJ; voltage_v (V) -> voltages[0] in mV, split over
    further cells of 65534 mV as MAVLink specifies above 65.534 V, the other cells UINT16_MAX;
    current_a (A, >= 0, None = not measured) -> current_battery in cA (-1 when None);
    remaining_frac (0..1, None = not estimated) -> battery_remaining in % (-1 when None);
    charge_consumed_c (C, None = unknown) -> current_consumed in mAh (-1 when None);
    time_remaining_s (s, None = unknown) -> time_remaining in s (0 when None, MAVLink's "not provided").
    Temperature is sent as unknown (INT16_MAX) and charge_state as UNDEFINED: the simulation models
    neither.
    """
    name = "BATTERY_STATUS"
    if not 0.0 <= energy_consumed_j <= _F32_MAX:
        raise _field_error(
            name, "energy_consumed", energy_consumed_j, "energy_consumed_j must be finite and >= 0"
        )
    energy_hj = _scaled_int(name, "energy_consumed", energy_consumed_j, 1e-2, 0, _I32_MAX, "hJ")
    voltages = _cell_voltages_mv(name, voltage_v)
    if current_a is None:
        current_ca = -1
    else:
        if not current_a >= 0.0:
            raise _field_error(
                name, "current_battery", current_a, "current_a must be >= 0 (or None: not measured)"
            )
        current_ca = _scaled_int(name, "current_battery", current_a, 100.0, 0, _I16_MAX, "cA")
    if remaining_frac is None:
        remaining_pct = -1
    else:
        if not 0.0 <= remaining_frac <= 1.0:
            raise _field_error(name, "battery_remaining", remaining_frac, "remaining_frac must lie in [0, 1]")
        remaining_pct = round(remaining_frac * 100.0)
    if charge_consumed_c is None:
        consumed_mah = -1
    else:
        if not charge_consumed_c >= 0.0:
            raise _field_error(name, "current_consumed", charge_consumed_c, "charge_consumed_c must be >= 0")
        # 1 mAh = 3.6 C
        consumed_mah = _scaled_int(name, "current_consumed", charge_consumed_c, 1.0 / 3.6, 0, _I32_MAX, "mAh")
    if time_remaining_s is None:
        remaining_s = 0
    else:
        if not time_remaining_s >= 0.0:
            raise _field_error(name, "time_remaining", time_remaining_s, "time_remaining_s must be >= 0")
        remaining_s = _scaled_int(name, "time_remaining", time_remaining_s, 1.0, 0, _I32_MAX, "s")
    if isinstance(battery_id, bool) or not isinstance(battery_id, int) or not 0 <= battery_id <= _U8_MAX:
        raise _field_error(name, "id", battery_id, "battery_id must be an integer in [0, 255]")
    return _BatteryMsg(
        battery_id,
        mavlink2.MAV_BATTERY_FUNCTION_ALL,
        # the F450-class quadrotors of the flight layer fly 3S-4S lithium-polymer packs (DJI F450 manual)
        mavlink2.MAV_BATTERY_TYPE_LIPO,
        _I16_MAX,  # temperature unknown
        voltages,
        current_ca,
        consumed_mah,
        energy_hj,
        remaining_pct,
        remaining_s,
        mavlink2.MAV_BATTERY_CHARGE_STATE_UNDEFINED,
        (0, 0, 0, 0),  # cells 11..14: 0 = not supported
        mavlink2.MAV_BATTERY_MODE_UNKNOWN,
        0,
    )


def heartbeat_vehicle() -> Any:
    """HEARTBEAT of an armed ArduCopter quadrotor flying GUIDED, in MAV_STATE_ACTIVE."""
    return _HeartbeatMsg(
        mavlink2.MAV_TYPE_QUADROTOR,
        mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
        | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
        COPTER_MODE_GUIDED,
        mavlink2.MAV_STATE_ACTIVE,
        3,  # mavlink_version: the MAVLink spec's value for protocol versions 1 and 2
    )


def heartbeat_ground() -> Any:
    """HEARTBEAT of a ground control station (MAV_TYPE_GCS, no autopilot), as MAVProxy and QGC send it."""
    return _HeartbeatMsg(
        mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE, 3
    )


def named_value_float(time_boot_ms: int, name: str, value: float) -> Any:
    """NAMED_VALUE_FLOAT: a named float32 for missions (name: 1 to 10 ASCII characters)."""
    msg_name = "NAMED_VALUE_FLOAT"
    if not (type(time_boot_ms) is int and 0 <= time_boot_ms <= _U32_MAX):
        time_boot_ms = _uint(msg_name, "time_boot_ms", time_boot_ms, _U32_MAX)
    if not isinstance(name, str) or not name or len(name) > 10 or not name.isascii() or "\x00" in name:
        raise _field_error(msg_name, "name", name, "must be 1 to 10 ASCII characters without NUL")
    if not -_F32_MAX <= value <= _F32_MAX:
        raise _field_error(msg_name, "value", value, "must be a finite number within float32 range")
    return _NamedValueFloatMsg(time_boot_ms, name.encode("ascii"), value)


# --------------------------------------------------------------------------------------------------
# Decoders: plain attribute reads, SI out; the float fields carry float32 precision.


def setpoint_from_msg(
    msg: Any,
) -> tuple[int, tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    """(time_boot_ms, pos_ned_m, vel_ned_mps, acc_ned_mps2) of a SET_POSITION_TARGET_LOCAL_NED.

    Reads the fields as they are: the receiver checks target_system (addressed_to), coordinate_frame
    (MAV_FRAME_LOCAL_NED) and type_mask itself.
    """
    return msg.time_boot_ms, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz)


def position_target_from_msg(
    msg: Any,
) -> tuple[int, tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    """(time_boot_ms, pos_ned_m, vel_ned_mps, acc_ned_mps2) of a POSITION_TARGET_LOCAL_NED."""
    return msg.time_boot_ms, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz)


def local_position_from_msg(msg: Any) -> tuple[int, tuple[float, float, float], tuple[float, float, float]]:
    """(time_boot_ms, pos_ned_m, vel_ned_mps) of a LOCAL_POSITION_NED."""
    return msg.time_boot_ms, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)


def global_position_from_msg(
    msg: Any,
) -> tuple[int, float, float, float, float, tuple[float, float, float], float]:
    """(time_boot_ms, lat_deg, lon_deg, alt_msl_m, relative_alt_m, vel_ned_mps, yaw_rad) of a
    GLOBAL_POSITION_INT; yaw_rad in [0, 2 pi), nan when hdg is UINT16_MAX (unknown).
    frames.geodetic_to_ned turns a batch of these back into local positions."""
    hdg = msg.hdg
    yaw_rad = math.nan if hdg == _U16_MAX else math.radians(hdg / 100)
    # division, not multiplication by 0.01: the nearest double to the sent value (1.24 reads 1.24)
    return (
        msg.time_boot_ms,
        msg.lat / 1e7,
        msg.lon / 1e7,
        msg.alt / 1e3,
        msg.relative_alt / 1e3,
        (msg.vx / 100, msg.vy / 100, msg.vz / 100),
        yaw_rad,
    )


def attitude_from_msg(msg: Any) -> tuple[int, tuple[float, float, float], tuple[float, float, float]]:
    """(time_boot_ms, (roll, pitch, yaw) rad, (p, q, r) rad/s) of an ATTITUDE."""
    return msg.time_boot_ms, (msg.roll, msg.pitch, msg.yaw), (msg.rollspeed, msg.pitchspeed, msg.yawspeed)


def battery_from_msg(msg: Any) -> tuple[float | None, float | None, float | None, float | None]:
    """(energy_consumed_j, voltage_v, current_a, remaining_frac) of a BATTERY_STATUS; None where the
    message says unknown (-1, or UINT16_MAX in cell 0)."""
    energy_j = None if msg.energy_consumed == -1 else msg.energy_consumed * 100.0  # hJ, exact
    total_mv = 0
    for cell_mv in msg.voltages:
        if cell_mv == _U16_MAX:
            break
        total_mv += cell_mv
        if cell_mv != _U16_MAX - 1:
            break
    voltage_v = None if msg.voltages[0] == _U16_MAX else total_mv / 1000
    current_a = None if msg.current_battery == -1 else msg.current_battery / 100
    remaining = None if msg.battery_remaining == -1 else msg.battery_remaining / 100
    return energy_j, voltage_v, current_a, remaining


def heartbeat_from_msg(msg: Any) -> tuple[int, int, int, int, int]:
    """(type, autopilot, base_mode, custom_mode, system_status) of a HEARTBEAT."""
    return msg.type, msg.autopilot, msg.base_mode, msg.custom_mode, msg.system_status


def named_value_from_msg(msg: Any) -> tuple[int, str, float]:
    """(time_boot_ms, name, value) of a NAMED_VALUE_FLOAT."""
    return msg.time_boot_ms, msg.name, msg.value


# --------------------------------------------------------------------------------------------------
# Checks (slow paths: only reached when a value is wrong or unusual)

_POS_VEL_ACC_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz")
_ATTITUDE_FIELDS = ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed")
_INT_RANGES = {
    "uint8_t": (0, _U8_MAX),
    "int8_t": (-128, 127),
    "uint16_t": (0, _U16_MAX),
    "int16_t": (_I16_MIN, _I16_MAX),
    "uint32_t": (0, _U32_MAX),
    "int32_t": (_I32_MIN, _I32_MAX),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}


def _field_error(msg_name: str, field_name: str, value: Any, why: str) -> ValueError:
    return ValueError(f"{msg_name}.{field_name} = {value!r}: {why}")


def _vectors_error(msg_name: str, **vectors: Any) -> ValueError:
    for arg, value in vectors.items():
        try:
            if len(value) == 3:
                continue
        except TypeError:
            pass
        return ValueError(f"{msg_name}: {arg} = {value!r}: must be a sequence of 3 numbers")
    return ValueError(f"{msg_name}: {', '.join(vectors)} must each be a sequence of 3 numbers")


def _into_error(msg_name: str, into: Any) -> ValueError:
    return ValueError(f"{msg_name}: into = {type(into).__name__}: must be a message this builder returned")


def _uint(msg_name: str, field_name: str, value: Any, high: int) -> int:
    if isinstance(value, bool) or not hasattr(value, "__index__"):
        raise _field_error(msg_name, field_name, value, "must be an integer")
    value = int(value)
    if not 0 <= value <= high:
        raise _field_error(msg_name, field_name, value, f"must lie in [0, {high}]")
    return value


def _check_setpoint_ids(msg_name: str, target_sysid: Any, target_compid: Any, type_mask: Any) -> None:
    for field_name, value in (("target_system", target_sysid), ("target_component", target_compid)):
        if type(value) is not int or not 0 <= value <= _U8_MAX:
            raise _field_error(msg_name, field_name, value, "must be an integer in [0, 255]")
    if type(type_mask) is not int or type_mask & ~_TYPE_MASK_ALL_BITS:
        raise _field_error(
            msg_name,
            "type_mask",
            type_mask,
            f"must be an int of POSITION_TARGET_TYPEMASK bits ({_TYPE_MASK_ALL_BITS:#x})",
        )


def _f32_error(msg_name: str, names: tuple[str, ...], values: tuple) -> None:
    for field_name, value in zip(names, values, strict=True):
        ok = False
        try:
            ok = -_F32_MAX <= value <= _F32_MAX
        except TypeError:
            pass
        if not ok:
            raise _field_error(msg_name, field_name, value, "must be a finite number within float32 range")
    raise AssertionError("unreachable: every float field fits")


def _scaled_int(
    msg_name: str, field_name: str, value: float, scale: float, low: int, high: int, unit: str
) -> int:
    """round(value * scale) as an int in [low, high]; a ValueError naming the field otherwise."""
    try:
        scaled = value * scale
        out = round(scaled)
    except (TypeError, ValueError, OverflowError):
        raise _field_error(msg_name, field_name, value, "must be a finite number") from None
    if not low <= out <= high:
        raise _field_error(msg_name, field_name, value, f"{scaled:g} {unit} does not fit [{low}, {high}]")
    return out


def _cell_voltages_mv(msg_name: str, voltage_v: float) -> list[int]:
    total_mv = _scaled_int(
        msg_name, "voltages", voltage_v, 1e3, 0, _BATTERY_CELL_SLOTS * (_U16_MAX - 1), "mV"
    )
    cells = [_U16_MAX] * _BATTERY_CELL_SLOTS
    k = 0
    # MAVLink: above UINT16_MAX - 1, cell 0 holds UINT16_MAX - 1 and the next cells the rest
    while total_mv > _U16_MAX - 1:
        cells[k] = _U16_MAX - 1
        total_mv -= _U16_MAX - 1
        k += 1
    cells[k] = total_mv
    return cells


def pack_error(msg: Any, exc: Exception) -> ValueError:
    """Name the field that pymavlink could not pack (a message built outside these builders)."""
    msg_name = msg.get_type() if hasattr(msg, "get_type") else type(msg).__name__
    for field_name, field_type in zip(
        getattr(msg, "fieldnames", ()), getattr(msg, "fieldtypes", ()), strict=False
    ):
        value = getattr(msg, field_name, None)
        items = value if isinstance(value, list | tuple) else (value,)
        for item in items:
            if field_type in ("float", "double"):
                bad = isinstance(item, bool) or not isinstance(item, int | float) or abs(item) > _F32_MAX
            elif field_type == "char":
                bad = not isinstance(item, bytes | str)
            else:
                low, high = _INT_RANGES[field_type]
                bad = isinstance(item, bool) or not hasattr(item, "__index__") or not low <= int(item) <= high
            if bad:
                return _field_error(msg_name, field_name, value, f"does not fit MAVLink {field_type} ({exc})")
    return ValueError(f"{msg_name}: pymavlink could not pack it: {exc}")
