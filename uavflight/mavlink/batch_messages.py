"""The builders of ``uavflight.mavlink.messages`` for many vehicles at once: SI arrays in, value columns out.

Each function fills the value columns (``fastcodec.encode_columns``; one per scalar of the message's wire layout)
with what the builder of the same name puts in its pymavlink message, one row per vehicle: the same units, the
same rounding to nearest (numpy's rint is Python's round of a float: half to even), the same constants. The codec
refuses, naming the field, a value that does not fit its type (a float that is not finite or beyond float32, an
integer out of its range), which is what the builders refuse for those fields; a row that breaks a builder's own
rule beyond that (a latitude beyond 90 degrees, a negative current) is handed to the builder, which raises its
ValueError. Nothing is clamped.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavflight.mavlink import messages
from uavflight.mavlink.fastcodec import MessageLayout, layout
from uavflight.mavlink.messages import MAV_FRAME_LOCAL_NED, TYPE_MASK_POS_VEL_ACC, VEHICLE_COMPID, mavlink2

SETPOINT = layout("SET_POSITION_TARGET_LOCAL_NED")
POSITION_TARGET = layout("POSITION_TARGET_LOCAL_NED")
LOCAL_POSITION = layout("LOCAL_POSITION_NED")
GLOBAL_POSITION = layout("GLOBAL_POSITION_INT")
ATTITUDE = layout("ATTITUDE")
BATTERY = layout("BATTERY_STATUS")
HEARTBEAT = layout("HEARTBEAT")
NAMED_VALUE_FLOAT = layout("NAMED_VALUE_FLOAT")

_U32_MAX = 0xFFFFFFFF
_U16_MAX = 0xFFFF
_I16_MAX = 2**15 - 1
_CDEG_PER_TURN = 36000
_CELLS = 10
_RAD_TO_DEG = 180.0 / math.pi  # math.degrees' factor


def columns_of(msgs: list[Any]) -> NDArray[np.float64]:
    """The value columns of pymavlink messages of one type (e.g. a constant HEARTBEAT), one row each."""
    lay = layout(msgs[0].get_type())
    out = np.empty((len(msgs), lay.num_columns))
    for k, msg in enumerate(msgs):
        if msg.get_type() != lay.name:
            raise ValueError(f"columns_of: {msg.get_type()} among {lay.name} messages")
        row: list[float] = []
        for name in lay.dtype.names:
            value = getattr(msg, f"_{name}_raw", None)  # a char array packs from its raw bytes
            value = getattr(msg, name) if not isinstance(value, bytes) else value
            if isinstance(value, bytes):
                width = lay.dtype.fields[name][0].itemsize
                row += list(value.ljust(width, b"\x00")[:width])
            elif isinstance(value, list | tuple):
                row += list(value)
            else:
                row.append(value)
        out[k] = row
    return out


def _template(lay: MessageLayout, **constants: float) -> NDArray[np.float64]:
    """One row of columns: zeros, and these fields' constants."""
    row = np.zeros(lay.num_columns)
    for name, value in constants.items():
        row[lay.columns(name)] = value
    return row


def _rows(template: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    out = np.empty((n, template.size))
    out[:] = template
    return out


def _time_ms(name: str, time_boot_ms: int) -> int:
    """The time as the builders take it: an int in [0, UINT32_MAX] (an integer type converted), else their error."""
    if not (type(time_boot_ms) is int and 0 <= time_boot_ms <= _U32_MAX):
        time_boot_ms = messages._uint(name, "time_boot_ms", time_boot_ms, _U32_MAX)
    return time_boot_ms


_SP_TEMPLATE = _template(
    SETPOINT,
    target_component=VEHICLE_COMPID,
    coordinate_frame=MAV_FRAME_LOCAL_NED,
    type_mask=TYPE_MASK_POS_VEL_ACC,
)
_SP_TIME = SETPOINT.column("time_boot_ms")
_SP_TARGET = SETPOINT.column("target_system")
_SP_POS = SETPOINT.columns("x", "y", "z")
_SP_VEL = SETPOINT.columns("vx", "vy", "vz")
_SP_ACC = SETPOINT.columns("afx", "afy", "afz")


def setpoints(
    target_sysid: NDArray, time_boot_ms: int, pos_ned_m: NDArray, vel_ned_mps: NDArray, acc_ned_mps2: NDArray
) -> NDArray[np.float64]:
    """SET_POSITION_TARGET_LOCAL_NED to each target: ``messages.setpoint_local_ned`` per row of (N, 3) arrays
    (MAV_FRAME_LOCAL_NED, position + velocity + acceleration used, the autopilot component, yaw 0)."""
    out = _rows(_SP_TEMPLATE, len(pos_ned_m))
    out[:, _SP_TIME] = _time_ms(SETPOINT.name, time_boot_ms)
    out[:, _SP_TARGET] = target_sysid
    out[:, _SP_POS] = pos_ned_m
    out[:, _SP_VEL] = vel_ned_mps
    out[:, _SP_ACC] = acc_ned_mps2
    return out


_PT_TEMPLATE = _template(POSITION_TARGET, coordinate_frame=MAV_FRAME_LOCAL_NED, type_mask=TYPE_MASK_POS_VEL_ACC)
_PT_TIME = POSITION_TARGET.column("time_boot_ms")
_PT_POS = POSITION_TARGET.columns("x", "y", "z")
_PT_VEL = POSITION_TARGET.columns("vx", "vy", "vz")
_PT_ACC = POSITION_TARGET.columns("afx", "afy", "afz")


def position_targets(
    time_boot_ms: int, pos_ned_m: NDArray, vel_ned_mps: NDArray, acc_ned_mps2: NDArray
) -> NDArray[np.float64]:
    """POSITION_TARGET_LOCAL_NED: ``messages.position_target_local_ned`` per row."""
    out = _rows(_PT_TEMPLATE, len(pos_ned_m))
    out[:, _PT_TIME] = _time_ms(POSITION_TARGET.name, time_boot_ms)
    out[:, _PT_POS] = pos_ned_m
    out[:, _PT_VEL] = vel_ned_mps
    out[:, _PT_ACC] = acc_ned_mps2
    return out


_LP_TIME = LOCAL_POSITION.column("time_boot_ms")
_LP_POS = LOCAL_POSITION.columns("x", "y", "z")
_LP_VEL = LOCAL_POSITION.columns("vx", "vy", "vz")


def local_positions(time_boot_ms: int, pos_ned_m: NDArray, vel_ned_mps: NDArray) -> NDArray[np.float64]:
    """LOCAL_POSITION_NED: ``messages.local_position_ned`` per row."""
    out = np.empty((len(pos_ned_m), LOCAL_POSITION.num_columns))
    out[:, _LP_TIME] = _time_ms(LOCAL_POSITION.name, time_boot_ms)
    out[:, _LP_POS] = pos_ned_m
    out[:, _LP_VEL] = vel_ned_mps
    return out


_ATT_TIME = ATTITUDE.column("time_boot_ms")
_ATT_ANGLES = ATTITUDE.columns("roll", "pitch", "yaw")
_ATT_RATES = ATTITUDE.columns("rollspeed", "pitchspeed", "yawspeed")


def attitudes(time_boot_ms: int, attitude_rad: NDArray, body_rates_radps: NDArray) -> NDArray[np.float64]:
    """ATTITUDE: ``messages.attitude`` per row of (roll, pitch, yaw) and (p, q, r)."""
    out = np.empty((len(attitude_rad), ATTITUDE.num_columns))
    out[:, _ATT_TIME] = _time_ms(ATTITUDE.name, time_boot_ms)
    out[:, _ATT_ANGLES] = attitude_rad
    out[:, _ATT_RATES] = body_rates_radps
    return out


_GP_TIME = GLOBAL_POSITION.column("time_boot_ms")
_GP_LAT = GLOBAL_POSITION.column("lat")
_GP_LON = GLOBAL_POSITION.column("lon")
_GP_ALT = GLOBAL_POSITION.column("alt")
_GP_REL = GLOBAL_POSITION.column("relative_alt")
_GP_VEL = GLOBAL_POSITION.columns("vx", "vy", "vz")
_GP_HDG = GLOBAL_POSITION.column("hdg")


def global_positions(
    time_boot_ms: int,
    lat_deg: NDArray,
    lon_deg: NDArray,
    alt_msl_m: NDArray,
    relative_alt_m: NDArray,
    vel_ned_mps: NDArray,
    yaw_rad: NDArray,
) -> NDArray[np.float64]:
    """GLOBAL_POSITION_INT: ``messages.global_position_int_geodetic`` per row (degE7, mm, cm/s, cdeg)."""
    time_boot_ms = _time_ms(GLOBAL_POSITION.name, time_boot_ms)
    in_range = (lat_deg >= -90.0) & (lat_deg <= 90.0) & (lon_deg >= -180.0) & (lon_deg <= 180.0)
    if not (in_range.all() and np.isfinite(yaw_rad).all()):
        for row in zip(
            lat_deg.tolist(), lon_deg.tolist(), alt_msl_m.tolist(), relative_alt_m.tolist(), vel_ned_mps.tolist(),
            yaw_rad.tolist(), strict=True,
        ):  # fmt: skip
            messages.global_position_int_geodetic(time_boot_ms, *row)
        raise AssertionError("unreachable: a row that the batch refused passed the builder")
    out = np.empty((len(lat_deg), GLOBAL_POSITION.num_columns))
    out[:, _GP_TIME] = time_boot_ms
    out[:, _GP_LAT] = np.rint(lat_deg * 1e7)
    out[:, _GP_LON] = np.rint(lon_deg * 1e7)
    out[:, _GP_ALT] = np.rint(alt_msl_m * 1e3)
    out[:, _GP_REL] = np.rint(relative_alt_m * 1e3)
    out[:, _GP_VEL] = np.rint(vel_ned_mps * 100.0)
    # a heading is an angle: reduced to one turn after rounding, so that 359.999 deg reads 0 (floor modulo)
    out[:, _GP_HDG] = np.mod(np.rint(yaw_rad * _RAD_TO_DEG * 100.0), float(_CDEG_PER_TURN))
    return out


_BAT_TEMPLATE = _template(
    BATTERY,
    id=0,
    battery_function=mavlink2.MAV_BATTERY_FUNCTION_ALL,
    type=mavlink2.MAV_BATTERY_TYPE_LIPO,
    temperature=_I16_MAX,  # unknown
    time_remaining=0,  # not provided
    charge_state=mavlink2.MAV_BATTERY_CHARGE_STATE_UNDEFINED,
    mode=mavlink2.MAV_BATTERY_MODE_UNKNOWN,
)
_BAT_VOLTAGES = BATTERY.columns("voltages")
_BAT_CURRENT = BATTERY.column("current_battery")
_BAT_CONSUMED = BATTERY.column("current_consumed")
_BAT_ENERGY = BATTERY.column("energy_consumed")
_BAT_REMAINING = BATTERY.column("battery_remaining")


def batteries(
    energy_consumed_j: NDArray,
    voltage_v: NDArray,
    current_a: NDArray,
    remaining_frac: NDArray,
    charge_consumed_c: NDArray,
) -> NDArray[np.float64]:
    """BATTERY_STATUS: ``messages.battery_status(e, v, i, r, charge_consumed_c=c)`` per row (every value given:
    none of the builder's None "not measured")."""
    total_mv = np.rint(voltage_v * 1e3)
    ok = (
        (energy_consumed_j >= 0.0)
        & (total_mv >= 0.0)
        & (total_mv <= _CELLS * (_U16_MAX - 1))
        & (current_a >= 0.0)
        & (remaining_frac >= 0.0)
        & (remaining_frac <= 1.0)
        & (charge_consumed_c >= 0.0)
    )
    if not ok.all():
        for e, v, i, r, c in zip(
            energy_consumed_j.tolist(), voltage_v.tolist(), current_a.tolist(), remaining_frac.tolist(),
            charge_consumed_c.tolist(), strict=True,
        ):  # fmt: skip
            messages.battery_status(e, v, i, r, charge_consumed_c=c)
        raise AssertionError("unreachable: a row that the batch refused passed the builder")
    out = _rows(_BAT_TEMPLATE, len(energy_consumed_j))
    out[:, _BAT_VOLTAGES] = _cell_voltages_mv(total_mv)
    out[:, _BAT_CURRENT] = np.rint(current_a * 100.0)
    out[:, _BAT_CONSUMED] = np.rint(charge_consumed_c * (1.0 / 3.6))  # 1 mAh = 3.6 C
    out[:, _BAT_ENERGY] = np.rint(energy_consumed_j * 1e-2)
    out[:, _BAT_REMAINING] = np.rint(remaining_frac * 100.0)
    return out


def _cell_voltages_mv(total_mv: NDArray[np.float64]) -> NDArray[np.float64]:
    """MAVLink's split: cells of UINT16_MAX - 1 while the rest exceeds it, then the rest, then UINT16_MAX."""
    full = float(_U16_MAX - 1)
    k = np.arange(_CELLS)
    # the cells that hold UINT16_MAX - 1: as many as leave the rest above it
    whole = np.maximum(np.floor((total_mv[:, None] - 1.0) / full), 0.0)
    rest = total_mv[:, None] - whole * full
    return np.where(k < whole, full, np.where(k == whole, rest, float(_U16_MAX)))


def heartbeats(msg: Any, n: int) -> NDArray[np.float64]:
    """n rows of one HEARTBEAT (``messages.heartbeat_vehicle()`` or ``heartbeat_ground()``)."""
    return np.repeat(columns_of([msg]), n, axis=0)


_NV_VALUE = NAMED_VALUE_FLOAT.column("value")


def named_values(time_boot_ms: int, name: str, values: NDArray) -> NDArray[np.float64]:
    """NAMED_VALUE_FLOAT: ``messages.named_value_float(time_boot_ms, name, v)`` per value."""
    msg = messages.named_value_float(time_boot_ms, name, 0.0)  # checks the time and the name
    out = np.repeat(columns_of([msg]), len(values), axis=0)
    out[:, _NV_VALUE] = values
    return out
