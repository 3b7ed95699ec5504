"""``imulog reparse``: the IMU frames parsed again from ``/imu/raw_bytes``, through the real
parsers, on a built session (the wrong ``--protocol``: raw bytes only) and on a real recording."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from recorder_support import (
    START_NS,
    ThreadedRecording,
    assert_values_equal,
    emulator_for,
    synthetic_session,
    wait_until,
)

from imulog.cli.reparse import reparse as reparse_command
from imulog.recorder import drivers
from imulog.recorder.offline.reparse import reparse, reparse_session
from imulog.recorder.recording import RecordConfig
from imulog.recorder.simulation.emulator import Emulator, byte_stream, imu_frames
from imulog.schemas import topics
from imulog.schemas.errors import InputError, SessionFileError
from imulog.schemas.reader import read_session
from imulog.schemas.session import (
    Events,
    ImuFrames,
    RawByteBlocks,
    Session,
    SessionMetadata,
    SpeedReadings,
)
from imulog.schemas.writer import write_session

PORT = "/dev/ttyUSB0"
GPS = "/dev/ttyACM0"


def raw_only_session(protocol: str, truth: Session, block: int = 97) -> Session:
    """What ``imulog record --protocol <wrong>`` leaves: the metadata, a speed reading, events and
    the raw bytes of the IMU port (``truth`` in ``protocol``, cut into ``block``-byte reads every
    10 ms) and of a GPS port; no IMU frames."""
    stream = drivers.PROTOCOLS[protocol].preamble + byte_stream(imu_frames(truth, protocol))
    blocks = [stream[i : i + block] for i in range(0, len(stream), block)]
    stamps = START_NS + 10_000_000 * np.arange(1, len(blocks) + 1)
    gps = b"$GPRMC,not,parsed,here*00\r\n"
    return Session(
        SessionMetadata(
            protocol="vectornav",
            sensor="vectornav",
            rate_hz=60.0,
            notes="drive 3",
            extra={"device": PORT},
        ),
        ImuFrames.empty(),
        speed={topics.SPEEDOMETER: SpeedReadings([START_NS + 5], [13.9], [0.5], ["typed"])},
        events=Events([START_NS + 7], ["phase"], ["static"], [""]),
        raw_bytes=RawByteBlocks(
            np.concatenate([[START_NS + 3], stamps]),
            [GPS] + [PORT] * len(blocks),
            [gps, *blocks],
        ),
    )


def test_read_session_without_imu_frames(tmp_path):
    path = tmp_path / "raw.mcap"
    write_session(path, raw_only_session("imucsv", synthetic_session(n=10)))
    with pytest.raises(SessionFileError, match="no /imu/data_raw"):
        read_session(path, raw_bytes=True)
    got = read_session(path, raw_bytes=True, require_imu=False)
    assert len(got.imu) == 0 and len(got.raw_bytes) > 1


@pytest.mark.parametrize("protocol", drivers.EMULATED)
def test_reparse_raw_only_session(tmp_path, protocol):
    truth = synthetic_session(n=120)
    source, out = tmp_path / "wrong.mcap", tmp_path / "right.mcap"
    original = raw_only_session(protocol, truth)
    write_session(source, original)
    result = reparse(source, out, protocol)
    got = read_session(out, raw_bytes=True)
    assert (result.port, result.frames, result.replaced) == (PORT, len(truth.imu), 0)
    assert len(got.imu) == len(truth.imu)
    assert_values_equal(protocol, got.imu.specific_force, truth.imu.specific_force, "sf")
    assert_values_equal(protocol, got.imu.angular_rate, truth.imu.angular_rate, "ar")
    assert_values_equal(protocol, got.mag.magnetic_field, truth.mag.magnetic_field, "mag")
    assert np.all(np.diff(got.imu.stamp_ns) > 0)
    assert set(np.unique(got.imu.log_ns)) <= set(original.raw_bytes.stamp_ns.tolist())
    # Everything else unchanged.
    assert got.raw_bytes.data == original.raw_bytes.data
    np.testing.assert_array_equal(got.raw_bytes.stamp_ns, original.raw_bytes.stamp_ns)
    assert list(got.raw_bytes.port) == list(original.raw_bytes.port)
    speed = got.speed[topics.SPEEDOMETER]
    assert (speed.stamp_ns.tolist(), speed.speed.tolist()) == ([START_NS + 5], [13.9])
    assert (list(got.events.kind), list(got.events.label)) == (["phase"], ["static"])
    meta = got.metadata
    assert (meta.protocol, meta.sensor, meta.rate_hz) == (protocol, protocol, 60.0)
    assert meta.notes.startswith("drive 3; reparsed from /imu/raw_bytes of /dev/ttyUSB0")
    assert "(recorded as vectornav)" in meta.notes or protocol == "vectornav"
    assert meta.extra["device"] == PORT


def test_reparse_recording_is_exact(tmp_path):
    """A real recording (pty, imucsv) read again with the same parser: the same frames, stamps
    and receive times, bit for bit (one raw block per read: ``raw_batch_s=0``)."""
    session = synthetic_session(n=240)
    emu = emulator_for("imucsv", session, rate=10.0)
    rec_path, out = tmp_path / "drive.mcap", tmp_path / "again.mcap"
    try:
        config = RecordConfig(
            output=rec_path, device=emu.address, protocol="imucsv", raw_batch_s=0.0, fsync=False
        )
        with ThreadedRecording(config) as rec:
            wait_until(emu.done.is_set, 10, "the emulator to send everything")
            wait_until(
                lambda: rec.recorder.sink.frames >= len(session.imu), 5, "all frames recorded"
            )
            rec.stop()
    finally:
        emu.stop()
    assert rec.error is None, rec.error
    recorded = read_session(rec_path, raw_bytes=True)
    result = CliRunner().invoke(
        reparse_command, [str(rec_path), "--protocol", "imucsv", "-o", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert f"wrote {out}: 240 IMU frames" in result.output
    got = read_session(out, raw_bytes=True)
    assert len(got.imu) == len(recorded.imu) == 240
    for name in ("stamp_ns", "log_ns", "specific_force", "angular_rate"):
        np.testing.assert_array_equal(getattr(got.imu, name), getattr(recorded.imu, name))
    for name in ("stamp_ns", "log_ns", "magnetic_field"):
        np.testing.assert_array_equal(getattr(got.mag, name), getattr(recorded.mag, name))
    assert got.raw_bytes.data == recorded.raw_bytes.data
    assert got.metadata.protocol == "imucsv"


def _run(*args: str):
    return CliRunner().invoke(reparse_command, list(args))


def test_error_no_raw_bytes(tmp_path):
    path, out = tmp_path / "plain.mcap", tmp_path / "out.mcap"
    write_session(path, synthetic_session(n=10))
    result = _run(str(path), "--protocol", "imucsv", "-o", str(out))
    assert result.exit_code == 2
    assert (
        result.output == f"imulog: error: {path}: no /imu/raw_bytes messages: nothing to re-read\n"
    )
    assert not out.exists()


def test_error_wrong_protocol(tmp_path):
    path, out = tmp_path / "raw.mcap", tmp_path / "out.mcap"
    write_session(path, raw_only_session("witmotion", synthetic_session(n=30)))
    result = _run(str(path), "--protocol", "imucsv", "-o", str(out))
    assert result.exit_code == 2
    assert result.output.startswith("imulog: error: --protocol: no imucsv frames in ")
    assert result.output.endswith(f" bytes from {PORT}: wrong --protocol?\n")
    assert result.output.count("\n") == 1
    assert not out.exists()


def test_error_output_exists(tmp_path):
    path, out = tmp_path / "raw.mcap", tmp_path / "out.mcap"
    write_session(path, raw_only_session("imucsv", synthetic_session(n=30)))
    out.write_bytes(b"keep")
    result = _run(str(path), "--protocol", "imucsv", "-o", str(out))
    assert result.exit_code == 2
    assert result.output == f"imulog: error: {out}: exists; choose another name or pass --force\n"
    assert out.read_bytes() == b"keep"
    assert _run(str(path), "--protocol", "imucsv", "-o", str(out), "--force").exit_code == 0
    assert len(read_session(out).imu) == 30
    result = _run(str(path), "--protocol", "imucsv", "-o", str(path), "--force")
    assert result.exit_code == 2 and "must not overwrite the input" in result.output


def test_port_choice(tmp_path):
    session = raw_only_session("imucsv", synthetic_session(n=30))
    with pytest.raises(InputError, match="no raw bytes from '/dev/nope'"):
        reparse_session(session, "imucsv", port="/dev/nope")
    session.metadata.extra.clear()
    with pytest.raises(InputError, match="several ports"):
        reparse_session(session, "imucsv")
    _new, result = reparse_session(session, "imucsv", port=PORT)
    assert result.frames == 30


def test_reparse_of_batched_reads_gives_the_recorded_stamps(tmp_path):
    """The recorder's default ``raw_batch_s`` puts several reads in one raw block. A WitMotion
    stream (host stamps, no device time) at 8x, four frames left out: reparse with the same
    parser takes each frame's read from the recorded log times and stamps as the recorder did,
    bit for bit, so the gaps are the recorder's."""
    session = synthetic_session(n=60 * 40, seed=5)
    frames = [
        f
        for i, f in enumerate(imu_frames(session, "witmotion"))
        if i not in (300, 1500, 1501, 1502)
    ]
    emu = Emulator(frames, transport="pty", rate=8.0)
    emu.start_serving()
    path = tmp_path / "drive.mcap"
    try:
        config = RecordConfig(output=path, device=emu.address, protocol="witmotion", fsync=False)
        with ThreadedRecording(config) as rec:
            wait_until(emu.done.is_set, 30, "the emulator to send every frame")
            wait_until(lambda: rec.recorder.sink.frames >= len(session.imu) - 4, 10, "all frames")
            rec.stop()
    finally:
        emu.stop()
    assert rec.error is None, rec.error
    recorded = read_session(path, raw_bytes=True)
    assert np.median(np.diff(recorded.raw_bytes.stamp_ns)) >= 50e6  # blocks of several reads
    again, result = reparse_session(recorded, "witmotion")
    for name in ("stamp_ns", "log_ns", "specific_force", "angular_rate"):
        np.testing.assert_array_equal(getattr(again.imu, name), getattr(recorded.imu, name))
    assert result.imu_gaps == result.input_gaps == (2, 4)
