"""Issue 13, items 3, 4 (the printed flag) and 7 (process's small ones): what a new user meets
running ``imulog process`` on a folder: a multi-position calibration beside the drives, the
quality flag in the table, --json, an empty folder, a file for a folder, a recovered copy beside
its original, a calibration of another sensor."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from imulog.cli.process import process, summary_lines
from imulog.pipeline import names as cols
from imulog.pipeline.report import DONE, DRIVE, FileResult, RunReport
from imulog.recorder.offline.csv_session import import_csv
from imulog.recorder.simulation import (
    CalibrationOptions,
    DriveOptions,
    simulate_calibration,
    simulate_drive,
    write_simulation,
)
from imulog.schemas.reader import read_session
from imulog.schemas.session import Events, ImuFrames, MagFrames
from imulog.schemas.writer import write_session
from tests.conftest import REPO, SAMPLES, SHARED

XSENS = SHARED / "realdata" / "imu_tk_xsens_multiposition"


def _process(*args: str):
    result = CliRunner().invoke(process, [*args, "-j", "1"])
    assert "Traceback" not in result.output
    return result


@pytest.fixture(scope="module")
def drive_file(tmp_path_factory) -> Path:
    """A short simulated drive (its sensor: the simulator's MotionNode), recorded in 2024."""
    path = tmp_path_factory.mktemp("drive") / "drive.mcap"
    sim = simulate_drive(
        DriveOptions(
            seed=5,
            started_at="2024-05-01T09:00:00Z",
            static_s=15.0,
            end_static_s=8.0,
            distance_m=300.0,
        )
    )
    write_simulation(sim, path)
    return path


@pytest.mark.skipif(not XSENS.is_dir(), reason=f"the shared IMU-TK recording is not at {XSENS}")
def test_multiposition_calibration_in_the_folder_is_calibrated_not_failed(tmp_path, drive_file):
    """mappings/imu_tk_xsens_multiposition.toml imported next to a drive: the run exits 0; the
    session is calibrated with the multi-position method (its note says why), its outputs are
    written, and a second run finds them up to date."""
    folder = tmp_path / "sessions"
    folder.mkdir()
    shutil.copy(drive_file, folder / "drive.mcap")
    write_session(
        folder / "xsens.mcap",
        import_csv(REPO / "mappings" / "imu_tk_xsens_multiposition.toml", XSENS),
    )
    out = tmp_path / "out"
    result = _process(str(folder), "-o", str(out))
    assert result.exit_code == 0, result.output
    assert "0 failed" in result.output
    assert "no complete x_up/x_down pair" not in result.output.split("note: xsens:")[0]
    assert (
        "note: xsens: not a six-position session (no complete x_up/x_down pair" in result.output
        and "calibrated with the multi-position method" in result.output
    )
    assert "multi-position (Tedaldi et al. 2014): 38 poses" in result.output
    assert (out / "xsens" / "calibration.parquet").is_file()
    again = _process(str(folder), "-o", str(out))
    assert again.exit_code == 0 and "1 up to date" in again.output


def _two_positions(path: Path) -> None:
    """A six-position calibration cut after its x_up and x_down holds: neither method can use
    it (one axis, two poses)."""
    sim = simulate_calibration(
        CalibrationOptions(
            seed=2, repetitions=1, hold_s=10.0, rotation_s=2.0, started_at="2024-04-01T08:00:00Z"
        )
    )
    s = sim.session
    ev = s.events
    y_up = int(ev.stamp_ns[list(ev.label).index("y_up")])
    keep = s.imu.stamp_ns < y_up
    imu = ImuFrames(s.imu.stamp_ns[keep], s.imu.specific_force[keep], s.imu.angular_rate[keep])
    sel = ev.stamp_ns < y_up
    events = Events(
        ev.stamp_ns[sel],
        np.asarray(ev.kind)[sel],
        np.asarray(ev.label)[sel],
        np.asarray(ev.text)[sel],
    )
    write_session(path, replace(s, imu=imu, mag=MagFrames.empty(), events=events))


def test_a_calibration_no_method_can_use_is_skipped_with_how_to_do_it(tmp_path, drive_file):
    """Only x_up and x_down held: the session is left out with a note naming `imulog calibrate
    --method multiposition -o` and `--calibration`; the drive is processed; exit 0."""
    folder = tmp_path / "sessions"
    folder.mkdir()
    shutil.copy(drive_file, folder / "drive.mcap")
    _two_positions(folder / "short_cal.mcap")
    result = _process(str(folder), "-o", str(tmp_path / "out"))
    assert result.exit_code == 0, result.output
    note = next(line for line in result.output.splitlines() if line.startswith("note: short_cal"))
    assert "not calibrated: six-position: no complete y_up/y_down pair" in note
    assert "imulog calibrate" in note and "--method multiposition -o cal.json" in note
    assert "--calibration cal.json" in note
    assert "0 failed" in result.output and "1 drive(s)" in result.output


def test_printed_table_shows_the_quality_flag(tmp_path):
    """The real comma2k19 minute with zupt ends at -330 m: its row says `unusable` and a line
    gives the reason (the lead's quality column, shown)."""
    folder = tmp_path / "real"
    folder.mkdir()
    shutil.copy(SAMPLES / "real" / "comma2k19_rav4_seg40.mcap", folder)
    result = _process(str(folder), "-o", str(tmp_path / "out"), "--method", "zupt")
    assert result.exit_code == 0, result.output
    header, row = result.output.splitlines()[:2]
    assert header.split()[-1] == "quality"
    assert row.split()[-1] == "unusable"
    why = [line for line in result.output.splitlines() if line.startswith("quality: ")]
    assert len(why) == 1 and why[0].startswith("quality: comma2k19_rav4_seg40: unusable: ")
    assert "negative" in why[0]


def test_a_summary_row_without_quality_still_prints():
    """Outputs written before the quality column existed: the table shows '-' there."""
    row = {cols.DRIVE_ID: "old_drive", cols.METHOD: "zupt", cols.DISTANCE: 749.6}
    report = RunReport(
        [FileResult("old.mcap", "old_drive", DRIVE, DONE, summary=row)], Path("summary.parquet")
    )
    header, line = summary_lines(report)
    assert header.split()[-1] == "quality"
    assert line.split()[-1] == "-" and "749.6" in line


def test_process_json(tmp_path, drive_file):
    """--json: one JSON object with each drive's summary row (SI), status and notes."""
    folder = tmp_path / "s"
    folder.mkdir()
    shutil.copy(drive_file, folder / "drive.mcap")
    result = _process(str(folder), "-o", str(tmp_path / "out"), "--json", "--method", "zupt")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    (drive,) = doc["drives"]
    assert drive[cols.DRIVE_ID] == "drive" and drive["status"] == "done"
    assert drive[cols.QUALITY] in ("ok", "doubtful", "unusable")
    assert drive[cols.DISTANCE] == pytest.approx(300.0, rel=0.05)
    assert isinstance(drive["notes"], list) and doc["failed"] == []
    assert doc["summary"] == str(tmp_path / "out" / "summary.parquet")


def test_no_sessions_is_exit_2_and_nothing_created(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "results"
    result = _process(str(empty), "-o", str(out))
    assert result.exit_code == 2
    assert result.output.strip() == (
        f"imulog: error: {empty}: no *.mcap sessions below it: nothing to process (nothing written)"
    )
    assert not out.exists()


def test_a_file_for_a_folder_is_one_line(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("40 km/h\n")
    out = tmp_path / "results"
    result = _process(str(notes), "-o", str(out))
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"imulog: error: {notes}: is a file, not a folder of sessions"
    )
    assert not out.exists()


def test_a_recovered_copy_replaces_its_original(tmp_path, drive_file):
    """drive.mcap and the drive.recovered.mcap `imulog recover` wrote beside it: one drive, the
    copy; a note says the original was left out."""
    folder = tmp_path / "s"
    folder.mkdir()
    shutil.copy(drive_file, folder / "drive.mcap")
    shutil.copy(drive_file, folder / "drive.recovered.mcap")
    result = _process(str(folder), "-o", str(tmp_path / "out"), "--method", "zupt")
    assert result.exit_code == 0, result.output
    assert "1 drive(s)" in result.output
    assert result.output.splitlines()[1].startswith("drive.recovered ")
    assert (
        f"note: {folder / 'drive.mcap'}: not processed, drive.recovered.mcap (imulog "
        f"recover) replaces it"
    ) in result.output


def test_a_calibration_of_another_sensor_is_applied_with_a_warning(tmp_path, drive_file):
    """--calibration of a session whose sensor is not the drive's: a warning naming both."""
    cal = tmp_path / "cal.mcap"
    sim = simulate_calibration(
        CalibrationOptions(seed=3, repetitions=1, hold_s=10.0, rotation_s=2.0)
    )
    meta = replace(sim.session.metadata, sensor="WitMotion WT901")
    write_session(cal, replace(sim.session, metadata=meta))
    folder = tmp_path / "s"
    folder.mkdir()
    shutil.copy(drive_file, folder / "drive.mcap")
    result = _process(
        str(folder), "-o", str(tmp_path / "out"), "--calibration", str(cal), "--method", "zupt"
    )
    assert result.exit_code == 0, result.output
    drive_sensor = read_session(drive_file).metadata.sensor
    assert (
        f"note: drive: warning: --calibration is of sensor 'WitMotion WT901', this drive's "
        f"sensor is {drive_sensor!r}: applied as given"
    ) in result.output
