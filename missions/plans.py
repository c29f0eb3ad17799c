"""Ground-station mission files of one UAV's flight: a QGroundControl ``.plan`` and a ``QGC WPL 110`` file.

Both hold the same mission, from the same home (the geodetic point at the MEC frame's origin, on the
ground: ``uavflight.frames.GeoHome``):

    1      MAV_CMD_NAV_TAKEOFF  at the UAV's start, to the flight altitude H
    2..    MAV_CMD_NAV_WAYPOINT at every slot boundary n = 0, 1, ..., N (the start again first: ArduCopter
           takes off where it stands and ignores the takeoff item's position, so the waypoint at the start
           brings it there before the slots begin)

every item in MAV_FRAME_GLOBAL_RELATIVE_ALT at H above home. The waypoints are the reference the ground
commanded at the slot boundaries (the flown path itself is in the tlog). Hold time and acceptance radius
are 0 (pass through, the autopilot's default radius); yaw is left to the autopilot: null (QGC's NaN,
"unchanged") in the .plan, 0 in the WPL file (what MAVProxy and Mission Planner write; ArduCopter ignores
a waypoint's yaw and turns by WP_YAW_BEHAVIOR).

.plan (QGroundControl's file format, "Plan File Format" in its developer guide): fileType "Plan",
version 1; mission version 2 with firmwareType 3 (MAV_AUTOPILOT_ARDUPILOTMEGA, what the simulated
vehicles' HEARTBEAT says), vehicleType 2 (MAV_TYPE_QUADROTOR), cruiseSpeed and hoverSpeed (v_max: the
speed the reference never exceeds), plannedHomePosition [lat, lon, alt AMSL] and the items as
SimpleItems; geoFence version 2 with the service region [0, X]^2 as one inclusion polygon; rallyPoints
version 2, empty. The per-item altitude-mode keys and globalPlanAltitudeMode are left out: they are
optional and their numbering changed between QGC versions; QGC derives them from each item's frame.

WPL 110 (MAVLink "Mission Plain-Text File Format"): the header "QGC WPL 110", then one tab-separated
line per item, seq, current, frame, command, param1..4, lat, lon, alt, autocontinue; line 0 is home
(MAV_FRAME_GLOBAL, altitude AMSL), as ArduPilot numbers its mission.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavflight.frames import GeoHome, ned_to_geodetic, xyz_to_ned

MAV_CMD_NAV_WAYPOINT = mavlink2.MAV_CMD_NAV_WAYPOINT  # 16
MAV_CMD_NAV_TAKEOFF = mavlink2.MAV_CMD_NAV_TAKEOFF  # 22
MAV_FRAME_GLOBAL = mavlink2.MAV_FRAME_GLOBAL  # 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT  # 3
FIRMWARE_ARDUPILOT = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA  # 3
VEHICLE_QUADROTOR = mavlink2.MAV_TYPE_QUADROTOR  # 2
GROUND_STATION_NAME = "uavmec"
#: Digits of latitude and longitude in the WPL file: 1e-8 degrees is about a millimetre.
_WPL_DEGREE_DIGITS = 8


@dataclass(frozen=True)
class MissionItem:
    """One mission item: command, frame, params 1..4, and the position it carries (degrees, metres)."""

    command: int
    frame: int
    params: tuple[float | None, float | None, float | None, float | None]
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class UavMission:
    """One UAV's mission: home and the items after it, and the figures a .plan header needs."""

    sysid: int
    home: GeoHome
    items: tuple[MissionItem, ...]
    speed_mps: float
    region_size_m: float


def build_mission(
    sysid: int,
    boundary_xy_m: NDArray,
    *,
    altitude_m: float,
    home: GeoHome,
    speed_mps: float,
    region_size_m: float,
) -> UavMission:
    """The mission of one UAV from its reference at the slot boundaries.

    boundary_xy_m: (N + 1, 2) MEC-frame positions (x east, y north, metres) at t = 0, delta, ..., N delta.
    altitude_m: H, above home. speed_mps: v_max (the .plan's cruise and hover speeds).
    """
    xy = np.asarray(boundary_xy_m, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 1:
        raise ValueError(f"boundary_xy_m must have shape (N + 1, 2) with N + 1 >= 1, got {xy.shape}")
    if not np.all(np.isfinite(xy)):
        raise ValueError("boundary_xy_m holds NaN or infinite values")
    if not (altitude_m > 0 and speed_mps > 0 and region_size_m > 0):
        raise ValueError(
            f"altitude_m = {altitude_m!r}, speed_mps = {speed_mps!r}, region_size_m = {region_size_m!r}: must be > 0"
        )
    if isinstance(sysid, bool) or not isinstance(sysid, int) or not 1 <= sysid <= 255:
        raise ValueError(f"sysid = {sysid!r}: must be an integer in [1, 255]")
    lat, lon, _ = ned_to_geodetic(xyz_to_ned(np.column_stack((xy, np.zeros(len(xy))))), home)
    lat_l, lon_l = lat.tolist(), lon.tolist()
    takeoff = MissionItem(
        MAV_CMD_NAV_TAKEOFF, MAV_FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, None), lat_l[0], lon_l[0], altitude_m
    )
    waypoints = tuple(
        MissionItem(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, None), la, lo, altitude_m)
        for la, lo in zip(lat_l, lon_l, strict=True)
    )
    return UavMission(sysid, home, (takeoff, *waypoints), speed_mps, region_size_m)


def plan_json(mission: UavMission) -> dict[str, Any]:
    """The QGroundControl .plan object of a mission (module docstring)."""
    home = mission.home
    items = [
        {
            "autoContinue": True,
            "command": item.command,
            "doJumpId": i + 1,
            "frame": item.frame,
            "params": [*item.params, item.lat_deg, item.lon_deg, item.alt_m],
            "type": "SimpleItem",
        }
        for i, item in enumerate(mission.items)
    ]
    x = mission.region_size_m
    corners_ned = xyz_to_ned(np.array([[0.0, 0.0, 0.0], [x, 0.0, 0.0], [x, x, 0.0], [0.0, x, 0.0]]))
    lat, lon, _ = ned_to_geodetic(corners_ned, home)
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": GROUND_STATION_NAME,
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE_ARDUPILOT,
            "vehicleType": VEHICLE_QUADROTOR,
            "cruiseSpeed": mission.speed_mps,
            "hoverSpeed": mission.speed_mps,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_msl_m],
            "items": items,
        },
        "geoFence": {
            "version": 2,
            "circles": [],
            "polygons": [
                {
                    "version": 1,
                    "inclusion": True,
                    "polygon": [[a, o] for a, o in zip(lat.tolist(), lon.tolist(), strict=True)],
                }
            ],
        },
        "rallyPoints": {"version": 2, "points": []},
    }


def plan_text(mission: UavMission) -> str:
    """The .plan file's text (JSON, NaN written as null as QGroundControl writes it)."""
    return json.dumps(plan_json(mission), indent=2, allow_nan=False) + "\n"


def wpl_text(mission: UavMission) -> str:
    """The QGC WPL 110 file's text (module docstring)."""
    home = mission.home
    lines = [
        "QGC WPL 110",
        _wpl_line(
            0,
            1,
            MAV_FRAME_GLOBAL,
            MAV_CMD_NAV_WAYPOINT,
            (0.0, 0.0, 0.0, 0.0),
            home.lat_deg,
            home.lon_deg,
            home.alt_msl_m,
        ),
    ]
    for seq, item in enumerate(mission.items, start=1):
        params = tuple(0.0 if p is None else p for p in item.params)
        lines.append(_wpl_line(seq, 0, item.frame, item.command, params, item.lat_deg, item.lon_deg, item.alt_m))
    return "\n".join(lines) + "\n"


def _wpl_line(
    seq: int, current: int, frame: int, command: int, params: tuple, lat: float, lon: float, alt: float
) -> str:
    fields = [str(seq), str(current), str(frame), str(command)]
    fields += [_number(p) for p in params]
    fields += [f"{lat:.{_WPL_DEGREE_DIGITS}f}", f"{lon:.{_WPL_DEGREE_DIGITS}f}", _number(alt), "1"]
    return "\t".join(fields)


def _number(value: float) -> str:
    return f"{value:.6f}"
