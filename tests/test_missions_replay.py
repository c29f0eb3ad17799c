"""missions.replay: every frame to a loopback receiver in order, its timing scaled, its bound, re-signing."""

import socket
import threading
import time

import numpy as np
import pytest

from missions import replay
from missions.export import ExportConfig, export_mission
from missions.policies import ExportPolicy
from uavflight.mavlink.endpoint import MavEndpoint
from uavflight.mavlink.links import UdpLink
from uavflight.mavlink.signing import SigningConfig
from uavflight.mavlink.tlog import read_tlog


def small_export(tmp, name, **kw):
    cfg = ExportConfig(out=tmp / f"{name}.tlog", policy=ExportPolicy.HOVER, num_ues=2, num_uavs=2, num_slots=3, **kw)
    return export_mission(cfg).tlog


@pytest.fixture(scope="module")
def tlog(tmp_path_factory):
    return small_export(tmp_path_factory.mktemp("replay"), "hover")


class Receiver:
    """A UDP socket on 127.0.0.1 collecting datagrams in a thread until stopped."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.datagrams: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            try:
                self.datagrams.append(self.sock.recv(65535))
            except TimeoutError:
                if self._stop.is_set():
                    return

    def stop(self) -> list[bytes]:
        self._stop.set()
        self._thread.join(timeout=10)
        self.sock.close()
        return self.datagrams


def test_replay_delivers_every_frame_in_order(tlog):
    frames = [bytes(m.get_msgbuf()) for _, m in read_tlog(tlog)]
    receiver = Receiver()
    result = replay.replay_tlog(tlog, f"udpout:127.0.0.1:{receiver.port}", speed=20.0)
    got = receiver.stop()
    assert got == frames  # every frame, byte for byte, one datagram each, in file order
    assert result.complete and result.frames_sent == result.frames_total == len(frames)
    assert result.bytes_sent == sum(map(len, frames)) and sum(result.by_type.values()) == len(frames)
    assert result.log_s == pytest.approx(3.0)


class FakeClock:
    """A clock that only moves when the replay sleeps: timing checked exactly, without waiting."""

    def __init__(self) -> None:
        self.now = 100.0
        self.sleeps: list[float] = []

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


def test_timing_follows_the_record_times_scaled_by_speed(tlog):
    times = sorted({t for t, _ in read_tlog(tlog)})
    fake = FakeClock()
    receiver = Receiver()
    result = replay.replay_tlog(
        tlog, f"udpout:127.0.0.1:{receiver.port}", speed=4.0, clock=fake.clock, sleep=fake.sleep
    )
    receiver.stop()
    due = np.array([(t - times[0]) / 1e6 / 4.0 for t in times])
    ends = np.cumsum(fake.sleeps)  # when each wait ended, since the start
    # every wait ends at an instant's scaled time, and every instant after the first was waited for
    # (up to rounding: a wait that rounding makes zero is skipped, the frame goes out at once)
    assert np.all(np.min(np.abs(ends[:, None] - due[None, 1:]), axis=1) < 1e-9)
    assert np.all(np.min(np.abs(due[1:, None] - ends[None, :]), axis=1) < 1e-9)
    assert result.wall_s == pytest.approx(due[-1]) and result.complete


def test_max_seconds_bounds_the_replay(tlog):
    records = read_tlog(tlog)
    fake = FakeClock()
    receiver = Receiver()
    result = replay.replay_tlog(
        tlog, f"udpout:127.0.0.1:{receiver.port}", speed=1.0, max_seconds=1.5, clock=fake.clock, sleep=fake.sleep
    )
    got = receiver.stop()
    within = [m for t, m in records if t - records[0][0] <= 1_500_000]
    assert not result.complete and result.frames_sent == len(within) == len(got) < len(records)
    assert "stopped at --max-seconds" in result.describe()


def test_resigned_frames_pass_a_keyed_receiver_whose_clock_is_now(tmp_path):
    key = tmp_path / "key.txt"
    key.write_text("replay-passphrase\n")
    signed = small_export(tmp_path, "signed", signing_key_file=key)
    records = read_tlog(signed, signing=SigningConfig.from_key_file(key))
    assert all(m.get_signed() for _, m in records)

    def deliver(**kw):
        with UdpLink() as link:
            receiver = MavEndpoint(link, 255, 191, signing=SigningConfig.from_key_file(key))
            receiver.poll(time.time_ns() // 1000)  # its signing clock at the wall clock, as a live GCS's
            result = replay.replay_tlog(signed, f"udpout:127.0.0.1:{link.local_address[1]}", speed=50.0, **kw)
            got = []
            while link.wait(0.2):
                got += receiver.poll(time.time_ns() // 1000)
            return result, got, receiver.stats

    # as recorded: signatures stamped 2025-01-01, a minute and more behind the receiver: refused
    result, got, stats = deliver()
    assert not result.resigned and got == [] and stats.frames_bad_signature == len(records)
    # re-signed for the target: every frame accepted, the same messages from the same systems
    result, got, stats = deliver(signing=SigningConfig.from_key_file(key))
    assert result.resigned and stats.frames_bad_signature == 0 and stats.frames_unsigned_rejected == 0
    assert [(m.get_srcSystem(), m.get_seq(), m.to_dict()) for m in got] == [
        (m.get_srcSystem(), m.get_seq(), m.to_dict()) for _, m in records
    ]


def test_command_line_prints_what_it_sent_and_refuses_bad_arguments(tlog, tmp_path, capsys):
    receiver = Receiver()
    code = replay.main([str(tlog), "--to", f"udpout:127.0.0.1:{receiver.port}", "--speed", "50"])
    got = receiver.stop()
    out = capsys.readouterr().out
    total = len(read_tlog(tlog))
    assert code == 0 and len(got) == total
    assert f"sent {total} of {total} frames" in out and "SET_POSITION_TARGET_LOCAL_NED 60" in out
    for argv, match in (
        ([str(tlog), "--to", "udp:127.0.0.1:14550"], "expected udpout:HOST:PORT"),
        ([str(tlog), "--to", "udpout:127.0.0.1:99999"], "not in [1, 65535]"),
        ([str(tlog), "--to", "udpout:127.0.0.1:14550", "--speed", "0"], "must be a finite number > 0"),
        ([str(tlog)], "--to"),
    ):
        assert replay.main(argv) == 2
        assert match in capsys.readouterr().err
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"\x00" * 8 + b"not mavlink at all")
    assert replay.main([str(junk), "--to", "udpout:127.0.0.1:9"]) == 2
    assert "is not a MAVLink tlog" in capsys.readouterr().err
    with pytest.raises(ValueError, match="speed"):
        replay.replay_tlog(tlog, "udpout:127.0.0.1:9", speed=float("inf"))
