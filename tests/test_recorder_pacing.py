"""The emulator paces like a device: a reader that comes late, or comes back after another hung
up, gets frames at the device's schedule from then on, not the backlog of the time nobody read.

Checked by what the emulator wrote and in which order (its own record of each frame written and
when, against the moment the reader opened the port), not by rates measured on a loaded machine:
the pauses below are the scenario (nobody reads for a while), not waits for something to happen.
"""

from __future__ import annotations

import time

import numpy as np
import serial
from recorder_support import ThreadedRecording, emulator_for, synthetic_session, wait_until

from imulog.recorder.recording import RecordConfig
from imulog.schemas.reader import read_session

SPEEDUP = 5.0
#: Longer than the emulator's RESYNC_LAG_S (1 s): a backlog would be more than its safety net.
NOBODY_READS_S = 1.2


def _read_lines(path: str, lines: int, deadline_s: float = 20.0) -> tuple[float, list[bytes]]:
    """Open ``path`` (pyserial, as the recorder does) and read until ``lines`` complete lines
    have come; return the monotonic time just before the port was opened, and the lines."""
    opened = time.monotonic()
    port = serial.serial_for_url(path, timeout=0.05)
    got = bytearray()
    try:
        while got.count(b"\n") < lines:
            assert time.monotonic() < opened + deadline_s, "the emulator sent nothing"
            got += port.read(4096)
    finally:
        port.close()
    return opened, bytes(got).split(b"\n")[:lines]


def _sequence(line: bytes) -> int:
    """The sample counter of a ``$IMU,<seq>,...`` line."""
    return int(line.split(b",")[1])


def test_a_late_reader_gets_the_device_schedule_not_a_backlog(tmp_path):
    session = synthetic_session(n=60 * 60)  # 12 s at 5x
    emu = emulator_for("imucsv", session, rate=SPEEDUP)
    try:
        time.sleep(NOBODY_READS_S)  # the device is on; nobody has opened the port
        assert emu.sent == []  # nothing is written, nothing is due, until a reader comes
        opened, lines = _read_lines(emu.address, 60)
        # pacing started when the port was opened: frame 0 first, written after the open
        assert emu.sent[0] == 0 and emu.sent_at[0] >= opened
        assert _sequence(lines[0]) == 0
        # that reader hung up; once the emulator has noticed, nobody reads for a while
        wait_until(lambda: not emu.connected.is_set(), 10, "the emulator to notice the hang-up")
        stopped = len(emu.sent)
        time.sleep(NOBODY_READS_S)
        assert len(emu.sent) == stopped  # nothing written while nobody reads
        out = tmp_path / "late.mcap"
        reopened = time.monotonic()
        with ThreadedRecording(
            RecordConfig(output=out, device=emu.address, protocol="imucsv")
        ) as rec:
            wait_until(lambda: rec.recorder.sink.frames >= 250, 20, "a second of frames")
            rec.stop()
        assert rec.error is None, rec.error
    finally:
        emu.stop()
    # the session went on where it stopped: every frame written once, in order, none skipped
    assert emu.sent == list(range(len(emu.sent)))
    assert min(emu.sent_at[stopped:]) >= reopened
    # the pause was bridged by moving the schedule when the reader came back, not by the safety
    # net for a reader that stops reading (which fires only when a backlog builds up)
    assert emu.resyncs == 0
    # what the recorder got is a run of consecutive frames from there on ($IMU: 7 digits)
    got = read_session(out).imu.specific_force
    sf = session.imu.specific_force
    first = int(np.argmin(np.abs(sf - got[0]).max(axis=1)))
    assert first >= stopped - 60  # at most what sat in the pty when the first reader left
    np.testing.assert_allclose(got, sf[first : first + len(got)], rtol=1e-6, atol=1e-12)
