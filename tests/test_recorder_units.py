"""The recorder's pure parts: keyboard annotations, stamps, the status line, the calibration guide,
the emulator's frames and faults."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from imulog.recorder import drivers
from imulog.recorder.annotations import EventMark, LineEditor, parse_annotation
from imulog.recorder.calibration_guide import CalibrationGuide, GuideEvent, GuideMessage
from imulog.recorder.drivers.base import ImuSample
from imulog.recorder.ports import open_port, port_url
from imulog.recorder.references import Reading
from imulog.recorder.simulation.emulator import (
    Faults,
    apply_faults,
    byte_stream,
    imu_frames,
    parse_speedup,
)
from imulog.recorder.stamping import Stamper
from imulog.recorder.status import Snapshot, format_status
from imulog.schemas import topics
from imulog.schemas.errors import DeviceError, InputError
from imulog.schemas.events import POSITIONS
from imulog.schemas.session import ImuFrames, Session, SessionMetadata

G = 9.81


# --- annotations ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "line, expected",
    [
        ("57", Reading(topics.SPEEDOMETER, 5, 57 / 3.6, 1 / 3.6, "keyboard", 5)),
        ("  80.5 ", Reading(topics.SPEEDOMETER, 5, 80.5 / 3.6, 1 / 3.6, "keyboard", 5)),
        ("o 12345.6", Reading(topics.ODOMETER, 5, 12_345_600.0, 100.0, "keyboard", 5)),
        ("O 12345,6", Reading(topics.ODOMETER, 5, 12_345_600.0, 100.0, "keyboard", 5)),
        ("m left the motorway", EventMark(5, "note", "", "left the motorway")),
        ("s", EventMark(5, "phase", "static")),
        ("A", EventMark(5, "phase", "accelerate")),
        ("c", EventMark(5, "phase", "cruise")),
        ("b", EventMark(5, "phase", "brake")),
    ],
)
def test_parse_annotation(line, expected):
    got = parse_annotation(line, 5)
    assert type(got) is type(expected)
    for name, value in vars(expected).items():
        assert getattr(got, name) == (pytest.approx(value) if isinstance(value, float) else value)


def test_parse_annotation_units():
    assert parse_annotation("36", 0).value == pytest.approx(10.0)  # 36 km/h = 10 m/s
    assert parse_annotation("36", 0).resolution == pytest.approx(1 / 3.6)
    assert parse_annotation("o 1.5", 0).value == pytest.approx(1500.0)
    assert parse_annotation("36", 0).describe() == "speedometer 36 km/h"
    assert parse_annotation("o 1.5", 0).describe() == "odometer 1.5 km"
    assert parse_annotation("   ", 0) is None


@pytest.mark.parametrize("line", ["x", "o", "o abc", "m", "-5", "57 60", "nan", "o inf"])
def test_parse_annotation_rejects(line):
    with pytest.raises(InputError):
        parse_annotation(line, 0)


def test_line_editor_stamps_at_first_key_and_phase_keys_act_at_once():
    ed = LineEditor()
    assert list(ed.feed("5", 100)) == []
    assert list(ed.feed("7", 200)) == []
    assert ed.buffer == "57"
    assert list(ed.feed("\r", 300)) == [("57", 100)]
    assert list(ed.feed("s", 400)) == [("s", 400)]
    assert list(ed.feed("m sun\x7f\x7fea\r", 500)) == [("m sea", 500)]
    assert list(ed.feed("12\x15", 600)) == [] and ed.buffer == ""
    lines = LineEditor(immediate_keys=False)
    assert list(lines.feed("s\n", 700)) == [("s", 700)]


# --- stamps -----------------------------------------------------------------------------------------


def _sample(host, dev=None, seq=None):
    return ImuSample(host, (0.0, 0.0, G), (0.0, 0.0, 0.0), None, seq=seq, device_time_ns=dev)


def test_stamper_device_clock_with_jittery_host():
    """Device clock exact at 100 Hz, host arrival late by 2-20 ms: the stamps keep the device's
    spacing, sit at the least-delayed arrival, and count a gap of 3 missing samples."""
    rng = np.random.default_rng(0)
    st = Stamper()
    period = 10_000_000
    dev = np.arange(300) * period
    dev = np.delete(dev, [100, 101, 102])
    host = 5_000_000_000 + dev + rng.uniform(2e6, 20e6, len(dev)).astype(np.int64)
    host[7] = 5_000_000_000 + dev[7] + 2_000_000  # the least delayed
    stamps = np.array(
        [st.stamp_batch([_sample(int(h), int(d))])[0] for h, d in zip(host, dev, strict=True)]
    )
    spacing = np.diff(stamps)
    assert np.all(spacing > 0)
    assert np.median(np.abs(spacing - np.diff(dev))) < 100_000  # within 0.1 ms of the device
    assert np.all(stamps <= host)
    assert np.all(host - stamps < 25_000_000)
    assert st.dropped == 3


def test_stamper_without_device_clock_spreads_a_batch():
    st = Stamper(rate_hz=100.0)
    stamps = st.stamp_batch([_sample(1_000_000_000)] * 4)
    assert stamps == [970_000_000, 980_000_000, 990_000_000, 1_000_000_000]
    later = st.stamp_batch([_sample(995_000_000)])  # an earlier host stamp: still monotonic
    assert later[0] == 1_000_000_001


def test_stamper_resyncs_on_device_reset():
    st = Stamper()
    a = st.stamp_batch([_sample(10_000_000_000, 5_000_000_000)])[0]
    b = st.stamp_batch([_sample(10_010_000_000, 1_000)])[0]  # device clock restarted
    assert st.resyncs == 1 and b > a


# --- status -----------------------------------------------------------------------------------------


def test_status_line_has_every_field():
    line = format_status(
        Snapshot(
            elapsed_s=3725,
            rate_hz=59.94,
            frames=1234,
            dropped=2,
            rejected=3,
            file_bytes=2_500_000,
            last_speed_mps=50 / 3.6,
            last_speed_source="obd",
            typing="5",
        )
    )
    for part in (
        "1:02:05",
        "59.9 Hz",
        "1234 frames",
        "2 dropped",
        "3 rejected",
        "50 km/h (obd)",
        "2.5 MB",
        "> 5",
    ):
        assert part in line


# --- calibration guide ----------------------------------------------------------------------------


def _hold(position, seconds, rate=50, noise=0.01, rng=None, g=G):
    rng = rng or np.random.default_rng(0)
    axis, sign = "xyz".index(position[0]), 1.0 if position.endswith("up") else -1.0
    f = np.zeros((int(seconds * rate), 3))
    f[:, axis] = sign * g
    return f + rng.normal(0, noise, f.shape)


def _turn(seconds, rate=50, rng=None):
    rng = rng or np.random.default_rng(1)
    return rng.normal(0, 3.0, (int(seconds * rate), 3)) + G / np.sqrt(3)


def _run_guide(guide, blocks, rate=50):
    out, t = [], (guide.last_ns + int(1e9 / rate) if guide.last_ns else 0)
    for block in blocks:
        stamps = t + (np.arange(len(block)) * 1e9 / rate).astype(np.int64)
        t = int(stamps[-1]) + int(1e9 / rate)
        out += guide.update(stamps, block)
    return out


def test_guide_walks_six_positions_and_marks_each_hold():
    guide = CalibrationGuide(repetitions=2, hold_s=3.0)
    blocks = []
    for _ in range(2):
        for pos in POSITIONS:
            blocks += [_turn(1.0), _hold(pos, 5.0)]
    out = _run_guide(guide, blocks)
    events = [(o.label, o.text) for o in out if isinstance(o, GuideEvent)]
    expected = []
    for rep in (1, 2):
        for pos in POSITIONS:
            expected += [(pos, f"rep={rep}"), ("moving", f"rep={rep}")]
    assert events == expected
    assert guide.done
    for _rep, _pos, start, end in guide.completed:
        assert (end - start) / 1e9 == pytest.approx(3.0, abs=0.05)
    assert any("complete" in o.text for o in out if isinstance(o, GuideMessage))


def test_guide_waits_for_the_asked_orientation_and_warns_when_moved():
    guide = CalibrationGuide(repetitions=1, hold_s=3.0, nag_s=1.0)
    out = _run_guide(guide, [_hold("z_up", 3.0)])  # still, but x_up was asked
    assert not any(isinstance(o, GuideEvent) for o in out)
    assert any(
        o.warning and "+Z axis pointing up" in o.text for o in out if isinstance(o, GuideMessage)
    )
    out = _run_guide(guide, [_hold("x_up", 2.5), _turn(0.5), _hold("x_up", 4.5)])
    events = [(o.label, o.text) for o in out if isinstance(o, GuideEvent)]
    assert events == [
        ("x_up", "rep=1"),
        ("moving", "rep=1 interrupted"),
        ("x_up", "rep=1"),
        ("moving", "rep=1"),
    ]
    assert guide.interruptions == 1
    assert guide.current == (1, "x_down")


# --- emulator (pure) --------------------------------------------------------------------------------


def _session(n=20):
    t = 1_000_000_000 + np.arange(n) * 10_000_000
    rng = np.random.default_rng(2)
    return Session(
        SessionMetadata(), ImuFrames(t, rng.normal(0, 5, (n, 3)), rng.normal(0, 1, (n, 3)))
    )


@pytest.mark.parametrize("protocol", drivers.EMULATED)
def test_imu_frames_parse_back(protocol):
    session = _session()
    frames = imu_frames(session, protocol)
    assert [t for t, _ in frames] == [i * 10_000_000 for i in range(20)]
    stream = drivers.PROTOCOLS[protocol].preamble + byte_stream(frames)
    samples = drivers.make_parser(protocol).feed(stream, 0)
    assert len(samples) == 20
    got = np.array([s.specific_force for s in samples])
    np.testing.assert_allclose(got, session.imu.specific_force, atol=0.003)


def test_faults_are_reproducible_and_do_what_they_say():
    frames = imu_frames(_session(200), "imucsv")
    clean = byte_stream(frames)
    a = byte_stream(apply_faults(frames, Faults(bit_flips=0.01, seed=1)))
    assert a == byte_stream(apply_faults(frames, Faults(bit_flips=0.01, seed=1)))
    assert len(a) == len(clean)
    flipped = sum(bin(x ^ y).count("1") for x, y in zip(a, clean, strict=True))
    assert 0.5 * 0.01 * len(clean) < flipped < 1.5 * 0.01 * len(clean)
    dropped = byte_stream(apply_faults(frames, Faults(drop_bytes=0.05, seed=1)))
    assert 0.9 * 0.95 * len(clean) < len(dropped) < len(clean)
    garbage = byte_stream(apply_faults(frames, Faults(garbage=0.5, seed=1)))
    assert len(garbage) > len(clean)
    with pytest.raises(ValueError):
        Faults(bit_flips=2.0)


def test_speedup_and_port_urls():
    assert parse_speedup("10x") == 10.0 and parse_speedup("0.5") == 0.5
    assert parse_speedup("max") == float("inf")
    for bad in ("-1x", "0", "fast", "infx", ""):
        with pytest.raises(ValueError, match=f"expected e.g. 10x or max, got {bad!r}"):
            parse_speedup(bad)
    assert port_url("localhost:32078") == "socket://localhost:32078"
    assert port_url("/dev/ttyUSB0") == "/dev/ttyUSB0"
    assert port_url("loop://") == "loop://"


def test_port_errors_say_what_is_wrong_once(tmp_path):
    """pyserial's messages repeat the path and the OS error; the reason is said once."""
    plain = tmp_path / "notes.txt"
    plain.write_text("not a tty")
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    listener.close()  # nothing listens there now
    cases = {
        str(tmp_path / "ttyNOPE"): "no such device",
        str(plain): "not a serial port",
        str(tmp_path): "is a folder, not a serial port",
        f"127.0.0.1:{port}": "connection refused",
        "nope://x": "invalid URL, protocol 'nope' not known",
    }
    for spec, reason in cases.items():
        with pytest.raises(DeviceError) as err:
            open_port(spec, label="--device")
        assert str(err.value) == f"--device {spec}: cannot open: {reason}"
