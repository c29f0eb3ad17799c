"""Mission files: pymavlink's MAVWPLoader reads the WPL file, the .plan has what QGroundControl reads, and both
place the waypoints where pymavlink's own great-circle offset puts them."""

import json

import numpy as np
import pytest
from pymavlink import mavextra, mavwp

from missions.plans import build_mission, plan_json, plan_text, wpl_text
from uavflight.frames import GeoHome, geodetic_to_ned, ned_to_xyz

HOME = GeoHome(47.397742, 8.545594, 488.0)
BOUNDARY = np.array([[100.0, 200.0], [105.0, 200.0], [115.0, 203.0], [130.0, 210.0]])  # x east, y north
H = 200.0
# frames.ned_to_geodetic agrees with mavextra.gps_offset to a few centimetres over a kilometre: 1e-6 deg
# of latitude is 11 cm.
DEG_TOL = 1e-6


def mission():
    return build_mission(3, BOUNDARY, altitude_m=H, home=HOME, speed_mps=20.0, region_size_m=1000.0)


def test_wpl_loads_in_mavwp_with_home_takeoff_and_a_waypoint_per_boundary(tmp_path):
    path = tmp_path / "uav3.waypoints"
    path.write_text(wpl_text(mission()))
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == 1 + 1 + len(BOUNDARY)
    home = loader.wp(0)
    assert (home.seq, home.current, home.frame, home.command) == (0, 1, 0, 16)
    assert (home.x, home.y, home.z) == pytest.approx((HOME.lat_deg, HOME.lon_deg, HOME.alt_msl_m))
    takeoff = loader.wp(1)
    assert (takeoff.command, takeoff.frame, takeoff.z) == (22, 3, H)
    waypoints = [loader.wp(i) for i in range(2, loader.count())]
    assert [w.command for w in waypoints] == [16] * len(BOUNDARY)
    assert all(w.frame == 3 and w.z == H and w.autocontinue == 1 for w in waypoints)
    for w, (east, north) in zip(waypoints, BOUNDARY, strict=True):
        lat, lon = mavextra.gps_offset(HOME.lat_deg, HOME.lon_deg, east, north)
        assert w.x == pytest.approx(lat, abs=DEG_TOL) and w.y == pytest.approx(lon, abs=DEG_TOL)
    assert (takeoff.x, takeoff.y) == (waypoints[0].x, waypoints[0].y)  # takeoff at the start


def test_wpl_lines_are_tab_separated_with_twelve_fields():
    lines = wpl_text(mission()).splitlines()
    assert lines[0] == "QGC WPL 110"
    assert all(len(line.split("\t")) == 12 for line in lines[1:])
    assert [int(line.split("\t")[0]) for line in lines[1:]] == list(range(len(lines) - 1))


def test_plan_has_the_fields_qgroundcontrol_reads():
    text = plan_text(mission())

    def no_constants(name):
        raise AssertionError(f"{name} in a .plan: QGroundControl writes NaN as null")

    plan = json.loads(text, parse_constant=no_constants)
    assert plan["fileType"] == "Plan" and plan["version"] == 1 and isinstance(plan["groundStation"], str)
    m = plan["mission"]
    assert m["version"] == 2 and m["firmwareType"] == 3 and m["vehicleType"] == 2
    assert m["cruiseSpeed"] == 20.0 and m["hoverSpeed"] == 20.0
    assert m["plannedHomePosition"] == [HOME.lat_deg, HOME.lon_deg, HOME.alt_msl_m]
    items = m["items"]
    assert len(items) == 1 + len(BOUNDARY)
    for n, item in enumerate(items, start=1):
        assert set(item) == {"autoContinue", "command", "doJumpId", "frame", "params", "type"}
        assert item["type"] == "SimpleItem" and item["autoContinue"] is True and item["doJumpId"] == n
        assert item["frame"] == 3 and len(item["params"]) == 7 and item["params"][3] is None
        assert item["params"][6] == H
    assert [i["command"] for i in items] == [22] + [16] * len(BOUNDARY)
    fence = plan["geoFence"]
    assert fence["version"] == 2 and fence["circles"] == []
    (polygon,) = fence["polygons"]
    assert polygon["inclusion"] is True and polygon["version"] == 1
    corners = np.array(polygon["polygon"])
    xyz = ned_to_xyz(geodetic_to_ned(corners[:, 0], corners[:, 1], HOME.alt_msl_m, HOME))
    assert np.allclose(xyz[:, :2], [[0, 0], [1000, 0], [1000, 1000], [0, 1000]], atol=1e-6)
    assert plan["rallyPoints"] == {"version": 2, "points": []}


def test_plan_and_wpl_hold_the_same_mission():
    plan_items = plan_json(mission())["mission"]["items"]
    wpl_rows = [line.split("\t") for line in wpl_text(mission()).splitlines()[2:]]
    assert len(plan_items) == len(wpl_rows)
    for item, row in zip(plan_items, wpl_rows, strict=True):
        assert int(row[3]) == item["command"] and int(row[2]) == item["frame"]
        assert float(row[8]) == pytest.approx(item["params"][4], abs=1e-8)
        assert float(row[9]) == pytest.approx(item["params"][5], abs=1e-8)
        assert float(row[10]) == item["params"][6]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"boundary_xy_m": np.zeros((3, 3))}, "shape"),
        ({"boundary_xy_m": np.array([[np.nan, 0.0]])}, "NaN"),
        ({"sysid": 0}, "sysid"),
        ({"altitude_m": 0.0}, "must be > 0"),
    ],
)
def test_bad_missions_are_refused(kwargs, match):
    args = {
        "sysid": 1,
        "boundary_xy_m": BOUNDARY,
        "altitude_m": H,
        "home": HOME,
        "speed_mps": 20.0,
        "region_size_m": 1000.0,
    } | kwargs
    sysid, xy = args.pop("sysid"), args.pop("boundary_xy_m")
    with pytest.raises(ValueError, match=match):
        build_mission(sysid, xy, **args)
