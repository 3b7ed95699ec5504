"""``imulog record --view-save``: the live view gets every frame the recorder writes, and the
recording itself is unchanged by it."""

from __future__ import annotations

import numpy as np
from recorder_support import emulator_for, imulog_command, synthetic_session
from test_viewers_rrd import read_rrd, series

from imulog.schemas.reader import read_session
from imulog.viewers import entities as ent


def test_record_with_live_view_streams_every_written_frame(tmp_path):
    import subprocess

    session = synthetic_session(n=60 * 20, seed=8)
    emu = emulator_for("imucsv", session, rate=10.0)
    out, rrd = tmp_path / "live.mcap", tmp_path / "live.rrd"
    try:
        result = subprocess.run(
            imulog_command(
                "record",
                "-o",
                str(out),
                "--device",
                emu.address,
                "--protocol",
                "imucsv",
                "--clock",
                "device",
                "--duration",
                "2.5",
                "--quiet",
                "--no-keyboard",
                "--view-save",
                str(rrd),
            ),
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        emu.stop()
    assert result.returncode == 0, result.stderr
    recorded = read_session(out)
    assert len(recorded.imu) > 60
    _t, force = series(read_rrd(rrd)[ent.RAW_ACCELERATION])
    np.testing.assert_array_equal(force, recorded.imu.specific_force)
