"""MAVLink 2 signing: a keyed simulated vehicle flies signed setpoints and refuses (and counts) unsigned or
wrongly signed ones; a signed export verifies with its key only."""

import json

import numpy as np
import pytest

from missions import export, validate
from missions.export import ExportConfig, export_mission
from missions.policies import ExportPolicy
from uavflight.energy import RotorcraftPowerParams
from uavflight.fleet.config import DEFAULT_START_TIME_US
from uavflight.frames import GeoHome
from uavflight.mavlink.endpoint import MavEndpoint
from uavflight.mavlink.links import MemoryPipe
from uavflight.mavlink.messages import setpoint_local_ned
from uavflight.mavlink.signing import SigningConfig
from uavflight.mavlink.tlog import read_tlog
from uavflight.vehicle.battery import BatteryParams
from uavflight.vehicle.dynamics import FlightRecord
from uavflight.vehicle.multirotor import SimulatedMultirotors
from uavflight.vehicle.params import MultirotorParams
from uavflight.vehicle.wind import WindParams

START_NED = np.array([[500.0, 500.0, -200.0]])
TARGET_NED = [540.0, 500.0, -200.0]  # 40 m north of the start


def fly(sender_signing, vehicle_signing, seconds=4.0):
    """One keyed (or not) vehicle sent the same 10 Hz position setpoint; returns (vehicle, north moved)."""
    pipe = MemoryPipe()
    ground = MavEndpoint(pipe.ground, 255, 190, signing=sender_signing)
    params = MultirotorParams()
    vehicle = SimulatedMultirotors(
        [pipe.vehicle],
        [1],
        params=params,
        wind=WindParams(),
        battery=BatteryParams(),
        power=RotorcraftPowerParams(),
        home=GeoHome(),
        boot_time_us=DEFAULT_START_TIME_US,
        seed=np.random.SeedSequence(0),
        signing=vehicle_signing,
    )
    vehicle.reset(START_NED)
    steps_per_setpoint = round(params.physics_rate_hz / 10)
    record = FlightRecord(1, steps_per_setpoint + 1)
    for k in range(round(seconds * 10)):
        t_us = DEFAULT_START_TIME_US + 100_000 * k
        ground.send(setpoint_local_ned(1, k * 100, TARGET_NED, [0, 0, 0], [0, 0, 0]), t_us)
        vehicle.receive(t_us)
        record.clear()
        vehicle.dynamics.record_state(record)
        vehicle.advance(steps_per_setpoint, record)
    return vehicle, float(vehicle.dynamics.pos_ned_m[0, 0] - START_NED[0, 0])


KEY = SigningConfig.from_passphrase("vehicle-key")
OTHER = SigningConfig.from_passphrase("another-key")


def test_signed_setpoints_fly():
    vehicle, moved = fly(KEY, KEY)
    assert vehicle.counts.setpoints_accepted[0] == 40
    assert vehicle.endpoints[0].stats.frames_unsigned_rejected == 0
    assert moved > 10.0  # on its way to the target 40 m north (17 m in 4 s)


@pytest.mark.parametrize(("sender", "counter"), [(None, "frames_unsigned_rejected"), (OTHER, "frames_bad_signature")])
def test_unsigned_and_wrongly_signed_setpoints_are_refused_and_counted(sender, counter):
    vehicle, moved = fly(sender, KEY)
    stats = vehicle.endpoints[0].stats
    assert vehicle.counts.setpoints_accepted[0] == 0 and getattr(stats, counter) == 40 and stats.frames_ok == 0
    assert abs(moved) < 1.0  # it held its start: none of the setpoints was flown


def test_a_signed_export_verifies_with_its_key_only(tmp_path, capsys):
    key, other = tmp_path / "key.txt", tmp_path / "other.txt"
    key.write_text("mission-passphrase\n")
    other.write_text("not-the-passphrase\n")
    result = export_mission(
        ExportConfig(
            out=tmp_path / "signed.tlog",
            policy=ExportPolicy.HEURISTIC,
            num_ues=3,
            num_uavs=2,
            num_slots=3,
            signing_key_file=key,
        )
    )
    s = result.summary
    assert s["signed"] is True
    assert s["link_counts"]["setpoints_accepted"] == [30, 30]  # the keyed vehicles flew every signed setpoint
    assert s["link_counts"]["uplink_unsigned_rejected"] == [0, 0]
    records = read_tlog(result.tlog, signing=SigningConfig.from_key_file(key))
    assert records and all(m.get_signed() for _, m in records)
    assert validate.main([str(result.tlog), "--signing-key", str(key)]) == 0
    capsys.readouterr()
    assert validate.main([str(result.tlog), "--signing-key", str(other), "--json"]) == 2
    assert "signature check failed" in json.loads(capsys.readouterr().out)["error"]
    assert (
        export.main(
            [
                "--policy",
                "hover",
                "--slots",
                "1",
                "--signing-key",
                str(tmp_path / "absent.txt"),
                "--out",
                str(tmp_path / "x.tlog"),
            ]
        )
        == 2
    )
    assert "absent.txt" in capsys.readouterr().err and not (tmp_path / "x.tlog").exists()
