"""``imulog process`` and ``imulog calibrate`` over folders of simulated sessions, bad files included."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from imulog.cli.main import cli
from imulog.pipeline import columns as cols
from imulog.pipeline.calibration import Calibration
from imulog.recorder.simulation import (
    CalibrationOptions,
    DriveOptions,
    simulate_calibration,
    simulate_drive,
    write_simulation,
)
from tests.conftest import REPO, SAMPLES

DRIVE_FILES = cols.DRIVE_TABLES


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> Path:
    """Two calibrations and two short drives in nested folders: cal_1 < drive_a < cal_2 < drive_b."""
    root = tmp_path_factory.mktemp("sessions")
    cal = dict(repetitions=2, hold_s=10.0, rotation_s=2.0)
    drive = dict(static_s=15.0, end_static_s=8.0, distance_m=300.0)
    sims = [
        ("cal/cal_1.mcap", simulate_calibration(CalibrationOptions(
            seed=1, started_at="2024-05-01T08:00:00Z", **cal))),
        ("day1/drive_a.mcap", simulate_drive(DriveOptions(
            seed=2, started_at="2024-05-01T09:00:00Z", **drive))),
        ("cal/cal_2.mcap", simulate_calibration(CalibrationOptions(
            seed=3, day=1, started_at="2024-05-02T08:00:00Z", **cal))),
        ("day2/drive_b.mcap", simulate_drive(DriveOptions(
            seed=4, day=1, started_at="2024-05-02T09:00:00Z", speed_kmh=60.0, **drive))),
    ]  # fmt: skip
    for rel, sim in sims:
        write_simulation(sim, root / rel)
    return root


def _with_bad_files(sessions: Path, target: Path) -> Path:
    shutil.copytree(sessions, target)
    good = (sessions / "day1/drive_a.mcap").read_bytes()
    bad = target / "bad"
    bad.mkdir()
    (bad / "empty.mcap").write_bytes(b"")
    (bad / "notes.mcap").write_text("speedometer 40 km/h, odometer 12345.6 km\n")
    corrupt = bytearray(good)
    corrupt[64:-64] = np.random.default_rng(0).bytes(len(good) - 128)
    (bad / "corrupt.mcap").write_bytes(bytes(corrupt))
    return target


def _run(*args: str) -> object:
    result = CliRunner().invoke(cli, list(args))
    assert "Traceback" not in result.output
    return result


def _mtimes(out: Path) -> dict[str, int]:
    return {str(p.relative_to(out)): p.stat().st_mtime_ns for p in out.rglob("*.parquet")}


def _check_documented(path: Path) -> None:
    """The file has exactly the documented columns, types, units and descriptions."""
    table = pq.read_table(path)
    spec = next(s for s in cols.ALL_TABLES if s.file_name == path.name)
    assert table.column_names == spec.names
    for column in spec.columns:
        field = table.schema.field(column.name)
        assert field.type == column.type, (path, column.name)
        assert field.metadata[b"unit"].decode() == column.unit
        assert field.metadata[b"description"].decode() == column.description
    meta = table.schema.metadata
    assert meta[b"imulog.version"] and meta[b"imulog.parameters"]
    if spec is not cols.SUMMARY:
        assert len(meta[b"imulog.input_sha256"]) == 64


def test_folder_with_bad_files_rerun_and_force(sessions, tmp_path):
    folder = _with_bad_files(sessions, tmp_path / "in")
    out = tmp_path / "out"
    first = _run("process", str(folder), "-o", str(out), "-j", "1")
    assert first.exit_code == 1
    for name, reason in (("empty", "empty file"), ("notes", "not an MCAP file"),
                         ("corrupt", "")):  # fmt: skip
        line = next(x for x in first.output.splitlines() if f"{name}.mcap" in x)
        assert line.startswith("imulog: error: ") and reason in line
    summary = pq.read_table(out / "summary.parquet").to_pylist()
    assert [r[cols.DRIVE_ID] for r in summary] == ["day1/drive_a", "day2/drive_b"]
    # each drive is paired with the latest calibration recorded before it
    assert summary[0][cols.CALIBRATION_SOURCE].endswith("cal_1.mcap")
    assert summary[1][cols.CALIBRATION_SOURCE].endswith("cal_2.mcap")
    for drive in ("day1/drive_a", "day2/drive_b"):
        assert sorted(p.name for p in (out / drive).iterdir()) == sorted(
            s.file_name for s in DRIVE_FILES
        )
    assert (out / "cal/cal_1/calibration.parquet").is_file()
    before = _mtimes(out)

    again = _run("process", str(folder), "-o", str(out), "-j", "1")
    assert again.exit_code == 1  # the bad files are still bad
    assert again.output.count("(up to date)") == 2 and "0 processed, 2 up to date" in again.output
    after = _mtimes(out)
    assert {k: v for k, v in after.items() if k != "summary.parquet"} == {
        k: v for k, v in before.items() if k != "summary.parquet"
    }
    assert pq.read_table(out / "summary.parquet").to_pylist() == summary

    forced = _run("process", str(folder), "-o", str(out), "-j", "1", "--force")
    assert "2 processed, 0 up to date" in forced.output
    redone = _mtimes(out)
    assert all(redone[k] > before[k] for k in before)


def test_every_output_matches_the_documentation(sessions, tmp_path):
    out = tmp_path / "out"
    result = _run("process", str(sessions), "-o", str(out), "-j", "2")
    assert result.exit_code == 0, result.output
    files = sorted(out.rglob("*.parquet"))
    assert len(files) == 1 + 2 * 4 + 2  # summary, two drives, two calibrations
    for path in files:
        _check_documented(path)
    duckdb = pytest.importorskip("duckdb")
    for path in files:
        spec = next(s for s in cols.ALL_TABLES if s.file_name == path.name)
        rel = duckdb.sql(f"SELECT * FROM read_parquet('{path}')")
        assert rel.columns == spec.names
    rows = duckdb.sql(
        f"SELECT drive_id, distance, odometer_delta, distance_error, samples "
        f"FROM '{out / 'summary.parquet'}' ORDER BY drive_id"
    ).fetchall()
    assert [r[0] for r in rows] == ["day1/drive_a", "day2/drive_b"]
    # the simulated drives are 300 m: the estimate is near it, the odometer (100 m steps) less so
    assert all(abs(r[1] - 300.0) < 3.0 for r in rows)
    docs = (REPO / "docs" / "outputs.md").read_text()
    for spec in cols.ALL_TABLES:
        assert cols.markdown(spec) in docs, f"docs/outputs.md is out of date for {spec.name}"


def test_parallel_run_equals_serial(sessions, tmp_path):
    serial = _run("process", str(sessions), "-o", str(tmp_path / "a"), "-j", "1")
    parallel = _run("process", str(sessions), "-o", str(tmp_path / "b"), "-j", "2")
    assert serial.exit_code == parallel.exit_code == 0
    a = pq.read_table(tmp_path / "a/summary.parquet").drop([cols.SOURCE_FILE])
    b = pq.read_table(tmp_path / "b/summary.parquet").drop([cols.SOURCE_FILE])
    assert a.to_pylist() == b.to_pylist()


def test_calibrate_command_and_calibration_files(sessions, tmp_path):
    cal_json = tmp_path / "cal.json"
    result = _run("calibrate", str(sessions / "cal/cal_1.mcap"), "-o", str(cal_json), "-v")
    assert result.exit_code == 0, result.output
    for text in ("bias m/s^2", "deviation", "full model out = M f + b", "residual", "g = 9.81"):
        assert text in result.output
    cal = Calibration.load_file(cal_json)
    assert cal.repetitions.tolist() == [2, 2, 2] and cal.has_matrix
    assert json.loads(cal_json.read_text())["per_repetition"]
    out = tmp_path / "out"
    result = _run("process", str(sessions / "day1"), "-o", str(out), "--calibration",
                  str(cal_json), "--method", "paper")  # fmt: skip
    assert result.exit_code == 0, result.output
    row = pq.read_table(out / "summary.parquet").to_pylist()[0]
    assert row[cols.METHOD] == "paper" and row[cols.CALIBRATION_SOURCE].endswith("cal_1.mcap")
    assert row[cols.BIAS_XYZ[0]] == pytest.approx(cal.bias[0])
    # a drive's own calibration.parquet is a calibration file too
    again = _run("process", str(sessions / "day1"), "-o", str(tmp_path / "o2"), "--calibration",
                 str(out / "drive_a/calibration.parquet"))  # fmt: skip
    assert again.exit_code == 0, again.output


def test_no_calibration_says_in_run_and_bad_calibration_fails(sessions, tmp_path):
    result = _run("process", str(sessions / "day1"), "-o", str(tmp_path / "o"))
    assert result.exit_code == 0
    assert "in-run bias" in result.output and "in-run" in result.output
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    result = _run("process", str(sessions / "day1"), "-o", str(tmp_path / "o"), "--calibration",
                  str(bad))  # fmt: skip
    assert result.exit_code == 2 and "not an imulog calibration" in result.output
    result = _run("calibrate", str(sessions / "day1/drive_a.mcap"))
    assert result.exit_code == 2 and "no complete" in result.output


def test_sigkill_half_way_leaves_complete_files_and_next_run_finishes(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    drives = 24
    for k in range(drives):
        shutil.copy(SAMPLES / "drive_40kmh.mcap", folder / f"drive_{k:02d}.mcap")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "imulog.cli", "process", str(folder), "-o", str(out), "-j", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not list(out.glob("*/comparison.parquet")) and time.monotonic() < deadline:
        time.sleep(0.001)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "summary.parquet").exists(), "the run finished before it could be killed"
    complete = 0
    for path in out.rglob("*.parquet"):
        pq.read_table(path)  # every .parquet left is complete and readable
    for drive in out.iterdir():
        if (drive / "comparison.parquet").exists():
            complete += 1
    assert 1 <= complete < drives
    result = _run("process", str(folder), "-o", str(out), "-j", "1")
    assert result.exit_code == 0, result.output
    assert pq.read_table(out / "summary.parquet").num_rows == drives
    assert (
        f"{complete} up to date" in result.output
        or f"{drives - complete} processed" in result.output
    )
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
