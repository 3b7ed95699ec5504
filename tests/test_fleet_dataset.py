"""The fleet dataset (issue 16): ``OUT/fleet/vehicle=<v>/sensor=<s>/part-<drive>.parquet``, one
summary row per drive processed into ``OUT`` by any run, read across runs by DuckDB (and Polars
when it is installed), beside ``OUT/summary.parquet``, which stays the summary of one run. Local
folders only: no extra needed."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from imulog.pipeline import columns as cols
from imulog.pipeline import fleet
from imulog.schemas import files
from tests.conftest import SAMPLES, skip_unless_ci

REAL = "real/comma2k19_rav4_seg40"
REAL_VEHICLE = "Toyota RAV4 (comma2k19 dongle b0c9d2329ad1606b)"


def _process(folder: Path, out: Path, *args: str):
    from click.testing import CliRunner

    from imulog.cli.main import cli

    return CliRunner().invoke(
        cli, ["process", str(folder), "-o", str(out), "-j", "1", "--method", "zupt", *args]
    )


def _day(root: Path, *names: str) -> Path:
    """A folder of sample sessions (the calibration and ``names``)."""
    root.mkdir(parents=True)
    shutil.copy(SAMPLES / "calibration.mcap", root / "calibration.mcap")
    for name in names:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(SAMPLES / name, root / name)
    return root


def _query(out: Path, sql: str) -> list[tuple]:
    duckdb = pytest.importorskip("duckdb")
    fleet_glob = f"{out}/fleet/**/*.parquet"
    return duckdb.sql(
        sql.replace("FLEET", f"read_parquet('{fleet_glob}', hive_partitioning = true)")
    ).fetchall()


def test_across_runs(tmp_path: Path) -> None:
    """Two runs over two days' folders into one OUT: the summary holds the last run's drives,
    the dataset both days', partitioned by the sessions' vehicle and sensor (decoded), one row per
    drive, equal to its summary row."""
    out = tmp_path / "out"
    day1 = _day(tmp_path / "day1", "drive_40kmh.mcap", f"{REAL}.mcap")
    day2 = _day(tmp_path / "day2", "drive_60kmh.mcap")
    assert _process(day1, out).exit_code == 0
    assert _process(day2, out).exit_code == 0
    summary = pq.read_table(out / "summary.parquet")
    assert summary[cols.DRIVE_ID].to_pylist() == ["drive_60kmh"]
    rows = _query(out, "SELECT vehicle, sensor, drive_id FROM FLEET ORDER BY drive_id")
    assert rows == [
        ("simulated", "simulated MotionNode", "drive_40kmh"),
        ("simulated", "simulated MotionNode", "drive_60kmh"),
        (REAL_VEHICLE, "comma EON dashcam IMU (phone-class), Android-calibrated gyro", REAL),
    ]
    part = out / "fleet" / "vehicle=simulated" / "sensor=simulated%20MotionNode"
    assert sorted(p.name for p in part.iterdir()) == [
        "part-drive_40kmh.parquet",
        "part-drive_60kmh.parquet",
    ]
    row = pq.read_table(part / "part-drive_60kmh.parquet")
    assert row.column_names == list(cols.SUMMARY.names)
    assert row.to_pylist() == summary.to_pylist()


def test_a_drive_processed_again_replaces_its_row(tmp_path: Path) -> None:
    """--force, or other parameters: the drive's part is rewritten, still one row per drive;
    a vehicle renamed in the session moves its row to the new partition."""
    out = tmp_path / "out"
    day = _day(tmp_path / "in", "drive_40kmh.mcap")
    assert _process(day, out).exit_code == 0
    assert _process(day, out, "--method", "paper").exit_code == 0
    assert _query(out, "SELECT drive_id, method FROM FLEET") == [("drive_40kmh", "paper")]
    # the same drive, now saying it was recorded in another car
    from imulog.schemas.reader import read_session
    from imulog.schemas.writer import write_session

    session = read_session(day / "drive_40kmh.mcap")
    session.metadata.vehicle = "car/7 = test"
    write_session(day / "drive_40kmh.mcap", session)
    assert _process(day, out).exit_code == 0
    assert _query(out, "SELECT vehicle, drive_id FROM FLEET") == [("car/7 = test", "drive_40kmh")]
    assert (out / "fleet" / "vehicle=car%2F7%20%3D%20test").is_dir()
    assert not list((out / "fleet" / "vehicle=simulated").rglob("*.parquet"))


def test_a_folder_made_before_the_dataset_joins_it(tmp_path: Path) -> None:
    """OUT without fleet/ (made by an older imulog, or deleted): the next run writes the part of
    every drive, even those up to date, without processing them again."""
    out = tmp_path / "out"
    day = _day(tmp_path / "in", "drive_40kmh.mcap", "drive_75kmh.mcap")
    assert _process(day, out).exit_code == 0
    shutil.rmtree(out / "fleet")
    again = _process(day, out)
    assert "0 processed, 2 up to date" in again.output
    assert _query(out, "SELECT drive_id FROM FLEET ORDER BY 1") == [
        ("drive_40kmh",),
        ("drive_75kmh",),
    ]


def test_polars_reads_it(tmp_path: Path) -> None:
    """Polars reads the same dataset with the same partition values."""
    try:
        import polars as pl
    except ImportError:
        skip_unless_ci("polars is not installed (pip install -e '.[fleet-test]')")
    out = tmp_path / "out"
    day = _day(tmp_path / "in", "drive_40kmh.mcap", f"{REAL}.mcap")
    assert _process(day, out).exit_code == 0
    frame = pl.read_parquet(out / "fleet", hive_partitioning=True).sort("drive_id")
    assert frame["drive_id"].to_list() == ["drive_40kmh", REAL]
    assert frame["vehicle"].to_list() == ["simulated", REAL_VEHICLE]


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("simulated", "simulated"),
        ("car 7", "car%207"),
        ("a/b=c%", "a%2Fb%3Dc%25"),
        ("", fleet.NULL_PARTITION),
        ("Škoda", "%C5%A0koda"),
    ],
)
def test_partition_values(value: str, expected: str) -> None:
    """Partition values as Hive writes them: percent-encoded UTF-8, empty as its null value."""
    assert fleet.partition_value(value) == expected


def test_an_empty_vehicle_reads_as_null(tmp_path: Path) -> None:
    """A session that names no vehicle: the Hive null partition, which DuckDB reads as NULL."""
    from imulog.schemas.reader import read_session
    from imulog.schemas.writer import write_session

    day = _day(tmp_path / "in")
    session = read_session(SAMPLES / "drive_40kmh.mcap")
    session.metadata.vehicle = ""
    write_session(day / "drive.mcap", session)
    out = tmp_path / "out"
    assert _process(day, out).exit_code == 0
    assert _query(out, "SELECT vehicle, drive_id FROM FLEET") == [(None, "drive")]


def test_a_killed_run_leaves_no_temporary_in_the_dataset(tmp_path: Path) -> None:
    """The temporary part of a process that is gone (a run killed while writing it) is removed
    by the next run."""
    import subprocess

    out = tmp_path / "out"
    day = _day(tmp_path / "in", "drive_40kmh.mcap")
    assert _process(day, out).exit_code == 0
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()  # its PID names a process that is gone
    dead = child.pid
    part = out / "fleet" / "vehicle=simulated" / "sensor=simulated%20MotionNode"
    stale = part / files.temp_name("part-drive_40kmh.parquet", pid=dead)
    stale.write_bytes(b"PAR1 half a part")
    assert _process(day, out, "--force").exit_code == 0
    assert not stale.exists()
