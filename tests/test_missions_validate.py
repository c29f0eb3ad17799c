"""missions.validate on tlogs written by hand through pymavlink, with every figure known in advance."""

import json

import numpy as np
import pytest

from missions import validate
from missions.tlog_tracks import read_tracks
from uavflight.frames import xyz_to_ned
from uavflight.mavlink.endpoint import MavEndpoint
from uavflight.mavlink.links import MemoryPipe
from uavflight.mavlink.messages import (
    TYPE_MASK_POS_ONLY,
    TYPE_MASK_POS_VEL_ACC,
    local_position_ned,
    mavlink2,
    setpoint_local_ned,
)
from uavflight.mavlink.tlog import TlogWriter

T0_US = 1_735_689_600_000_000  # 2025-01-01T00:00:00Z
H = 200.0


def write_log(path, setpoints=None, fixes=None, *, type_mask=TYPE_MASK_POS_VEL_ACC, frame=None):
    """setpoints: sysid -> [(t_s, pos_xyz, vel_xyz, acc_xyz)]; fixes: sysid -> [(t_s, pos_xyz)].

    The ground endpoint of each UAV's link records both directions, as the fleet's does.
    """
    setpoints, fixes = setpoints or {}, fixes or {}
    sysids = sorted(set(setpoints) | set(fixes))
    with TlogWriter(path) as rec:
        pipes = {s: MemoryPipe() for s in sysids}
        ground = {s: MavEndpoint(p.ground, 255, 190, recorder=rec) for s, p in pipes.items()}
        vehicle = {s: MavEndpoint(p.vehicle, s, 1) for s, p in pipes.items()}
        for s, rows in setpoints.items():
            for t_s, pos, vel, acc in rows:
                msg = setpoint_local_ned(
                    s, round(t_s * 1000), *(xyz_to_ned(v).tolist() for v in (pos, vel, acc)), type_mask=type_mask
                )
                if frame is not None:
                    msg.coordinate_frame = frame
                ground[s].send(msg, T0_US + round(t_s * 1e6))
        for s, rows in fixes.items():
            for t_s, pos in rows:
                t_us = T0_US + round(t_s * 1e6)
                vehicle[s].send(local_position_ned(round(t_s * 1000), xyz_to_ned(pos).tolist(), [0, 0, 0]), t_us)
                ground[s].poll(t_us)
    return path


def straight(sysid_y, *, speed=10.0, seconds=3.0, over=None, jerk_at=None):
    """Two UAVs flying east at `speed` along y = sysid_y[s]; setpoints at 10 Hz, exact fixes at 4 Hz.

    over: (sysid, t_s, vel) replaces one setpoint's velocity; jerk_at: (sysid, t_s, acc) one acceleration from t on.
    """
    setpoints, fixes = {}, {}
    for s, y in sysid_y.items():
        rows = []
        for k in range(round(seconds * 10) + 1):
            t = k / 10
            vel = [speed, 0.0, 0.0]
            acc = [0.0, 0.0, 0.0]
            if over and over[0] == s and abs(over[1] - t) < 1e-9:
                vel = over[2]
            if jerk_at and jerk_at[0] == s and t >= jerk_at[1] - 1e-9:
                acc = jerk_at[2]
            rows.append((t, [100.0 + speed * t, y, H], vel, acc))
        setpoints[s] = rows
        fixes[s] = [(k / 4, [100.0 + speed * k / 4, y, H]) for k in range(round(seconds * 4) + 1)]
    return setpoints, fixes


def run_cli(capsys, *args):
    code = validate.main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_a_clean_flight_passes(tmp_path, capsys):
    path = write_log(tmp_path / "ok.tlog", *straight({1: 300.0, 2: 500.0}))
    check = validate.validate_tlog(path)
    assert check.ok and check.tracks.sysids == [1, 2]
    assert check.report.checked == frozenset(validate.Quantity) - {validate.Quantity.TRACKING}
    assert check.report.extremes[validate.Quantity.SPEED] == pytest.approx(10.0)
    assert check.report.extremes[validate.Quantity.SEPARATION] == pytest.approx(200.0)
    assert check.tracks.messages == {"LOCAL_POSITION_NED": 26, "SET_POSITION_TARGET_LOCAL_NED": 62}
    code, out, _ = run_cli(capsys, path)
    assert code == 0 and "ok:" in out


def test_an_over_speed_setpoint_is_caught_with_its_sysid_and_time(tmp_path, capsys):
    path = write_log(tmp_path / "fast.tlog", *straight({1: 300.0, 2: 500.0}, over=(2, 1.2, [24.0, 18.0, 0.0])))
    code, out, _ = run_cli(capsys, path, "--json")
    assert code == 1
    report = json.loads(out)
    assert report["ok"] is False and report["uavs"] == [1, 2]
    assert report["messages"]["SET_POSITION_TARGET_LOCAL_NED"] == 62
    (v,) = report["violations"]
    assert (v["sysid"], v["quantity"], v["limit"]) == (2, "speed", 20.0)
    assert v["time_s"] == pytest.approx(1.2) and v["time_unix_us"] == T0_US + 1_200_000
    assert v["value"] == pytest.approx(30.0)  # |(24, 18)|, a norm, not a per-axis box
    code, out, _ = run_cli(capsys, path)
    assert code == 1 and "t = 1.200 s, UAV 2: speed 30 > limit 20" in out


def test_jerk_comes_from_acceleration_differences(tmp_path):
    # a steps 0 -> 1 m/s^2 between t = 0.9 and 1.0: jerk 10 m/s^3 at the midpoint 0.95 s
    path = write_log(tmp_path / "jerk.tlog", *straight({1: 300.0}, jerk_at=(1, 1.0, [1.0, 0.0, 0.0])))
    (v,) = validate.validate_tlog(path).violations
    assert (v.sysid, v.quantity) == (1, validate.Quantity.JERK)
    assert v.time_s == pytest.approx(0.95) and v.value == pytest.approx(10.0)


def test_a_position_only_mask_is_differenced(tmp_path):
    # the velocity fields say 0 but the mask ignores them: 10 m/s comes from the positions
    setpoints, fixes = straight({1: 300.0})
    setpoints = {1: [(t, p, [0.0, 0.0, 0.0], a) for t, p, _, a in setpoints[1]]}
    path = write_log(tmp_path / "pos.tlog", setpoints, fixes, type_mask=TYPE_MASK_POS_ONLY)
    check = validate.validate_tlog(path, validate.KinematicLimits(speed_max_mps=9.0))
    assert {v.quantity for v in check.violations} == {validate.Quantity.SPEED}
    assert check.report.extremes[validate.Quantity.SPEED] == pytest.approx(10.0, rel=1e-5)


def test_flown_separation_region_and_altitude(tmp_path):
    fixes = {
        1: [(0.0, [100.0, 100.0, H]), (0.25, [100.0, 100.0, H + 5.0]), (0.5, [-2.0, 100.0, H])],
        2: [(0.0, [140.0, 100.0, H]), (0.25, [300.0, 100.0, H]), (0.5, [300.0, 100.0, H])],
    }
    check = validate.validate_tlog(write_log(tmp_path / "flown.tlog", fixes=fixes))
    got = {(v.quantity, v.sysid, v.other_sysid, round(v.time_s, 3)): v.value for v in check.violations}
    assert got == pytest.approx(
        {
            (validate.Quantity.SEPARATION, 1, 2, 0.0): 40.0,
            (validate.Quantity.ALTITUDE, 1, None, 0.25): 5.0,
            (validate.Quantity.REGION, 1, None, 0.5): 2.0,
        }
    )
    sep = next(v for v in check.violations if v.quantity is validate.Quantity.SEPARATION)
    assert sep.to_dict()["other_sysid"] == 2 and "UAVs 1 and 2" in sep.describe()


def test_limits_from_options_and_files(tmp_path, capsys):
    path = write_log(tmp_path / "ok.tlog", *straight({1: 300.0, 2: 500.0}))
    code, out, _ = run_cli(capsys, path, "--v-max", "8", "--json")
    assert code == 1 and {v["quantity"] for v in json.loads(out)["violations"]} == {"speed"}
    limits = tmp_path / "limits.json"
    limits.write_text(json.dumps({"separation_min_m": 250.0}))
    code, out, _ = run_cli(capsys, path, "--limits", limits, "--json")
    assert code == 1 and {v["quantity"] for v in json.loads(out)["violations"]} == {"separation"}
    summary = tmp_path / "mission.json"  # an export summary: its "limits" are read
    summary.write_text(json.dumps({"format": "uavmec-mission-v1", "limits": {"speed_max_mps": 9.0}}))
    code, out, _ = run_cli(capsys, path, "--limits", summary, "--json")
    assert code == 1 and json.loads(out)["limits"]["speed_max_mps"] == 9.0
    limits.write_text(json.dumps({"speed_max": 9.0}))
    assert validate.main([str(path), "--limits", str(limits)]) == 2
    assert "unknown field" in capsys.readouterr().err
    assert validate.main([str(path), "--a-max", "-1"]) == 2
    assert "accel_max_mps2" in capsys.readouterr().err


def test_truncated_random_empty_and_missing_files_exit_2_saying_which(tmp_path, capsys):
    good = write_log(tmp_path / "ok.tlog", *straight({1: 300.0}))
    data = good.read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) - 7])
    code, _, err = run_cli(capsys, cut)
    assert code == 2 and "truncated tlog" in err
    noise = tmp_path / "noise.tlog"
    noise.write_bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8).tobytes())
    code, out, err = run_cli(capsys, noise, "--json")
    assert code == 2 and "is not a MAVLink tlog" in err
    message = err.removeprefix("python -m missions.validate: error: ").strip()
    assert json.loads(out) == {"ok": False, "file": str(noise), "error": message}
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    code, _, err = run_cli(capsys, empty)
    assert code == 2 and "nothing to validate" in err
    code, _, err = run_cli(capsys, tmp_path / "absent.tlog")
    assert code == 2 and "cannot read it" in err


def test_logs_that_cannot_be_validated_exit_2(tmp_path, capsys):
    other_frame = write_log(tmp_path / "frame.tlog", *straight({1: 300.0}), frame=mavlink2.MAV_FRAME_BODY_NED)
    code, _, err = run_cli(capsys, other_frame)
    assert code == 2 and "only MAV_FRAME_LOCAL_NED" in err
    twice = {1: [(0.0, [0, 0, H], [0, 0, 0], [0, 0, 0]), (0.0, [1, 0, H], [0, 0, 0], [0, 0, 0])]}
    code, _, err = run_cli(capsys, write_log(tmp_path / "twice.tlog", twice))
    assert code == 2 and "two SET_POSITION_TARGET_LOCAL_NED of system 1" in err
    apart = {1: [(0.0, [0, 0, H])], 2: [(0.1, [500, 0, H])]}
    code, _, err = run_cli(capsys, write_log(tmp_path / "apart.tlog", fixes=apart))
    assert code == 2 and "separation cannot be checked" in err


def test_tracks_group_by_sysid_in_time_order(tmp_path):
    path = write_log(tmp_path / "ok.tlog", *straight({2: 500.0, 1: 300.0}, seconds=1.0))
    tracks = read_tracks(path)
    assert sorted(tracks.setpoints) == [1, 2] and sorted(tracks.fixes) == [1, 2]
    sp = tracks.setpoints[2]
    assert np.array_equal(sp.times_us, T0_US + 100_000 * np.arange(11))
    assert np.allclose(sp.pos_ned_m[:, 0], 500.0) and np.allclose(sp.pos_ned_m[:, 2], -H)  # north = y, down = -H
    assert tracks.messages_by_system == {
        1: {"LOCAL_POSITION_NED": 5},
        2: {"LOCAL_POSITION_NED": 5},
        255: {"SET_POSITION_TARGET_LOCAL_NED": 22},
    }
