"""The emulator paces like a device: a reader that comes late, or comes back after another hung
up, gets frames at the device's rate from then on, not the backlog of the time nobody read."""

from __future__ import annotations

import time

import numpy as np
import serial
from recorder_support import ThreadedRecording, emulator_for, synthetic_session, wait_until

from imulog.recorder.recording import RecordConfig
from imulog.schemas.reader import read_session

SPEEDUP = 5.0
RATE_HZ = 60.0 * SPEEDUP  # what a reader keeping up receives


def _read_lines(path: str, seconds: float) -> int:
    """Read ``path`` (pyserial, as the recorder does) for ``seconds``; the lines received."""
    port = serial.serial_for_url(path, timeout=0.05)
    lines = 0
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            lines += port.read(4096).count(b"\n")
    finally:
        port.close()
    return lines


def test_a_late_reader_gets_the_device_rate_not_a_backlog(tmp_path):
    emu = emulator_for("imucsv", synthetic_session(n=60 * 60), rate=SPEEDUP)  # 12 s at 5x
    try:
        time.sleep(1.2)  # started, nobody reading yet
        lines = _read_lines(emu.address, 0.6)
        assert lines < 0.6 * RATE_HZ * 1.2  # not the 1.2 s before it opened the port as well
        time.sleep(1.2)  # that reader hung up; nobody reads for a while
        out = tmp_path / "late.mcap"
        with ThreadedRecording(
            RecordConfig(output=out, device=emu.address, protocol="imucsv")
        ) as rec:
            wait_until(lambda: rec.recorder.frames >= 250, 5, "a second of frames")
            rec.stop()
        assert rec.error is None, rec.error
    finally:
        emu.stop()
    received = read_session(out).imu.log_ns  # host receive time of each frame
    rate = (len(received) - 1) / ((received[-1] - received[0]) / 1e9)
    assert 0.8 * RATE_HZ < rate < 1.2 * RATE_HZ, f"{rate:.0f} Hz"
    assert np.max(np.bincount((received - received[0]) // 100_000_000)) < 0.2 * RATE_HZ
    assert emu.max_lag_s < 0.25  # nobody reading is not the reader falling behind
