"""``imulog recover``: a complete indexed copy of a file cut short, and what it says was lost."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import conformance
from recorder_support import imulog_command, synthetic_session

from imulog.recorder.offline.recovery import recover, recovered_path
from imulog.schemas.errors import SessionFileError
from imulog.schemas.reader import read_session
from imulog.schemas.writer import SessionWriter


def _cut_recording(tmp_path: Path) -> tuple[Path, int]:
    """A file written like the recorder writes (a chunk per 0.5 s), cut inside its last chunk;
    returns the path and how many frames its complete chunks hold."""
    session = synthetic_session(n=300)
    path = tmp_path / "cut.mcap"
    imu = session.imu
    sizes = []
    with SessionWriter(path, session.metadata, chunk_seconds=1.0) as writer:
        for k in range(0, 300, 30):
            writer.write_imu(
                imu.stamp_ns[k : k + 30],
                imu.specific_force[k : k + 30],
                imu.angular_rate[k : k + 30],
            )
            writer.write_raw_bytes(int(imu.stamp_ns[k]), "/dev/ttyX", b"\x55" * 10)
            writer.flush()
            sizes.append(path.stat().st_size)
    data = path.read_bytes()
    path.write_bytes(data[: sizes[6] + 100])  # 7 chunks complete, the 8th cut
    return path, 7 * 30


def test_recover_writes_a_complete_copy(tmp_path):
    path, complete = _cut_recording(tmp_path)
    result = recover(path)
    assert result.output == recovered_path(path) == tmp_path / "cut.recovered.mcap"
    assert result.frames == complete and result.loss is not None
    text = result.describe()
    assert "lost" in text and str(result.output) in text
    copy = read_session(result.output, raw_bytes=True)
    assert copy.loss is None
    assert len(copy.imu) == complete and len(copy.raw_bytes) == 7
    original = synthetic_session(n=300)
    np.testing.assert_array_equal(copy.imu.specific_force, original.imu.specific_force[:complete])
    with pytest.raises(SessionFileError, match="exists"):
        recover(path)
    check = conformance([result.output])
    assert check.returncode == 0, check.stdout + check.stderr


def test_recover_cli_errors_are_one_line(tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a recording")
    proc = subprocess.run(
        imulog_command("recover", str(bad)), capture_output=True, text=True, timeout=30
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("imulog: error: ") and proc.stderr.count("\n") == 1
    assert str(bad) in proc.stderr


def test_recover_output_must_be_a_new_mcap(tmp_path):
    path, _ = _cut_recording(tmp_path)
    with pytest.raises(SessionFileError, match=r"copy\.dat: a session file must end in \.mcap"):
        recover(path, tmp_path / "copy.dat")
    blocked = tmp_path / "sub"
    blocked.write_text("a file where the folder should be")
    with pytest.raises(SessionFileError) as err:
        recover(path, blocked / "copy.mcap")
    assert str(err.value).startswith(f"{blocked / 'copy.mcap'}: cannot write: ")
    assert "\n" not in str(err.value) and ".tmp" not in str(err.value)
    assert recovered_path(tmp_path / "x.dat") == tmp_path / "x.recovered.mcap"
