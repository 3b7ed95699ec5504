"""Issue 13, item 7: the small things a new user trips over in record, recover, calibrate, import
and info, each with its test."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from recorder_support import imulog_command, synthetic_session
from test_reparse import raw_only_session

from imulog.cli.calibrate import calibrate
from imulog.cli.import_ import import_
from imulog.cli.info import info
from imulog.cli.recover import recover
from imulog.recorder.calibration_guide import CalibrationGuide, GuideMessage
from imulog.schemas.writer import write_session
from tests.conftest import REPO, SAMPLES

G = 9.81


def test_record_view_without_a_display_names_its_own_option(tmp_path):
    """`record --view` with no display: one line that offers --view-save (record's option), not
    --save or --serve-web (view's); before the device is opened."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    out = tmp_path / "drive.mcap"
    run = subprocess.run(
        imulog_command(
            "record",
            "-o",
            str(out),
            "--device",
            str(tmp_path / "ttyNONE"),
            "--protocol",
            "witmotion",
            "--view",
            "--no-keyboard",
        ),
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert "--view-save FILE.rrd" in lines[0]
    assert "--serve-web" not in lines[0] and "--save FILE" not in lines[0]
    assert not out.exists()


def test_recover_help_names_the_file_it_writes():
    result = CliRunner().invoke(recover, ["--help"])
    assert "drive.mcap -> drive.recovered.mcap" in " ".join(result.output.split())


def test_calibrate_checks_the_output_before_printing_anything(tmp_path):
    """-o afile/cal.json where afile is a file: exit 2, one line naming it, no table."""
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    result = CliRunner().invoke(
        calibrate, [str(SAMPLES / "calibration.mcap"), "-o", str(afile / "cal.json")]
    )
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [
        f"imulog: error: {afile / 'cal.json'}: cannot write there: {afile} is a file, not a folder"
    ]


def test_calibrate_json(tmp_path):
    """--json: the calibration as one JSON object (the paper's Table 1 values, SI), and -o is
    written too."""
    out = tmp_path / "cal.json"
    result = CliRunner().invoke(
        calibrate, [str(SAMPLES / "calibration.mcap"), "--json", "-o", str(out)]
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    assert doc["method"] == "six-position" and doc["output"] == str(out)
    # the simulated sample calibration has the paper's Table 1 biases (m/s^2)
    np.testing.assert_allclose(doc["bias"], [-0.1418, 0.2275, -0.1060], atol=0.005)
    assert json.loads(out.read_text())["bias"] == doc["bias"]


def test_import_csv_without_data_dir_says_where_it_looked(tmp_path):
    """A shared-data mapping imported from the repository without --data-dir: the message names
    the folder looked in and --data-dir."""
    mapping = REPO / "mappings" / "imu_tk_xsens_multiposition.toml"
    result = CliRunner().invoke(import_, ["csv", str(mapping), "-o", str(tmp_path / "x.mcap")])
    assert result.exit_code == 2
    (line,) = result.output.strip().splitlines()
    assert f"looked in {mapping.parent}" in line
    assert "give --data-dir FOLDER" in line


def test_info_on_raw_bytes_only_says_so_and_names_reparse(tmp_path):
    """A recording made with the wrong --protocol holds only /imu/raw_bytes: it is a session;
    info says it holds raw bytes only and names imulog reparse (exit 0)."""
    path = tmp_path / "wrong.mcap"
    write_session(path, raw_only_session("imucsv", synthetic_session(n=60)))
    result = CliRunner().invoke(info, [str(path)])
    assert result.exit_code == 0, result.output
    assert "not an imulog session" not in result.output
    warning = next(line for line in result.output.splitlines() if "WARNING" in line)
    assert "raw bytes only" in warning and f"imulog reparse {path} --protocol" in warning
    doc = json.loads(CliRunner().invoke(info, [str(path), "--json"]).output)
    assert doc["raw_bytes_only"] is True
    assert doc["topics"]["/imu/raw_bytes"]["count"] > 0


def test_info_event_times_are_seconds_and_iso_and_metadata_numbers_numbers():
    """The sample calibration's events: `end=<ns>` shows as seconds from the start (text) and as
    ISO in --json; the metadata's rate, latitude and height are numbers."""
    path = str(SAMPLES / "calibration.mcap")
    text = CliRunner().invoke(info, [path]).output
    assert "rep=1 end=59.983 s" in text
    assert "end=1273" not in text  # no raw ns
    doc = json.loads(CliRunner().invoke(info, [path, "--json"]).output)
    first = doc["events"][0]
    assert first["at"] == "2010-05-10T09:00:00.000Z"
    assert first["end"] == "2010-05-10T09:00:59.983Z" and first["end_s"] == 59.983
    meta = doc["metadata"]
    assert meta["rate_hz"] == 60.0 and meta["latitude_deg"] == 56.95 and meta["height_m"] == 10.0


def _still(orientation: tuple[float, float, float], seconds: float, t0: float, rate: float = 50.0):
    n = int(seconds * rate)
    t = (t0 + np.arange(n) / rate) * 1e9
    rng = np.random.default_rng(int(t0))
    return t.astype(np.int64), np.asarray(orientation) * G + rng.normal(0, 0.005, (n, 3))


def test_guided_calibration_orientation_warning_once_per_change():
    """Still for 40 s in a wrong orientation (z up while x up is asked), then 20 s in another
    wrong one (y up): one warning for each, not one every few seconds."""
    guide = CalibrationGuide(repetitions=1, hold_s=5.0)
    warnings = []
    for orientation, seconds, t0 in [((0, 0, 1), 40.0, 0.0), ((0, 1, 0), 20.0, 40.0)]:
        t, f = _still(orientation, seconds, t0)
        for k in range(0, len(t), 25):  # half a second at a time, as the recorder's batches
            out = guide.update(t[k : k + 25], f[k : k + 25])
            warnings += [o.text for o in out if isinstance(o, GuideMessage) and o.warning]
    assert len(warnings) == 2, warnings
    assert "+Z axis pointing up" in warnings[0] and "+Y axis pointing up" in warnings[1]


@pytest.mark.parametrize("nag_s", [2.0])
def test_guided_calibration_can_still_remind(nag_s):
    """nag_s given: the same wrong orientation is pointed out again that often."""
    guide = CalibrationGuide(repetitions=1, hold_s=5.0, nag_s=nag_s)
    t, f = _still((0, 0, 1), 11.0, 0.0)
    out = guide.update(t, f)
    assert 4 <= sum(isinstance(o, GuideMessage) and o.warning for o in out) <= 6


def test_recover_default_copy_is_not_counted_twice(tmp_path):
    """The copy `imulog recover` writes by default is named so that `imulog process` takes it
    for its original (tests/test_newuser_process.py shows process doing so)."""
    src = tmp_path / "drive.mcap"
    src.write_bytes((SAMPLES / "drive_40kmh.mcap").read_bytes())
    result = CliRunner().invoke(recover, [str(src)])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "drive.recovered.mcap").is_file()
    assert (
        Path(result.output.split("wrote ")[1].split(" (")[0]) == tmp_path / "drive.recovered.mcap"
    )
