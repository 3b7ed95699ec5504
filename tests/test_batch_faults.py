"""The batch under a bad file: one damaged session never stops the others, whatever ``-j``."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from imulog.pipeline import columns as cols
from tests.conftest import SAMPLES

#: One bit of a message-index offset in the 40 km/h sample (the reproducer of issue 14): reading
#: it fails with an error that is not an ImulogError today, which the runner must still report.
FLIPPED_BYTE = 11106


@pytest.fixture()
def folder_with_bad_file(tmp_path: Path) -> Path:
    root = tmp_path / "in"
    root.mkdir()
    shutil.copy(SAMPLES / "drive_60kmh.mcap", root / "good.mcap")
    data = bytearray((SAMPLES / "drive_40kmh.mcap").read_bytes())
    data[FLIPPED_BYTE] ^= 0x01
    (root / "bad.mcap").write_bytes(bytes(data))
    return root


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_one_bad_file_does_not_stop_the_batch(folder_with_bad_file: Path, tmp_path: Path,
                                              jobs: str) -> None:  # fmt: skip
    out = tmp_path / f"out{jobs}"
    proc = subprocess.run(
        [sys.executable, "-m", "imulog.cli", "process", str(folder_with_bad_file), "-o",
         str(out), "-j", jobs],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 1, proc.stderr  # partial: one file failed
    assert "Traceback" not in proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("imulog: error:")]
    assert len(errors) == 1 and "bad.mcap" in errors[0], proc.stderr
    summary = pq.read_table(out / "summary.parquet")
    assert summary[cols.DRIVE_ID].to_pylist() == ["good"]
    assert (out / "good" / cols.COMPARISON.file_name).is_file()
    assert not (out / "bad").exists() or not any((out / "bad").glob("*.parquet"))
