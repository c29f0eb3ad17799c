"""missions.export end to end on a small scenario: the tlog, its readers (our validator, read_tlog, mavlogdump,
mavwp), the summary, the plans, atomicity, and the IDEAL-mode synthesised stream."""

import json
import re
import struct
import subprocess
import sys
import time
from collections import Counter

import numpy as np
import pytest
from pymavlink import mavwp

from missions import export, validate
from missions.export import ExportConfig, export_mission
from missions.policies import ExportPolicy
from uavflight.fleet.config import DEFAULT_START_TIME_US, FlightMode
from uavflight.frames import GeoHome, ned_to_geodetic
from uavflight.mavlink.messages import mavlink2
from uavflight.mavlink.tlog import read_tlog

K, M, N = 4, 2, 6
TELEMETRY = {
    "HEARTBEAT",
    "LOCAL_POSITION_NED",
    "GLOBAL_POSITION_INT",
    "ATTITUDE",
    "BATTERY_STATUS",
    "POSITION_TARGET_LOCAL_NED",
}
HOME = GeoHome(47.397742, 8.545594, 488.0)


def small(tmp, name="mission", **kw):
    args = {
        "out": tmp / f"{name}.tlog",
        "policy": ExportPolicy.HEURISTIC,
        "seed": 1,
        "num_ues": K,
        "num_uavs": M,
        "num_slots": N,
    } | kw
    return ExportConfig(**args)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("export")
    return export_mission(small(tmp, plan_dir=tmp / "plans", home=HOME))


def test_export_then_validate_is_ok(exported, capsys):
    assert validate.main([str(exported.tlog)]) == 0
    assert "ok:" in capsys.readouterr().out


def test_the_tlog_holds_both_directions_one_sysid_per_uav_at_simulated_times(exported):
    records = read_tlog(exported.tlog)
    by_source = Counter((m.get_srcSystem(), m.get_type()) for _, m in records)
    assert {t for (s, t) in by_source if s == 255} == {"SET_POSITION_TARGET_LOCAL_NED", "HEARTBEAT"}
    for sysid in (1, 2):
        assert TELEMETRY | {"NAMED_VALUE_FLOAT"} == {t for (s, t) in by_source if s == sysid}
        assert by_source[(sysid, "NAMED_VALUE_FLOAT")] == N * len(export.NAMED_VALUES)
    setpoints = [(t, m) for t, m in records if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert len(setpoints) == M * N * 10  # 10 Hz, every UAV, every slot
    assert Counter(m.target_system for _, m in setpoints) == {1: N * 10, 2: N * 10}
    # each setpoint at its simulated send time: start + k / 10 s, from a start that is not in the future
    times = sorted({t for t, _ in setpoints})
    assert times == [DEFAULT_START_TIME_US + 100_000 * k for k in range(N * 10)]
    all_times = [t for t, _ in records]
    assert all_times == sorted(all_times) and all_times[0] == DEFAULT_START_TIME_US
    assert all_times[-1] == DEFAULT_START_TIME_US + N * 1_000_000 <= time.time_ns() // 1000
    assert all(m.time_boot_ms == (t - DEFAULT_START_TIME_US) // 1000 for t, m in setpoints)


def test_summary_counts_match_an_independent_count(exported):
    s = json.loads(exported.summary_path.read_text())
    assert s == json.loads(json.dumps(exported.summary))
    records = read_tlog(exported.tlog)
    assert s["messages"]["total"] == len(records)
    assert s["messages"]["by_type"] == dict(Counter(m.get_type() for _, m in records))
    assert s["messages"]["by_system"]["255"] == {"SET_POSITION_TARGET_LOCAL_NED": M * N * 10, "HEARTBEAT": M * (N + 1)}
    assert (s["stream"]["kind"], s["flight"], s["policy"], s["signed"]) == ("flown", "ruckig", "heuristic", False)
    assert (s["ues"], s["uavs"], s["slots"], s["sysids"]) == (K, M, N, [1, 2])
    assert s["start_time_utc"] == "2025-01-01T00:00:00+00:00"
    assert s["home"] == {"lat_deg": HOME.lat_deg, "lon_deg": HOME.lon_deg, "alt_msl_m": HOME.alt_msl_m}
    assert s["link_counts"]["setpoints_accepted"] == [N * 10] * M
    assert s["link_counts"]["uplink_unsigned_rejected"] == [0] * M
    assert s["files"]["tlog"] == str(exported.tlog) and len(s["files"]["plans"]) == 2 * M
    assert s["episode"]["slots"] == N and s["limits"]["speed_max_mps"] == 20.0


def test_named_values_carry_the_slot_figures(exported):
    values: dict[str, list[float]] = {}
    for _, m in read_tlog(exported.tlog):
        if m.get_type() == "NAMED_VALUE_FLOAT":
            values.setdefault(m.name, []).append(m.value)
    assert set(values) == set(export.NAMED_VALUES)
    episode = exported.summary["episode"]
    # float32 on the wire: sums agree to float32 precision
    assert sum(values["e_fly_J"]) == pytest.approx(episode["energy_uav_fly_j"], rel=1e-6)
    assert sum(values["e_comp_J"]) == pytest.approx(episode["energy_uav_compute_j"], rel=1e-6)
    served = np.array(values["served"]).reshape(N, M)  # per slot, UAV after UAV
    assert np.all(served.sum(axis=1) == K)  # every UE is associated with one UAV
    offload = np.array(values["offload_Mb"])
    assert np.all((offload >= 0.0) & (offload <= K * 4.5))  # at most every task whole (D_max = 4.5 Mbit)


def test_offloaded_mbit_by_hand():
    class Info:
        ue_association = np.array([[0, 1, 0]])
        ue_rho = np.array([[0.5, 1.0, 0.25]])

    got = export.offloaded_mbit(Info(), np.array([[4e6, 3e6, 2e6]]), 3)
    assert np.allclose(got, [[0.5 * 4 + 0.25 * 2, 3.0, 0.0]])


def test_mavlogdump_reads_the_exported_tlog(exported):
    result = subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavlogdump", "--show-source", str(exported.tlog)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    line_re = re.compile(r"^\S+ \S+: (\w+) \{.*\} srcSystem=(\d+) srcComponent=(\d+)$")
    dumped = Counter()
    for line in result.stdout.splitlines():
        match = line_re.match(line)
        assert match, line
        dumped[match.group(1)] += 1
    assert dict(dumped) == exported.summary["messages"]["by_type"]


def test_each_wpl_loads_in_mavwp_and_starts_where_the_setpoints_start(exported):
    first_setpoint = {}
    for _, m in read_tlog(exported.tlog):
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            first_setpoint.setdefault(m.target_system, (m.x, m.y, m.z))
    for sysid in (1, 2):
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(exported.tlog.parent / "plans" / f"uav{sysid}.waypoints")) == 1 + 1 + N + 1
        home, takeoff, start = loader.wp(0), loader.wp(1), loader.wp(2)
        assert (home.x, home.y, home.z) == pytest.approx((HOME.lat_deg, HOME.lon_deg, HOME.alt_msl_m))
        assert takeoff.command == 22 and takeoff.z == 200.0
        lat, lon, _ = ned_to_geodetic(np.array(first_setpoint[sysid]), HOME)
        assert (start.x, start.y) == pytest.approx((float(lat), float(lon)), abs=1e-7)  # float32 setpoint
        plan = json.loads((exported.tlog.parent / "plans" / f"uav{sysid}.plan").read_text())
        assert plan["fileType"] == "Plan" and plan["mission"]["plannedHomePosition"][:2] == [HOME.lat_deg, HOME.lon_deg]
        assert len(plan["mission"]["items"]) == loader.count() - 1  # the WPL's line 0 is home


def edited(src, dst, pick, change):
    """Rewrite a tlog with one frame re-encoded after change(msg): same source, sequence and timestamp."""
    packer = mavlink2.MAVLink(None)
    out, hit = bytearray(), None
    for t, m in read_tlog(src):
        frame = bytes(m.get_msgbuf())
        if hit is None and pick(t, m):
            change(m)
            packer.srcSystem, packer.srcComponent, packer.seq = m.get_srcSystem(), m.get_srcComponent(), m.get_seq()
            frame, hit = bytes(m.pack(packer)), t
        out += struct.pack(">Q", t) + frame
    dst.write_bytes(bytes(out))
    return hit


def test_one_setpoint_edited_to_an_over_speed_is_caught_with_its_sysid_and_time(exported, tmp_path, capsys):
    t_edit = DEFAULT_START_TIME_US + 3_300_000

    def pick(t, m):
        return t == t_edit and m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and m.target_system == 2

    def faster(m):
        m.vx, m.vy = 21.0, 4.0  # |v| = 21.38 > 20

    assert edited(exported.tlog, tmp_path / "fast.tlog", pick, faster) == t_edit
    assert validate.main([str(tmp_path / "fast.tlog"), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    speed = [v for v in report["violations"] if v["quantity"] == "speed"]
    assert len(speed) == 1
    assert speed[0]["sysid"] == 2 and speed[0]["time_s"] == pytest.approx(3.3)
    assert speed[0]["time_unix_us"] == t_edit and speed[0]["value"] == pytest.approx(np.hypot(21.0, 4.0))


def test_a_failed_export_leaves_no_file(tmp_path, monkeypatch):
    calls = {"n": 0}
    original = export.MecCore.act_uavs

    def failing(self, actions):
        calls["n"] += 1
        if calls["n"] == 4:
            raise RuntimeError("simulated failure in slot 4")
        return original(self, actions)

    monkeypatch.setattr(export.MecCore, "act_uavs", failing)
    with pytest.raises(RuntimeError, match="slot 4"):
        export_mission(small(tmp_path, plan_dir=tmp_path / "plans"))
    assert not any(p.is_file() for p in tmp_path.rglob("*"))  # no tlog, no .part, no summary, no plan


def test_a_failure_after_the_tlog_is_written_removes_it(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(export, "write_json_atomic", broken)
    with pytest.raises(OSError, match="disk full"):
        export_mission(small(tmp_path, plan_dir=tmp_path / "plans"))
    assert not any(p.is_file() for p in tmp_path.rglob("*"))


def test_ideal_flight_is_a_synthesised_stream_that_shows_the_papers_jerk(tmp_path, capsys):
    # The paper's kinematics break j_max by construction: the export validates it, and keeps it only when asked.
    with pytest.raises(export.MissionFailsValidation, match="fails validation"):
        export_mission(small(tmp_path, flight=FlightMode.IDEAL))
    assert not any(tmp_path.iterdir())
    result = export_mission(small(tmp_path, flight=FlightMode.IDEAL, allow_violations=True))
    s = result.summary
    assert not s["validation"]["ok"] and {v["quantity"] for v in s["validation"]["violations"]} == {"jerk"}
    assert s["stream"]["kind"] == "synthesised" and "no MAVLink chain" in s["stream"]["description"]
    assert s["link_counts"] is None
    assert set(s["messages"]["by_type"]) == TELEMETRY | {"NAMED_VALUE_FLOAT", "SET_POSITION_TARGET_LOCAL_NED"}
    assert s["messages"]["by_type"]["SET_POSITION_TARGET_LOCAL_NED"] == M * N * 10
    # the paper's piecewise-constant acceleration jumps between slots: the validator says so
    assert validate.main([str(result.tlog), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert {v["quantity"] for v in report["violations"]} == {"jerk"}
    jerk_times = {round(v["time_s"], 3) for v in report["violations"]}
    assert jerk_times <= {n + 0.95 for n in range(N)}  # between a slot's last setpoint and the next's first


def test_ideal_stream_follows_the_exact_motion(tmp_path):
    result = export_mission(small(tmp_path, flight=FlightMode.IDEAL, allow_violations=True))
    records = read_tlog(result.tlog)
    fixes = [(t, m) for t, m in records if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 1]
    setpoints = {t: m for t, m in records if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and m.target_system == 1}
    # a fix and a setpoint at the same instant inside a slot describe the same exact state
    shared = [(setpoints[t], f) for t, f in fixes if t in setpoints]
    assert shared
    for sp, fix in shared:
        assert (fix.x, fix.y, fix.z) == pytest.approx((sp.x, sp.y, sp.z), abs=1e-3)
        assert (fix.vx, fix.vy) == pytest.approx((sp.vx, sp.vy), abs=1e-4)
    # no noise: the altitude is H exactly
    assert all(abs(-m.z - 200.0) < 1e-4 for _, m in fixes)


def test_hover_and_random_policies_export(tmp_path, capsys):
    hover = export_mission(small(tmp_path, name="hover", policy=ExportPolicy.HOVER))
    assert validate.main([str(hover.tlog)]) == 0
    assert hover.summary["episode"]["energy_uav_fly_j"] == pytest.approx(M * N * 138.1, rel=0.01)  # P(0) ~ 138.1 W
    rand = export_mission(small(tmp_path, name="random", policy=ExportPolicy.RANDOM))
    assert rand.summary["policy"] == "random"
    assert rand.summary["messages"]["by_type"] == hover.summary["messages"]["by_type"]
    capsys.readouterr()


def test_the_command_line(tmp_path, capsys):
    out = tmp_path / "cli.tlog"
    code = export.main(
        [
            "--policy",
            "hover",
            "--ues",
            "3",
            "--uavs",
            "2",
            "--slots",
            "2",
            "--seed",
            "4",
            "--home",
            "47.4,8.5,500",
            "--out",
            str(out),
            "--plan-dir",
            str(tmp_path / "p"),
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert str(out) in text and "SET_POSITION_TARGET_LOCAL_NED 40" in text
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["home"]["lat_deg"] == 47.4 and summary["seed"] == 4
    for argv, match in (
        (["--out", str(out)], "one of the arguments --checkpoint --policy is required"),
        (["--policy", "hover", "--checkpoint", "x.pt", "--out", str(out)], "not allowed with"),
        (["--policy", "hover", "--ues", "0", "--out", str(out)], "must be >= 1"),
        (["--policy", "hover", "--home", "47,8", "--out", str(out)], "expected LAT,LON,ALT"),
        (["--policy", "hover", "--flight", "fast", "--out", str(out)], "invalid choice"),
        (["--policy", "hover"], "--out"),
    ):
        assert export.main(argv) == 2
        assert match in capsys.readouterr().err


def test_bad_inputs_exit_2_and_write_nothing(tmp_path, capsys):
    missing = tmp_path / "none.pt"
    assert export.main(["--checkpoint", str(missing), "--out", str(tmp_path / "a.tlog")]) == 2
    assert "no such file" in capsys.readouterr().err
    key = tmp_path / "key.txt"
    key.write_text("two words\n")
    assert (
        export.main(["--policy", "hover", "--slots", "1", "--signing-key", str(key), "--out", str(tmp_path / "b.tlog")])
        == 2
    )
    assert "without spaces" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["key.txt"]
    with pytest.raises(ValueError, match="exactly when policy"):
        ExportConfig(out=tmp_path / "c.tlog", policy=ExportPolicy.CHECKPOINT)


@pytest.mark.slow
def test_python_m_export_validate_and_replay_a_mission(tmp_path):
    # The three mission CLIs as the README runs them, each in an interpreter of its own (main is tested above).
    def run(module, *args):
        return subprocess.run(
            [sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True, timeout=120, check=False
        )

    out = tmp_path / "m.tlog"
    done = run("missions.export", "--policy", "hover", "--ues", "2", "--uavs", "2", "--slots", "2", "--out", out)
    assert done.returncode == 0, done.stderr
    done = run("missions.validate", out)
    assert done.returncode == 0 and "ok:" in done.stdout, done.stdout + done.stderr
    done = run("missions.replay", out, "--to", "udpout:127.0.0.1:9", "--speed", "1000")
    assert done.returncode == 0, done.stderr
    total = json.loads(out.with_suffix(".json").read_text())["messages"]["total"]
    assert f"sent {total} of {total} frames" in done.stdout
    assert run("missions.validate", tmp_path / "none.tlog").returncode == 2


SMALL_CLI = ["--ues", "2", "--uavs", "2", "--slots", "3", "--no-progress"]


def test_existing_output_is_refused_without_force_and_what_is_written_is_validated(tmp_path, run_main):
    out = tmp_path / "m.tlog"
    first = run_main(export.main, "--policy", "hover", *SMALL_CLI, "--out", out, "--plan-dir", tmp_path / "p")
    assert first.returncode == 0, first.stderr
    assert "validated (missions.validate's checks: " in first.stdout and first.stdout.splitlines()[-2].endswith("ok")
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["validation"]["ok"] and summary["validation"]["violations"] == []
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    again = run_main(export.main, "--policy", "random", *SMALL_CLI, "--out", out, "--plan-dir", tmp_path / "p")
    assert again.returncode == 2
    assert again.stderr.startswith(f"python -m missions.export: error: {out}, {out.with_suffix('.json')}, ")
    assert again.stderr.endswith("already exist: pass --force to replace them, or choose another --out\n")
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before
    forced = run_main(export.main, "--policy", "hover", *SMALL_CLI, "--seed", "3", "--out", out, "--force")
    assert forced.returncode == 0, forced.stderr
    assert json.loads(out.with_suffix(".json").read_text())["seed"] == 3


def test_a_mission_that_fails_validation_exits_3_listing_it_and_is_kept_only_when_asked(tmp_path, run_main):
    # The paper's kinematics (IDEAL) under random commands jump in acceleration at every slot boundary.
    out = tmp_path / "m.tlog"
    argv = ["--policy", "random", "--flight", "ideal", *SMALL_CLI, "--out", out]
    done = run_main(export.main, *argv)
    assert done.returncode == export.EXIT_VIOLATIONS == 3
    assert f"{out}: the mission fails validation with " in done.stderr and "nothing was written" in done.stderr
    assert "UAV 1: jerk " in done.stderr and "> limit 5\n" in done.stderr  # j_max = 5 m/s^3
    assert not any(tmp_path.iterdir())
    kept = run_main(export.main, *argv, "--allow-violations")
    assert kept.returncode == 3
    assert "violation(s), kept (--allow-violations)" in kept.stdout and "UAV 1: jerk " in kept.stderr
    summary = json.loads(out.with_suffix(".json").read_text())
    assert not summary["validation"]["ok"]
    assert {v["quantity"] for v in summary["validation"]["violations"]} == {"jerk"}
    # missions.validate says the same of the kept file
    assert run_main(validate.main, out).returncode == validate.EXIT_VIOLATIONS
