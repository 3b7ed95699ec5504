"""``imulog info``: every topic of a session is listed, ``/imu/raw_bytes`` included."""

from __future__ import annotations

import json

from click.testing import CliRunner
from recorder_support import synthetic_session

from imulog.cli.main import cli
from imulog.schemas import topics
from imulog.schemas.writer import SessionWriter


def _recorded_like(path):
    """A session as the recorder writes it: IMU frames and the raw bytes they came in, one
    block per 10 frames (60 Hz: 6 blocks a second)."""
    session = synthetic_session(n=120)
    imu = session.imu
    with SessionWriter(path, session.metadata) as writer:
        writer.write_imu(imu.stamp_ns, imu.specific_force, imu.angular_rate)
        for k in range(0, 120, 10):
            writer.write_raw_bytes(int(imu.stamp_ns[k]), "/dev/ttyUSB0", b"$IMU" * 25)
    return session


def test_info_counts_raw_bytes(tmp_path):
    path = tmp_path / "rec.mcap"
    _recorded_like(path)
    runner = CliRunner()
    text = runner.invoke(cli, ["info", str(path)])
    assert text.exit_code == 0, text.output
    line = next(x for x in text.output.splitlines() if topics.RAW_BYTES in x)
    assert line.split()[1:] == ["12", "6.00", "Hz", "(1200", "bytes)"]
    as_json = runner.invoke(cli, ["info", "--json", str(path)])
    row = json.loads(as_json.output)["topics"][topics.RAW_BYTES]
    assert row == {"count": 12, "rate_hz": 6.0, "bytes": 1200}
