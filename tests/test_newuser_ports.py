"""Issue 13, item 1: serial ports are opened exclusively. A second reader of the port the recorder
has open (another ``imulog record``) is refused with one line naming the port, and the first
recording keeps every frame, without a disconnect. Real pseudo-terminals, the emulator on the
other end."""

from __future__ import annotations

import os
import signal
import subprocess

import numpy as np
import pytest
from recorder_support import (
    emulator_for,
    imulog_command,
    recording_started,
    spawn_recorder,
    synthetic_session,
    wait_until,
)

from imulog.recorder.ports import open_port
from imulog.schemas.errors import DeviceError
from imulog.schemas.reader import read_session


def test_a_port_open_here_is_refused_to_a_second_open_naming_it():
    """Two opens of one pty slave: the second is a DeviceError that says the port is busy."""
    master, slave = os.openpty()
    name = os.ttyname(slave)
    os.close(slave)
    first = open_port(name, label="--device")
    try:
        with pytest.raises(DeviceError) as err:
            open_port(name, label="--device")
        assert str(err.value).startswith(f"--device {name}: cannot open: busy: another program")
    finally:
        first.close()
    again = open_port(name, label="--device")  # closed: free again
    again.close()
    os.close(master)


def test_second_record_on_the_same_port_stops_with_one_line_and_steals_nothing(tmp_path):
    """``imulog record`` while another records the same port: exit 2, one line naming the port
    and saying it is busy; the first recording holds consecutive frames of the stream, no gap
    event and no 'lost' message."""
    session = synthetic_session(n=60 * 60, seed=3)  # 60 s of session at 10x: 6 s
    emu = emulator_for("imucsv", session, rate=10.0)
    first_out, second_out = tmp_path / "first.mcap", tmp_path / "second.mcap"
    first = spawn_recorder(
        ["-o", str(first_out), "--device", emu.address, "--protocol", "imucsv", "--no-keyboard"]
    )
    try:
        wait_until(recording_started(first_out), 20, "the first recording's first chunk")
        second = subprocess.run(
            imulog_command(
                "record",
                "-o",
                str(second_out),
                "--device",
                emu.address,
                "--protocol",
                "imucsv",
                "--no-keyboard",
                "--duration",
                "2",
            ),
            capture_output=True,
            text=True,
            timeout=60,
        )
        first.send_signal(signal.SIGINT)
        _, first_err = first.communicate(timeout=20)
    finally:
        if first.poll() is None:
            first.kill()
        emu.stop()
    assert second.returncode == 2, second.stderr
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"imulog: error: --device {emu.address}: cannot open: busy")
    assert not second_out.exists()
    log = first_err.decode()
    assert first.returncode == 0, log
    assert "lost" not in log and "reconnecting" not in log
    got = read_session(first_out)
    assert not any(kind == "gap" for kind in got.events.kind)
    sf = session.imu.specific_force
    at = int(np.argmin(np.abs(sf - got.imu.specific_force[0]).max(axis=1)))
    np.testing.assert_allclose(got.imu.specific_force, sf[at : at + len(got.imu)], rtol=1e-6)
