"""The MEC <-> NED conversion and the geodetic offset, against hand values and pymavlink's great circle."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink import mavextra

from uavflight.frames import MEC_TO_NED, GeoHome, geodetic_to_ned, ned_to_geodetic, ned_to_xyz, xyz_to_ned


def test_east_north_up_by_hand():
    # x = 3 m east, y = 4 m north, altitude 200 m -> north 4, east 3, down -200.
    assert xyz_to_ned([3.0, 4.0, 200.0]).tolist() == [4.0, 3.0, -200.0]
    assert ned_to_xyz([4.0, 3.0, -200.0]).tolist() == [3.0, 4.0, 200.0]
    assert np.allclose(MEC_TO_NED @ np.array([3.0, 4.0, 200.0]), [4.0, 3.0, -200.0])


@given(st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3))
def test_round_trip(xyz):
    a = np.array(xyz)
    assert np.array_equal(ned_to_xyz(xyz_to_ned(a)), a)


def test_batched_shapes():
    a = np.random.default_rng(0).normal(size=(4, 5, 3))
    assert xyz_to_ned(a).shape == (4, 5, 3)
    assert np.array_equal(xyz_to_ned(a)[..., 2], -a[..., 2])


@pytest.mark.parametrize("north,east", [(1000.0, 0.0), (0.0, 1000.0), (700.0, -300.0), (-500.0, 900.0)])
def test_geodetic_matches_pymavlink_great_circle(north, east):
    home = GeoHome()
    lat, lon, alt = ned_to_geodetic(np.array([north, east, -200.0]), home)
    lat_ref, lon_ref = mavextra.gps_offset(home.lat_deg, home.lon_deg, east, north)
    # The flat-earth offset and the great circle part by a few centimetres over a kilometre
    # (1e-6 degrees is 11 cm of latitude); GLOBAL_POSITION_INT itself resolves 1e-7 degrees.
    assert abs(lat - lat_ref) < 1e-6 and abs(lon - lon_ref) < 1e-6
    assert alt == pytest.approx(home.alt_msl_m + 200.0)


def test_geodetic_round_trip():
    home = GeoHome(47.4, 8.5, 400.0)
    ned = np.random.default_rng(1).uniform(-1000, 1000, size=(10, 3))
    back = geodetic_to_ned(*ned_to_geodetic(ned, home), home)
    assert np.allclose(back, ned, atol=1e-6)


def test_home_parse_and_errors():
    assert GeoHome.parse("-35.1,149.2,600") == GeoHome(-35.1, 149.2, 600.0)
    with pytest.raises(ValueError, match="LAT,LON,ALT"):
        GeoHome.parse("1,2")
    with pytest.raises(ValueError, match="numbers"):
        GeoHome.parse("a,b,c")
    with pytest.raises(ValueError, match="lat_deg"):
        GeoHome(95.0, 0.0, 0.0)
