"""The session sink without threads: items in (IMU chunks, readings, typed annotations, a port lost
and back), the file read back (messages, stamps and log times, the gap event, the raw-byte blocks,
the calibration guide's events)."""

from __future__ import annotations

import numpy as np
import pytest

from imulog.recorder.annotations import parse_annotation
from imulog.recorder.drivers import encode_imucsv
from imulog.recorder.ports import Chunk, PortLost, PortRestored
from imulog.recorder.recording import CalibrationOptions, RecordConfig
from imulog.recorder.references import Reading, encode_rmc
from imulog.recorder.sink import SessionSink
from imulog.schemas import topics
from imulog.schemas.reader import read_session

T0 = 1_700_000_000_000_000_000
RATE = 100.0
PERIOD_NS = 10_000_000
G = 9.81


class Clock:
    """A host clock the test sets (UTC ns)."""

    def __init__(self, now: int = T0) -> None:
        self.now = now

    def __call__(self) -> int:
        return self.now


def imu_chunks(first: int, n: int, sf=(0.0, 0.0, G), port: str = "imu0") -> list[Chunk]:
    """Samples ``first`` .. ``first + n - 1`` at 100 Hz, one ``$IMU`` line per read, each read
    arriving at ``T0 +`` its device time (a constant latency: the stamps are the host times)."""
    return [
        Chunk(
            port,
            T0 + i * PERIOD_NS,
            encode_imucsv(i, i * PERIOD_NS // 1000, sf, (0.01, 0.02, 0.03), (2e-5, 0.0, -4e-5)),
        )
        for i in range(first, first + n)
    ]


def new_sink(tmp_path, clock: Clock, said: list[str], **options) -> SessionSink:
    config = RecordConfig(
        output=tmp_path / "s.mcap",
        device="imu0",
        protocol="imucsv",
        fsync=False,
        rate_hz=RATE,
        **options,
    )
    sink = SessionSink(config, clock=clock, say=said.append)
    sink.open()
    return sink


def test_a_session_fed_by_hand(tmp_path):
    """IMU frames with a port lost and back, an OBD and a GPS reading, a typed speedometer
    reading and a phase key: each on its topic with its stamp and log time; one gap event; the
    raw bytes of each port in blocks that never span the gap."""
    clock, said = Clock(), []
    sink = new_sink(tmp_path, clock, said, gps="gps0")
    before, after = imu_chunks(0, 50), imu_chunks(150, 50)
    lost_ns, open_ns, back_ns = T0 + 500_000_000, T0 + 1_400_000_000, after[0].host_ns
    for chunk in before[:5]:
        sink.handle("imu", chunk)
    assert sink.frames == 0  # batched: nothing written until a batch spans raw_batch_s (0.1 s)
    for chunk in before[5:11]:
        sink.handle("imu", chunk)
    assert sink.frames == 11
    sink.handle("obd", Reading(topics.OBD_SPEED, T0 + 200_000_000, 10.0, 1 / 3.6, "obd", T0 + 2))
    fix_ns = T0 + 250_000_000
    sink.handle("gps", Chunk("gps0", fix_ns + 40_000_000, encode_rmc(12.0, fix_ns)))
    clock.now = T0 + 350_000_000  # Enter pressed 50 ms after the first key
    sink.handle("key", parse_annotation("57", T0 + 300_000_000))
    sink.handle("key", parse_annotation("s", T0 + 360_000_000))
    for chunk in before[11:]:
        sink.handle("imu", chunk)
    sink.handle("imu", PortLost("imu0", lost_ns, "unplugged"))
    sink.handle("imu", PortRestored("imu0", open_ns, lost_ns))
    for chunk in after:
        sink.handle("imu", chunk)
    clock.now = T0 + 3_000_000_000
    sink.finish()
    sink.close()

    got = read_session(tmp_path / "s.mcap", raw_bytes=True)
    want_ns = np.array([c.host_ns for c in before + after], dtype=np.int64)
    np.testing.assert_array_equal(got.imu.stamp_ns, want_ns)
    np.testing.assert_array_equal(got.imu.log_ns, want_ns)
    np.testing.assert_allclose(got.imu.specific_force, [[0.0, 0.0, G]] * 100)
    np.testing.assert_allclose(got.imu.angular_rate, [[0.01, 0.02, 0.03]] * 100)
    np.testing.assert_allclose(got.mag.magnetic_field, [[2e-5, 0.0, -4e-5]] * 100)
    assert sink.frames == sink.mag_frames == 100 and sink.incomplete == 0
    assert sink.imu_gaps == (1, 100)  # samples 50 .. 149 never came

    obd = got.speed[topics.OBD_SPEED]
    assert (obd.stamp_ns.tolist(), obd.log_ns.tolist()) == ([T0 + 200_000_000], [T0 + 2])
    assert (obd.speed.tolist(), list(obd.source)) == ([10.0], ["obd"])
    gps = got.speed[topics.GPS_SPEED]
    assert gps.stamp_ns.tolist() == [fix_ns] and gps.log_ns.tolist() == [fix_ns + 40_000_000]
    assert gps.speed == pytest.approx([12.0], abs=0.001) and list(gps.source) == ["gps"]
    typed = got.speed[topics.SPEEDOMETER]
    assert typed.stamp_ns.tolist() == [T0 + 300_000_000]  # the first key
    assert typed.log_ns.tolist() == [T0 + 350_000_000]  # when it was written
    assert typed.speed == pytest.approx([57 / 3.6]) and list(typed.source) == ["keyboard"]
    assert sink.last_speed == (57 / 3.6, "keyboard")

    ev = got.events
    assert list(zip(ev.kind, ev.label, ev.text, strict=True)) == [
        ("phase", "static", ""),
        ("gap", "disconnect", "port=imu0 gap=1.000 s"),
    ]
    assert ev.stamp_ns.tolist() == [T0 + 360_000_000, lost_ns]
    assert ev.log_ns.tolist() == [T0 + 350_000_000, back_ns]
    assert sink.gaps == [("imu0", lost_ns, back_ns)] and sink.lost == {}

    raw = got.raw_bytes
    for port, fed in (("imu0", before + after), ("gps0", None)):
        mine = [i for i, p in enumerate(raw.port) if p == port]
        if fed is not None:
            assert b"".join(raw.data[i] for i in mine) == b"".join(c.data for c in fed)
        assert all(raw.stamp_ns[i] <= raw.log_ns[i] for i in mine)
    spans = [(raw.stamp_ns[i], raw.log_ns[i]) for i, p in enumerate(raw.port) if p == "imu0"]
    assert not any(a <= lost_ns < b for a, b in spans)  # a block ends where the port was lost
    assert raw.data[list(raw.port).index("gps0")] == encode_rmc(12.0, fix_ns)

    assert said == [
        "  22:13:20 speedometer 57 km/h",
        "  22:13:20 phase static",
        "! imu0 lost (unplugged); reconnecting",
        "  imu0 open again",
        "  imu0 back after 1.0 s (gap marked in /events)",
    ]


def test_a_port_not_back_and_reads_dropped_are_marked_at_the_end(tmp_path):
    """A GPS lost and never back: a gap event from its loss to the end; reads the queue dropped:
    an overflow event at the end."""
    clock, said = Clock(), []
    sink = new_sink(tmp_path, clock, said, gps="gps0")
    for chunk in imu_chunks(0, 30):
        sink.handle("imu", chunk)
    sink.handle("gps", PortLost("gps0", T0 + 100_000_000, "gone"))
    clock.now = T0 + 2_600_000_000
    sink.finish(dropped_reads=3)
    sink.close()
    ev = read_session(tmp_path / "s.mcap").events
    assert list(zip(ev.kind, ev.label, ev.text, strict=True)) == [
        ("gap", "disconnect", "port=gps0 gap=2.500 s (not back before the end)"),
        ("gap", "overflow", "3 reads dropped: the writer fell behind"),
    ]
    assert ev.stamp_ns.tolist() == [T0 + 100_000_000, clock.now]
    assert ev.log_ns.tolist() == [clock.now, clock.now]
    assert sink.gaps == [("gps0", T0 + 100_000_000, clock.now)]


def test_readings_and_events_follow_the_device_clock(tmp_path):
    """``--clock device`` with a device clock that runs 4 times the host's (an emulator at 4x):
    a typed phase key, an OBD reading and a gap are put on the samples' clock (the last sample's
    stamp plus the host time since it came), not at their host time."""
    clock, said = Clock(), []
    sink = new_sink(tmp_path, clock, said, device_clock=True)
    fast = [Chunk(c.port, T0 + (c.host_ns - T0) // 4, c.data) for c in imu_chunks(0, 40)]
    for chunk in fast:
        sink.handle("imu", chunk)
    last_stamp, last_host = T0 + 39 * PERIOD_NS, fast[-1].host_ns
    typed_ns = last_host + 1_000_000
    sink.handle("key", parse_annotation("c", typed_ns))
    sink.handle("obd", Reading(topics.OBD_SPEED, typed_ns, 5.0, 1 / 3.6, "obd", typed_ns))
    sink.finish()
    sink.close()
    got = read_session(tmp_path / "s.mcap")
    assert sink.clock_used == "device"
    assert got.imu.stamp_ns[-1] == last_stamp
    on_samples = last_stamp + (typed_ns - last_host)
    assert got.events.stamp_ns.tolist() == [on_samples]
    assert got.speed[topics.OBD_SPEED].stamp_ns.tolist() == [on_samples]
    assert said[0].startswith("  --clock device: stamps are the device's time")


def test_the_calibration_guide_marks_each_hold_and_asks_to_stop(tmp_path):
    """``--calibration`` with one round of 1 s holds: a ``position`` event at the start and a
    ``moving`` event at the end of each of the six holds, and a stop request when done."""
    clock, said, stops = Clock(), [], []
    config = RecordConfig(
        output=tmp_path / "c.mcap",
        device="imu0",
        protocol="imucsv",
        fsync=False,
        calibration=CalibrationOptions(repetitions=1, hold_s=1.0, window_s=0.5),
    )
    sink = SessionSink(config, clock=clock, say=said.append, request_stop=stops.append)
    sink.open()
    axes = np.vstack([np.eye(3), -np.eye(3)])[[0, 3, 1, 4, 2, 5]] * G  # x_up, x_down, y_up, ...
    for k, sf in enumerate(axes):
        for chunk in imu_chunks(k * 200, 200, sf=tuple(sf)):
            sink.handle("imu", chunk)
    sink.finish()
    sink.close()
    got = read_session(tmp_path / "c.mcap")
    assert got.metadata.kind == "calibration"
    labels = [lab for kind, lab in zip(got.events.kind, got.events.label, strict=True)]
    assert set(got.events.kind) == {"position"}
    assert labels == [
        lab
        for pos in ("x_up", "x_down", "y_up", "y_down", "z_up", "z_down")
        for lab in (pos, "moving")
    ]
    assert set(got.events.text) == {"rep=1"}
    assert stops and set(stops) == {"calibration complete"}  # asked again each batch after
    assert said[-1] == "calibration complete: all positions held"
