"""The batch under faults: a bad file never stops the others, whatever ``-j``; a killed run leaves
no worker behind and no temporary file that the next run does not clean (issue 14, items 1, 3, 9
and 11)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from imulog.pipeline import columns as cols
from imulog.schemas import files
from tests.conftest import SAMPLES

#: One bit of a message-index offset in the 40 km/h sample (the reproducer of issue 14): reading
#: it used to fail with an error that is not an ImulogError (which the runner must still report);
#: the reader now checks the index against its chunk and reads the chunk's own records.
FLIPPED_BYTE = 11106


@pytest.fixture()
def folder_with_bad_file(tmp_path: Path) -> Path:
    root = tmp_path / "in"
    root.mkdir()
    shutil.copy(SAMPLES / "drive_60kmh.mcap", root / "good.mcap")
    data = bytearray((SAMPLES / "drive_40kmh.mcap").read_bytes())
    data[FLIPPED_BYTE] ^= 0x01
    (root / "flipped.mcap").write_bytes(bytes(data))
    (root / "bad.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(4000))
    return root


def _process(folder: Path, out: Path, *args: str, **kw: object) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "imulog.cli", "process", str(folder), "-o", str(out), *args],
        capture_output=True,
        text=True,
        timeout=300,
        **kw,
    )


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_one_bad_file_does_not_stop_the_batch(
    folder_with_bad_file: Path, tmp_path: Path, jobs: str
) -> None:
    """Items 1 and 3: the unreadable file is reported in one line, the others are processed;
    the one with a damaged message index reads completely and says so in a note."""
    out = tmp_path / f"out{jobs}"
    proc = _process(folder_with_bad_file, out, "-j", jobs)
    assert proc.returncode == 1, proc.stderr  # partial: one file failed
    assert "Traceback" not in proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("imulog: error:")]
    assert len(errors) == 1 and "bad.mcap" in errors[0], proc.stderr
    summary = pq.read_table(out / "summary.parquet")
    assert summary[cols.DRIVE_ID].to_pylist() == ["flipped", "good"]
    assert (out / "good" / cols.COMPARISON.file_name).is_file()
    assert not (out / "bad").exists() or not any((out / "bad").glob("*.parquet"))
    assert "note: flipped: damaged:" in proc.stdout and "message index" in proc.stdout
    # the damaged index costs nothing: the same figures as the undamaged drive
    clean = _process(SAMPLES / "drive_40kmh.mcap", tmp_path / "clean", "-j", "1")
    row = {c: summary[c][0].as_py() for c in (cols.DISTANCE, cols.MAX_SPEED)}
    want = pq.read_table(tmp_path / "clean" / "summary.parquet")
    assert clean.returncode == 0, clean.stderr
    assert row == {c: want[c][0].as_py() for c in (cols.DISTANCE, cols.MAX_SPEED)}


def _session_processes(sid: int) -> list[int]:
    """Pids of the processes in session ``sid`` (Linux /proc), zombies left out."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_bytes().rsplit(b")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] not in (b"Z", b"X"):
            pids.append(int(entry.name))
    return pids


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkill_of_a_parallel_run_leaves_no_worker_and_no_temporary(tmp_path: Path) -> None:
    """Item 9: SIGKILL of ``process -j 2`` mid-run stops its workers (and the fork server) within
    seconds, and the next run removes the temporaries a killed run leaves."""
    root = tmp_path / "in"
    root.mkdir()
    for k in range(6):
        shutil.copy(SAMPLES / "drive_60kmh.mcap", root / f"d{k}.mcap")
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "imulog.cli", "process", str(root), "-o", str(out), "-j", "2"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while len(_session_processes(proc.pid)) < 4 and time.monotonic() < deadline:
            time.sleep(0.05)  # the command, its fork server and two workers
        assert proc.poll() is None, "the run ended before it could be killed"
        assert len(_session_processes(proc.pid)) >= 4
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        deadline = time.monotonic() + 10
        while _session_processes(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _session_processes(proc.pid) == []
    finally:
        for pid in _session_processes(proc.pid):
            os.kill(pid, signal.SIGKILL)
    # what a run killed while writing leaves (a dead writer's pid in the name): the next run
    # cleans it, in OUT and in each drive's folder, whether or not that drive is redone
    dead = 2**22 + 12345  # above the default pid_max
    out.mkdir(exist_ok=True)
    (out / files.temp_name("summary.parquet", pid=dead)).write_bytes(b"partial")
    (out / "d0").mkdir(exist_ok=True)
    (out / "d0" / files.temp_name("comparison.parquet", pid=dead)).write_bytes(b"partial")
    again = _process(root, out, "-j", "1")
    assert again.returncode == 0, again.stderr
    assert sorted(p.name for p in out.rglob("*.tmp")) == []
    assert len(pq.read_table(out / "summary.parquet")) == 6
    again = _process(root, out, "-j", "1", "--force")  # and once more, all up to date
    assert again.returncode == 0 and not list(out.rglob("*.tmp"))


def test_output_folder_must_not_be_the_input_folder(folder_with_bad_file: Path) -> None:
    """Item 11: ``process in -o in`` is refused in one line, and nothing is written there."""
    before = sorted(p.name for p in folder_with_bad_file.iterdir())
    for out in (folder_with_bad_file, folder_with_bad_file.parent):
        proc = _process(folder_with_bad_file, out, "-j", "1")
        assert proc.returncode == 2, proc.stdout
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "separate output folder" in lines[0], proc.stderr
    assert sorted(p.name for p in folder_with_bad_file.iterdir()) == before
    assert not (folder_with_bad_file.parent / "summary.parquet").exists()
