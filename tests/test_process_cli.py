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
from imulog.schemas.writer import write_session
from tests.conftest import REPO, SAMPLES, make_session

DRIVE_FILES = cols.DRIVE_OUTPUTS


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> Path:
    """Two calibrations and two short drives in nested folders: cal_1 < drive_a < cal_2 < drive_b."""
    root = tmp_path_factory.mktemp("sessions")
    cal = dict(repetitions=2, hold_s=10.0, rotation_s=2.0)
    drive = dict(static_s=15.0, end_static_s=8.0, distance_m=300.0)
    sims = [
        (
            "cal/cal_1.mcap",
            simulate_calibration(
                CalibrationOptions(seed=1, started_at="2024-05-01T08:00:00Z", **cal)
            ),
        ),
        (
            "day1/drive_a.mcap",
            simulate_drive(DriveOptions(seed=2, started_at="2024-05-01T09:00:00Z", **drive)),
        ),
        (
            "cal/cal_2.mcap",
            simulate_calibration(
                CalibrationOptions(seed=3, day=1, started_at="2024-05-02T08:00:00Z", **cal)
            ),
        ),
        (
            "day2/drive_b.mcap",
            simulate_drive(
                DriveOptions(
                    seed=4, day=1, started_at="2024-05-02T09:00:00Z", speed_kmh=60.0, **drive
                )
            ),
        ),
    ]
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
    for name, reason in (("empty", "empty file"), ("notes", "not an MCAP file"), ("corrupt", "")):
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
    # the printed table names each calibration by its path below the input folder
    table = {x.split()[0]: x.split()[1] for x in first.output.splitlines() if x.startswith("day")}
    assert table == {"day1/drive_a": "cal/cal_1.mcap", "day2/drive_b": "cal/cal_2.mcap"}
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
    # summary, two drives, two calibration sessions (OUT/fleet/: the fleet dataset, its parts are
    # summary rows: tests/test_fleet_dataset.py)
    files = sorted(p for p in out.rglob("*.parquet") if p.relative_to(out).parts[0] != "fleet")
    assert len(files) == 1 + 2 * len(cols.DRIVE_OUTPUTS) + 2 * len(cols.CALIBRATION_OUTPUTS)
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
    result = _run(
        "process",
        str(sessions / "day1"),
        "-o",
        str(out),
        "--calibration",
        str(cal_json),
        "--method",
        "paper",
    )
    assert result.exit_code == 0, result.output
    row = pq.read_table(out / "summary.parquet").to_pylist()[0]
    # the calibration column names the file given; the notes say where it came from
    assert row[cols.METHOD] == "paper" and row[cols.CALIBRATION_SOURCE] == str(cal_json)
    assert f"calibration {cal_json} was estimated from " in row[cols.NOTES]
    assert "cal_1.mcap" in row[cols.NOTES]
    assert row[cols.BIAS_XYZ[0]] == pytest.approx(cal.bias[0])
    # a drive's own calibration.parquet is a calibration file too
    again = _run(
        "process",
        str(sessions / "day1"),
        "-o",
        str(tmp_path / "o2"),
        "--calibration",
        str(out / "drive_a/calibration.parquet"),
    )
    assert again.exit_code == 0, again.output


def test_no_calibration_says_in_run_and_bad_calibration_fails(sessions, tmp_path):
    result = _run("process", str(sessions / "day1"), "-o", str(tmp_path / "o"))
    assert result.exit_code == 0
    assert "in-run bias" in result.output and "in-run" in result.output
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    result = _run(
        "process", str(sessions / "day1"), "-o", str(tmp_path / "o"), "--calibration", str(bad)
    )
    assert result.exit_code == 2 and "not an imulog calibration" in result.output
    for method in ("six-position", "multiposition"):
        result = _run("calibrate", str(sessions / "day1/drive_a.mcap"), "--method", method)
        assert result.exit_code == 2
        line = _one_line(result)
        assert (
            "drive_a.mcap: is a drive session (its metadata kind is 'drive'), not a "
            "calibration session" in line
        )
    # a calibration session without the holds still says what it lacks
    held_still = make_session()
    held_still.metadata.kind = "calibration"
    write_session(tmp_path / "still.mcap", held_still)
    result = _run("calibrate", str(tmp_path / "still.mcap"))
    assert result.exit_code == 2 and "no complete x_up/x_down pair" in _one_line(result)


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


def test_static_intervals_and_repetitions_are_written(sessions, tmp_path):
    """A drive's static intervals and a calibration session's holds and repetitions, against the
    simulated scenario: the drive rests 15 s at the start and 8 s at the end; the calibration
    holds each of the six positions twice."""
    out = tmp_path / "out"
    assert _run("process", str(sessions), "-o", str(out), "-j", "1").exit_code == 0
    intervals = pq.read_table(out / "day1/drive_a/static_intervals.parquet").to_pylist()
    first, last = intervals[0], intervals[-1]
    samples = pq.read_table(out / "day1/drive_a/corrected.parquet")
    assert first[cols.START_INDEX] <= 60 and abs(first[cols.DURATION_S] - 15.0) < 1.5
    assert last[cols.END_INDEX] >= samples.num_rows - 60 and abs(last[cols.DURATION_S] - 8.0) < 1.5
    assert all(r[cols.POSITION] is None and r[cols.REPETITION] is None for r in intervals)
    # the corrected samples marked static are exactly those of the intervals
    static = np.zeros(samples.num_rows, dtype=bool)
    for r in intervals:
        static[r[cols.START_INDEX] : r[cols.END_INDEX]] = True
    assert np.array_equal(samples[cols.STATIC].to_numpy(zero_copy_only=False), static)

    reps = pq.read_table(out / "cal/cal_1/calibration_repetitions.parquet").to_pylist()
    assert sorted((r[cols.AXIS], r[cols.REPETITION]) for r in reps) == [
        (a, k) for a in "xyz" for k in (1, 2)
    ]
    g = 9.81  # nominal: an axis reads about +g pointing up and -g pointing down
    assert all(abs(r[cols.UP_MEAN] - g) < 0.5 and abs(r[cols.DOWN_MEAN] + g) < 0.5 for r in reps)
    holds = pq.read_table(out / "cal/cal_1/static_intervals.parquet").to_pylist()
    assert {(r[cols.POSITION], r[cols.REPETITION]) for r in holds} == {
        (f"{a}_{d}", k) for a in "xyz" for d in ("up", "down") for k in (1, 2)
    }
    # a second run finds all three files of the calibration session up to date
    before = _mtimes(out / "cal")
    assert _run("process", str(sessions), "-o", str(out), "-j", "1").exit_code == 0
    assert _mtimes(out / "cal") == before


def _one_line(result) -> str:
    lines = [x for x in result.output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("imulog: error: "), result.output
    assert ".tmp" not in lines[0]
    return lines[0]


def test_process_refuses_bad_outputs_and_calibrations(sessions, tmp_path):
    outfile = tmp_path / "outfile"
    outfile.write_text("not a folder")
    for out in (outfile, outfile / "sub"):
        result = _run("process", str(sessions / "day1"), "-o", str(out))
        assert result.exit_code == 2
        assert _one_line(result).startswith(f"imulog: error: {outfile}: is a file, not a folder")
    assert outfile.read_text() == "not a folder"
    folder = tmp_path / "some_dir"
    folder.mkdir()
    result = _run(
        "process", str(sessions / "day1"), "-o", str(tmp_path / "o"), "--calibration", str(folder)
    )
    assert result.exit_code == 2
    assert _one_line(result).startswith(f"imulog: error: {folder}: is a folder, not a calibration")
    result = _run(
        "process",
        str(sessions / "day1"),
        "-o",
        str(tmp_path / "o"),
        "--calibration",
        str(tmp_path / "nope.json"),
    )
    assert result.exit_code == 2 and "no such calibration file" in _one_line(result)
    assert not (tmp_path / "o").exists()  # nothing made for a run that cannot start


def test_given_calibration_is_not_counted_as_unused(sessions, tmp_path):
    given = sessions / "cal/cal_1.mcap"
    result = _run("process", str(sessions), "-o", str(tmp_path / "o"), "--calibration", str(given))
    assert result.exit_code == 0, result.output
    assert "--calibration given: 1 other calibration session(s) in the folder not used" in (
        result.output
    )
    table = [x.split() for x in result.output.splitlines() if x.startswith("day")]
    assert [row[1] for row in table] == ["cal/cal_1.mcap"] * 2
    only = tmp_path / "only"
    only.mkdir()
    shutil.copy(given, only / "cal.mcap")
    shutil.copy(sessions / "day1/drive_a.mcap", only / "drive_a.mcap")
    result = _run(
        "process", str(only), "-o", str(tmp_path / "o2"), "--calibration", str(only / "cal.mcap")
    )
    assert result.exit_code == 0, result.output
    assert "not used" not in result.output


def test_calibrate_output_is_not_overwritten_without_force(sessions, tmp_path):
    session = sessions / "cal/cal_1.mcap"
    cal_json = tmp_path / "cal.json"
    cal_json.write_text("kept")
    result = _run("calibrate", str(session), "-o", str(cal_json))
    assert result.exit_code == 2
    assert _one_line(result) == f"imulog: error: {cal_json}: exists; give --force to replace it"
    assert cal_json.read_text() == "kept"
    result = _run("calibrate", str(session), "-o", str(cal_json), "--force")
    assert result.exit_code == 0, result.output
    assert Calibration.load_file(cal_json).repetitions.tolist() == [2, 2, 2]
    # converting a calibration file onto itself is refused even with --force
    result = _run("calibrate", str(cal_json), "-o", str(cal_json), "--force")
    assert result.exit_code == 2 and "is the input" in _one_line(result)
