"""Each IMU protocol end to end: emulator -> real pty (TCP for motionnode) -> recorder -> MCAP,
values equal to what the emulator sent within the protocol's quantisation."""

from __future__ import annotations

import numpy as np
import pytest
from recorder_support import (
    QUANTUM,
    ThreadedRecording,
    assert_values_equal,
    emulator_for,
    synthetic_session,
    wait_stable,
    wait_until,
)

from imulog.recorder.drivers import EMULATED, PROTOCOLS, make_parser
from imulog.recorder.recording import RecordConfig
from imulog.recorder.simulation.emulator import Faults, apply_faults, byte_stream, imu_frames
from imulog.schemas import topics
from imulog.schemas.reader import read_session

SERIAL = tuple(p for p in EMULATED if PROTOCOLS[p].transport == "serial")


@pytest.mark.parametrize("protocol", EMULATED)
def test_protocol_end_to_end(tmp_path, protocol):
    session = synthetic_session(n=240)
    emu = emulator_for(protocol, session, rate=10.0)
    out = tmp_path / f"{protocol}.mcap"
    try:
        with ThreadedRecording(
            RecordConfig(output=out, device=emu.address, protocol=protocol)
        ) as rec:
            wait_until(emu.done.is_set, 10, "the emulator to send everything")
            wait_until(
                lambda: rec.recorder.sink.frames >= len(session.imu), 5, "all frames recorded"
            )
            rec.stop()
    finally:
        emu.stop()
    assert rec.error is None, rec.error
    got = read_session(out, raw_bytes=True)
    assert got.loss is None
    assert len(got.imu) == len(session.imu)
    assert_values_equal(protocol, got.imu.specific_force, session.imu.specific_force, "sf")
    assert_values_equal(protocol, got.imu.angular_rate, session.imu.angular_rate, "ar")
    assert_values_equal(protocol, got.mag.magnetic_field, session.mag.magnetic_field, "mag")
    assert np.all(np.diff(got.imu.stamp_ns) > 0), "stamps must be strictly increasing"
    assert np.all(got.imu.log_ns >= got.imu.stamp_ns - 50_000_000)
    # The raw byte stream is exactly what went down the line (after the protocol's preamble).
    raw = b"".join(got.raw_bytes.data)
    assert raw.endswith(byte_stream(imu_frames(session, protocol)))
    assert set(got.raw_bytes.port) == {emu.address}
    meta = got.metadata
    assert (meta.kind, meta.protocol) == ("drive", protocol)
    snap = rec.result.snapshot
    assert (snap.dropped, snap.rejected) == (0, 0)


@pytest.mark.parametrize("protocol", SERIAL)
def test_corrupted_line(tmp_path, protocol):
    """1 % of the bytes have a bit flipped. The recording holds exactly what the parser makes of
    the bytes on the line (nothing lost or added by the loop); no frame with one flipped bit is
    accepted (a checksum can miss two flips: such frames bound the count); and the parser is back
    in sync within about a frame (the frames hit by no flip are nearly all recorded)."""
    session = synthetic_session(n=600, seed=3)
    faults = Faults(bit_flips=0.01, seed=7)
    clean = imu_frames(session, protocol)
    noisy = apply_faults(clean, faults)
    emu = emulator_for(protocol, session, rate=20.0, faults=faults)
    out = tmp_path / "noisy.mcap"
    try:
        with ThreadedRecording(
            RecordConfig(output=out, device=emu.address, protocol=protocol)
        ) as rec:
            wait_until(emu.done.is_set, 10, "the emulator to send everything")
            wait_stable(
                lambda: (rec.recorder.sink.frames, rec.recorder.queue.q.qsize()),
                3,
                "the recorder to drain the port",
            )
            rec.stop()
    finally:
        emu.stop()
    got = read_session(out)

    offline = make_parser(protocol, {}).feed(byte_stream(noisy), 0)
    offline_sf = np.array([s.specific_force for s in offline if s.specific_force is not None])
    np.testing.assert_array_equal(got.imu.specific_force, offline_sf)

    flipped = np.array(
        [
            bin(int.from_bytes(a, "big") ^ int.from_bytes(b, "big")).count("1")
            for (_, a), (_, b) in zip(clean, noisy, strict=True)
        ]
    )
    intact = int(np.sum(flipped == 0))
    matched, foreign = 0, 0
    sent = session.imu.specific_force
    tol = 3 * QUANTUM[protocol].get("sf", 1e-5 * 20)
    j = 0
    for row in got.imu.specific_force:
        k = j
        while k < len(sent) and np.max(np.abs(sent[k] - row)) > tol:
            k += 1
        if k < len(sent):
            matched, j = matched + 1, k + 1
        else:
            foreign += 1
    assert foreign <= int(np.sum(flipped >= 2)), (foreign, int(np.sum(flipped >= 2)))
    assert matched >= 0.9 * intact, (matched, intact)
    snap = rec.result.snapshot
    assert snap.rejected > 0 and snap.skipped_bytes > 0


def test_topics_of_a_drive_recording(tmp_path):
    """A recording has the design's topics and the session metadata."""
    session = synthetic_session(n=60)
    emu = emulator_for("imucsv", session, rate=10.0)
    out = tmp_path / "t.mcap"
    try:
        with ThreadedRecording(
            RecordConfig(output=out, device=emu.address, protocol="imucsv", rate_hz=60.0)
        ) as rec:
            wait_until(lambda: rec.recorder.sink.frames >= 60, 10, "frames")
            rec.stop()
    finally:
        emu.stop()
    from mcap.reader import make_reader

    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    names = {c.topic for c in summary.channels.values()}
    assert {topics.IMU, topics.MAG, topics.RAW_BYTES} <= names
    got = read_session(out)
    assert got.metadata.rate_hz == 60.0
    assert got.metadata.extra.get("device") == emu.address
