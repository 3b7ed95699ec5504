"""The record of the last run: an unchanged re-run answers from it at once, and any change sends
the run through the pipeline again."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from imulog.cli.main import cli
from imulog.pipeline import freshness
from imulog.pipeline.params import PAPER, Params
from imulog.recorder.simulation import (
    CalibrationOptions,
    DriveOptions,
    simulate_calibration,
    simulate_drive,
    write_simulation,
)
from tests.conftest import REPO

DRIVE = dict(static_s=15.0, end_static_s=8.0, distance_m=300.0)


@pytest.fixture(scope="module")
def originals(tmp_path_factory) -> Path:
    """A calibration session and two short drives after it."""
    root = tmp_path_factory.mktemp("originals")
    sims = {
        "cal.mcap": simulate_calibration(
            CalibrationOptions(
                seed=1,
                started_at="2024-05-01T08:00:00Z",
                repetitions=2,
                hold_s=10.0,
                rotation_s=2.0,
            )
        ),
        "drive_a.mcap": simulate_drive(
            DriveOptions(seed=2, started_at="2024-05-01T09:00:00Z", **DRIVE)
        ),
        "drive_b.mcap": simulate_drive(
            DriveOptions(seed=3, started_at="2024-05-01T10:00:00Z", **DRIVE)
        ),
    }
    for name, sim in sims.items():
        write_simulation(sim, root / name)
    return root


@pytest.fixture
def processed(originals, tmp_path) -> tuple[Path, Path]:
    """``(folder, out)``: a copy of the sessions, processed once."""
    folder, out = tmp_path / "in", tmp_path / "out"
    shutil.copytree(originals, folder)
    assert _process(folder, out).exit_code == 0
    return folder, out


def _process(folder: Path, out: Path, *args: str):
    result = CliRunner().invoke(cli, ["process", str(folder), "-o", str(out), "-j", "1", *args])
    assert "Traceback" not in result.output
    return result


def _unchanged(folder: Path, out: Path, params: Params = Params(), calibration=None):  # noqa: B008
    return freshness.unchanged_run(folder, out, freshness.run_key(folder, out, params, calibration))


def _mtimes(out: Path) -> dict[str, int]:
    return {str(p.relative_to(out)): p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}


def test_unchanged_rerun_answers_from_the_record_without_numpy_or_pyarrow(processed):
    folder, out = processed
    before = _mtimes(out)
    cmd = [
        sys.executable,
        "-X",
        "importtime",
        "-m",
        "imulog.cli",
        "process",
        str(folder),
        "-o",
        str(out),
        "-j",
        "2",
    ]
    fast = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    assert fast.returncode == 0, fast.stderr[-2000:]
    imported = {line.split("|")[-1].strip() for line in fast.stderr.splitlines() if "|" in line}
    assert "imulog.pipeline.freshness" in imported
    assert not {"numpy", "pyarrow", "mcap", "imulog.pipeline.runner"} & imported
    assert "0 processed, 2 up to date" in fast.stdout and fast.stdout.count("(up to date)") == 2
    assert _mtimes(out) == before  # nothing written, not even the summary

    # the pipeline's own answer for the same folder, with the record out of the way, is the same
    (out / freshness.FILE_NAME).unlink()
    slow = _process(folder, out)
    assert slow.exit_code == 0
    assert fast.stdout == slow.output
    assert (out / freshness.FILE_NAME).is_file()  # written again


def _touch(folder: Path, out: Path) -> None:
    st = (folder / "drive_a.mcap").stat()
    os.utime(folder / "drive_a.mcap", ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))


def _add(folder: Path, out: Path) -> None:
    shutil.copy(folder / "drive_b.mcap", folder / "drive_c.mcap")


def _remove(folder: Path, out: Path) -> None:
    (folder / "drive_b.mcap").unlink()


def _delete_output(folder: Path, out: Path) -> None:
    (out / "drive_a" / "integrated.parquet").unlink()


def _rewrite_output(folder: Path, out: Path) -> None:  # same bytes, another file
    path = out / "drive_a" / "integrated.parquet"
    shutil.copy(path, path.with_suffix(".tmp"))
    os.replace(path.with_suffix(".tmp"), path)


def _delete_summary(folder: Path, out: Path) -> None:
    (out / "summary.parquet").unlink()


def _garbage_record(folder: Path, out: Path) -> None:
    (out / freshness.FILE_NAME).write_bytes(b"{not json")


@pytest.mark.parametrize(
    ("change", "processed_after"),
    [
        (_touch, 0),  # same content: the provenance's SHA-256 says it is up to date
        (_add, 1),
        (_remove, 0),
        (_delete_output, 1),
        (_rewrite_output, 0),
        (_delete_summary, 0),
        (_garbage_record, 0),
    ],
)
def test_any_change_sends_the_run_through_the_pipeline(processed, change, processed_after):
    folder, out = processed
    assert _unchanged(folder, out) is not None
    change(folder, out)
    assert _unchanged(folder, out) is None
    again = _process(folder, out)
    assert again.exit_code == 0
    drives = len(list(folder.glob("drive_*.mcap")))
    assert f"{processed_after} processed, {drives - processed_after} up to date" in again.output
    assert (out / "drive_a" / "integrated.parquet").is_file() and (
        out / "summary.parquet"
    ).is_file()
    # and the run that looked leaves a record that holds again
    report = _unchanged(folder, out)
    assert report is not None and len(report.drives) == drives


def test_other_parameters_calibration_or_version_are_another_run(processed, monkeypatch):
    folder, out = processed
    assert _unchanged(folder, out) is not None
    assert _unchanged(folder, out, Params(method=PAPER)) is None
    assert _unchanged(folder, out, calibration=folder / "cal.mcap") is None
    monkeypatch.setattr(freshness, "imulog_version", lambda: "0.0.0-other")
    assert _unchanged(folder, out) is None


def test_force_redoes_and_a_given_calibration_file_is_part_of_the_key(processed):
    folder, out = processed
    forced = _process(folder, out, "--force")
    assert "2 processed, 0 up to date" in forced.output
    assert _unchanged(folder, out, calibration=folder / "cal.mcap") is None
    # the same calibration as the one paired: the pipeline looks, and finds the drives up to date
    given = _process(folder, out, "--calibration", str(folder / "cal.mcap"))
    assert "0 processed, 2 up to date" in given.output
    assert _unchanged(folder, out, calibration=folder / "cal.mcap") is not None
    st = (folder / "cal.mcap").stat()
    os.utime(folder / "cal.mcap", ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    assert _unchanged(folder, out, calibration=folder / "cal.mcap") is None


def test_a_run_with_a_failed_file_leaves_no_record(processed):
    folder, out = processed
    assert (out / freshness.FILE_NAME).is_file()
    (folder / "broken.mcap").write_bytes(b"not an mcap file")
    for _ in range(2):  # the bad file is reported every time, never answered from a record
        again = _process(folder, out)
        assert again.exit_code == 1 and "broken.mcap" in again.output
        assert not (out / freshness.FILE_NAME).exists()


def test_a_record_that_cannot_be_written_costs_only_the_shortcut(processed):
    folder, out = processed
    (out / freshness.FILE_NAME).unlink()
    (out / freshness.FILE_NAME).mkdir()  # in the way: neither removable nor writable as a file
    again = _process(folder, out)
    assert again.exit_code == 0 and "0 processed, 2 up to date" in again.output
    assert _unchanged(folder, out) is None  # no record: the next run looks at every file
    assert "0 processed, 2 up to date" in _process(folder, out).output
