"""imulog import csv: the mapping format, unit conversion, axis maps, merging, and every error path."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from imulog.cli.main import cli
from imulog.recorder.offline.csv_mapping import axis_map_rotation, checked_rotation, load_mapping
from imulog.recorder.offline.csv_reading import match_stamps, to_stamp_ns
from imulog.recorder.offline.csv_session import import_csv
from imulog.schemas import read_session, topics
from imulog.schemas.errors import InputError
from imulog.schemas.units import STANDARD_GRAVITY

IMU_CSV = """time_ms,ax,ay,az,gx,gy,gz
1000,0.0,0.0,1.0,0.0,0.0,90.0
1010,0.5,0.0,1.0,0.0,0.0,90.0
1020,0.0,-0.5,1.0,0.0,180.0,0.0
1030,0.0,0.0,-1.0,57.29577951308232,0.0,0.0
"""

SPEED_CSV = """time_ms,kmh,kind
1000,36,gps
1015,72,network
1025,18,gps
"""

MAPPING = """
format = "imulog.csv-mapping/1"
[session]
kind = "drive"
vehicle = "test car"
sensor = "test imu"
latitude_deg = 45.0
height_m = 100.0
source = "made by hand for a test"
licence = "CC0"
[time]
column = "time_ms"
unit = "ms"
utc_offset_s = 1700000000.5
[imu]
axes = ["x", "-y", "-z"]
[imu.accel]
file = "imu.csv"
columns = ["ax", "ay", "az"]
unit = "g"
[imu.gyro]
file = "imu.csv"
columns = ["gx", "gy", "gz"]
unit = "deg/s"
[[speed]]
topic = "gps"
file = "speed.csv"
column = "kmh"
unit = "km/h"
resolution = 1.0
where = { kind = "gps" }
"""


def write(folder: Path, mapping: str = MAPPING, imu: str = IMU_CSV, speed: str = SPEED_CSV) -> Path:
    (folder / "imu.csv").write_text(imu)
    (folder / "speed.csv").write_text(speed)
    path = folder / "m.toml"
    path.write_text(mapping)
    return path


def test_units_axes_and_time(tmp_path: Path) -> None:
    s = import_csv(write(tmp_path))
    # ms -> ns, plus the UTC offset, exactly
    assert s.imu.stamp_ns.tolist() == [1_700_000_001_500_000_000 + k * 10_000_000 for k in range(4)]
    g = STANDARD_GRAVITY
    # sensor [forward, right, down] -> vehicle [forward, left, up]: y and z change sign
    np.testing.assert_allclose(s.imu.specific_force[0], [0, 0, -g])
    np.testing.assert_allclose(s.imu.specific_force[1], [0.5 * g, 0, -g])
    np.testing.assert_allclose(s.imu.specific_force[2], [0, 0.5 * g, -g])
    np.testing.assert_allclose(s.imu.angular_rate[0], [0, 0, -math.pi / 2])
    np.testing.assert_allclose(s.imu.angular_rate[3], [1.0, 0, 0])
    gps = s.speed[topics.GPS_SPEED]
    np.testing.assert_allclose(gps.speed, [10.0, 5.0])  # the network row is dropped
    np.testing.assert_allclose(gps.resolution, 1 / 3.6)
    md = s.metadata
    assert md.kind == "drive" and md.latitude_deg == 45.0 and md.height_m == 100.0
    assert md.rate_hz == pytest.approx(100.0)
    assert md.started_at == "2023-11-14T22:13:21.500Z"
    assert "source: made by hand for a test" in md.notes and "licence: CC0" in md.notes


def test_cli_round_trip_and_data_dir(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    mapping = write(data)
    moved = tmp_path / "m.toml"
    moved.write_text(mapping.read_text())
    out = tmp_path / "out.mcap"
    runner = CliRunner()
    result = runner.invoke(
        cli, ["import", "csv", str(moved), "--data-dir", str(data), "-o", str(out)]
    )
    assert result.exit_code == 0, result.output
    s = read_session(out)
    assert len(s.imu) == 4 and len(s.speed[topics.GPS_SPEED]) == 2
    again = runner.invoke(
        cli, ["import", "csv", str(moved), "--data-dir", str(data), "-o", str(out)]
    )
    assert again.exit_code == 2 and "exists" in again.output
    missing = runner.invoke(cli, ["import", "csv", str(moved), "-o", str(tmp_path / "x.mcap")])
    assert missing.exit_code == 2
    assert "imu.csv: CSV file not found" in missing.output
    assert not (tmp_path / "x.mcap").exists()


def test_axis_map() -> None:
    np.testing.assert_array_equal(axis_map_rotation(["x", "-y", "-z"]), np.diag([1, -1, -1]))
    # sensor x points left, sensor y points back, sensor z up
    R = axis_map_rotation(["y", "-x", "z"])
    np.testing.assert_array_equal(R @ [1, 0, 0], [0, 1, 0])
    np.testing.assert_array_equal(R @ [0, 1, 0], [-1, 0, 0])
    with pytest.raises(ValueError, match="reflection"):
        axis_map_rotation(["x", "y", "-z"])
    with pytest.raises(ValueError, match="once"):
        axis_map_rotation(["x", "x", "z"])
    with pytest.raises(ValueError, match="not an axis"):
        axis_map_rotation(["x", "y", "w"])


def test_rotation_matrix() -> None:
    c, s = math.cos(0.3), math.sin(0.3)
    R = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    np.testing.assert_allclose(checked_rotation(np.round(R, 4)), R, atol=1e-4)
    with pytest.raises(ValueError, match="orthonormal"):
        checked_rotation([[1, 0.1, 0], [0, 1, 0], [0, 0, 1]])
    with pytest.raises(ValueError, match="reflection"):
        checked_rotation(np.diag([1, 1, -1]))


def test_stamps_keep_precision() -> None:
    t = np.array([1533402450.872609, 1533402450.877644])
    ns = to_stamp_ns(t, 1_000_000_000, 0)
    assert abs(int(ns[0]) - 1_533_402_450_872_609_000) < 500
    assert to_stamp_ns(np.array([5, 7], dtype=np.int64), 1, 3).tolist() == [8, 10]


def test_match_stamps_exact_and_tolerance() -> None:
    a = np.array([0, 10, 20, 30, 40], dtype=np.int64)
    b = np.array([0, 10, 21, 30, 50], dtype=np.int64)
    ia, ib = match_stamps(a, b)
    assert ia.tolist() == [0, 1, 3] and ib.tolist() == [0, 1, 3]
    ia, ib = match_stamps(a, b, tolerance_ns=2)
    assert ia.tolist() == [0, 1, 2, 3] and ib.tolist() == [0, 1, 2, 3]
    # two a near one b: only the nearer keeps it
    ia, ib = match_stamps(np.array([0, 3], np.int64), np.array([2], np.int64), tolerance_ns=5)
    assert ia.tolist() == [1] and ib.tolist() == [0]


def test_separate_files_merged_by_timestamp(tmp_path: Path) -> None:
    acc = "t,x,y,z\n" + "".join(f"{k * 0.005:.6f},0,0,9.8\n" for k in range(10))
    gyr = "t,x,y,z\n" + "".join(
        f"{k * 0.005 + (0.00002 if k == 4 else 0):.6f},0,0,0.1\n" for k in range(11)
    )
    (tmp_path / "acc.csv").write_text(acc)
    (tmp_path / "gyr.csv").write_text(gyr)
    base = """[time]
column = "t"
unit = "s"
[imu]
{tol}
[imu.accel]
file = "acc.csv"
columns = ["x", "y", "z"]
unit = "m/s^2"
[imu.gyro]
file = "gyr.csv"
columns = ["x", "y", "z"]
unit = "rad/s"
"""
    m = tmp_path / "m.toml"
    m.write_text(base.format(tol=""))
    s = import_csv(m)
    assert len(s.imu) == 9  # one stamp 20 us off: dropped without a tolerance
    assert "dropped 1 accelerometer and 2 gyro samples" in s.metadata.notes
    m.write_text(base.format(tol="match_tolerance_s = 0.0001"))
    s = import_csv(m)
    assert len(s.imu) == 10
    assert s.imu.stamp_ns[4] == 20_000_000  # the accelerometer's stamp is kept
    assert "no utc_offset_s" in s.metadata.notes and s.metadata.started_at == ""


def test_raw_counts_scale_and_offset(tmp_path: Path) -> None:
    (tmp_path / "raw.csv").write_text(
        "t_s,a1,a2,a3,g1,g2,g3\n0.0,32768,36768,28768,32768,32768,39026\n"
        "0.01,32768,32768,32768,32768,32768,32768\n"
    )
    (tmp_path / "m.toml").write_text("""[time]
column = "t_s"
[imu.accel]
file = "raw.csv"
columns = ["a1", "a2", "a3"]
unit = "g"
offset = 32768
scale = [0.00025, 0.00025, 0.0005]
[imu.gyro]
file = "raw.csv"
columns = ["g1", "g2", "g3"]
unit = "rad/s"
offset = 32768
scale = 0.000159795
""")
    s = import_csv(tmp_path / "m.toml")
    np.testing.assert_allclose(
        s.imu.specific_force[0], [0, STANDARD_GRAVITY, -2 * STANDARD_GRAVITY]
    )
    np.testing.assert_allclose(s.imu.angular_rate[0], [0, 0, 6258 * 0.000159795])


# ---- error paths: each names the file, the line and the column (or key) ----------------------
def _error(path: Path) -> str:
    with pytest.raises(InputError) as info:
        import_csv(path)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize(
    ("edit", "expect"),
    [
        (
            lambda m: m.replace('unit = "g"', 'unit = "furlongs"'),
            ["m.toml:20:", "[imu.accel] unit", "unknown unit 'furlongs'"],
        ),
        (
            lambda m: m.replace('columns = ["ax", "ay", "az"]', 'columns = ["ax", "ay"]'),
            ["m.toml:19:", "[imu.accel] columns", "expected 3 column(s), got 2"],
        ),
        (
            lambda m: m.replace('axes = ["x", "-y", "-z"]', 'axes = ["x", "y", "-z"]'),
            ["m.toml:16:", "[imu] axes", "reflection"],
        ),
        (
            lambda m: m.replace('kind = "drive"', 'kind = "commute"'),
            ["m.toml:4:", "[session] kind"],
        ),
        (lambda m: m.replace('topic = "gps"', 'topic = "radar"'), ["m.toml:26:", "[speed] topic"]),
        (
            lambda m: m.replace("resolution = 1.0", "resolutoin = 1.0"),
            ["m.toml:30:", "[speed] resolutoin", "unknown key"],
        ),
        (lambda m: m.replace('unit = "ms"', 'unit = "fortnights"'), ["m.toml:13:", "[time] unit"]),
        (lambda m: m.replace("[imu.gyro]", "[imu.gyroscope]"), ["m.toml:21:", "[imu] gyroscope"]),
        (
            lambda m: m.replace("latitude_deg = 45.0", 'latitude_deg = "north"'),
            ["m.toml:7:", "[session] latitude_deg"],
        ),
        (
            lambda m: m.replace("utc_offset_s = 1700000000.5", "utc_offset_s = 17 00"),
            ["m.toml:14:", "not valid TOML"],
        ),
    ],
)
def test_mapping_errors(tmp_path: Path, edit, expect: list[str]) -> None:
    msg = _error(write(tmp_path, edit(MAPPING)))
    for part in expect:
        assert part in msg, msg


def test_mapping_missing_imu(tmp_path: Path) -> None:
    msg = _error(write(tmp_path, MAPPING.split("[imu]")[0]))
    assert "m.toml" in msg and "missing [imu] table" in msg


def test_unreadable_mapping(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="cannot read mapping"):
        load_mapping(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    ("imu", "expect"),
    [
        (
            IMU_CSV.replace("1010,0.5", "1010,abc"),
            ["imu.csv:3:", "column 'ax'", "'abc' is not a number"],
        ),
        (
            IMU_CSV.replace("1020,0.0,-0.5,1.0,", "1020,0.0,-0.5,"),
            ["imu.csv:4:", "expected 7 fields, got 6"],
        ),
        (
            IMU_CSV.replace("1020,0.0,-0.5,1.0", "1020,0.0,,1.0"),
            ["imu.csv:4:", "column 'ay'", "empty value"],
        ),
        (
            IMU_CSV.replace("1020,", "1005,"),
            ["imu.csv:4:", "column 'time_ms'", "does not increase"],
        ),
        (IMU_CSV.replace("ay,", "a_y,"), ["imu.csv:1:", "no column 'ay'", "[imu.accel]"]),
        (IMU_CSV.replace("1030,0.0", "1030,inf"), ["imu.csv:5:", "column 'ax'", "not a finite"]),
        (IMU_CSV.replace("1010,0.5,0.0,1.0", "\n1010,0.5,0.0,x"), ["imu.csv:4:", "column 'az'"]),
    ],
)
def test_csv_errors(tmp_path: Path, imu: str, expect: list[str]) -> None:
    msg = _error(write(tmp_path, imu=imu))
    for part in expect:
        assert part in msg, msg


def test_drop_empty(tmp_path: Path) -> None:
    mapping = MAPPING.replace('unit = "km/h"', 'unit = "km/h"\ndrop_empty = true')
    s = import_csv(write(tmp_path, mapping, speed=SPEED_CSV + "1030,,gps\n"))
    assert len(s.speed[topics.GPS_SPEED]) == 2


def test_where_leaves_nothing(tmp_path: Path) -> None:
    msg = _error(write(tmp_path, MAPPING.replace('kind = "gps"', 'kind = "glonass"')))
    assert "speed.csv" in msg and "no rows left" in msg


@pytest.mark.parametrize(
    "output, message",
    [
        ("out.csv", "out.csv: a session file must end in .mcap (imulog process finds *.mcap)"),
        ("/proc/x/a.mcap", "/proc/x/a.mcap: cannot write: cannot create the folder /proc/x"),
        ("/sys/a.mcap", "/sys/a.mcap: cannot write: "),
    ],
)
def test_bad_outputs_are_one_line_naming_the_output(tmp_path: Path, output, message) -> None:
    mapping = write(tmp_path)
    target = output if output.startswith("/") else str(tmp_path / output)
    result = CliRunner().invoke(cli, ["import", "csv", str(mapping), "-o", target])
    assert result.exit_code == 2, result.output
    assert result.output.count("\n") == 1 and message in result.output, result.output
    assert ".tmp" not in result.output  # the temporary file is not the user's business
    assert sorted(p.name for p in tmp_path.iterdir()) == ["imu.csv", "m.toml", "speed.csv"]
