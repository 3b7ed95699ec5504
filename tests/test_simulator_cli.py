"""``imulog simulate``: writes what it says, reads back, and reports bad options in one line."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from imulog.cli.main import cli
from imulog.recorder.simulation import read_truth
from imulog.schemas.reader import read_session


def test_simulate_drive_writes_session_and_truth(tmp_path):
    out = tmp_path / "d.mcap"
    args = ["simulate", "drive", "-o", str(out), "--speed", "50", "--distance", "600",
            "--static-time", "5", "--grade", "1", "--tilt", "0.5", "--stops", "1", "--seed", "4"]  # fmt: skip
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert str(out) in result.output and "samples" in result.output
    session = read_session(out)
    truth, params = read_truth(out)
    assert session.metadata.kind == "drive"
    np.testing.assert_array_equal(truth.column("stamp_ns").to_numpy(), session.imu.stamp_ns)
    assert truth.column("distance").to_numpy()[-1] == pytest.approx(600.0, abs=1e-6)
    assert params["scenario"]["speed_kmh"] == 50 and params["seed"] == 4
    assert (tmp_path / "d.mcap.truth.parquet").is_file()


def test_simulate_calibration_short(tmp_path):
    out = tmp_path / "c.mcap"
    result = CliRunner().invoke(cli, ["simulate", "calibration", "-o", str(out),
                                      "--repetitions", "1", "--hold", "2", "--rate", "50"])  # fmt: skip
    assert result.exit_code == 0, result.output
    session = read_session(out)
    assert session.metadata.kind == "calibration" and session.metadata.rate_hz == 50.0
    assert list(session.events.label).count("moving") == 5


@pytest.mark.parametrize(
    "args",
    [
        ["drive", "--speed", "75", "--distance", "40"],
        ["calibration", "--speed", "40"],
        ["drive", "--started-at", "yesterday"],
    ],
)
def test_bad_options_are_one_line_errors(tmp_path, args):
    out = tmp_path / "x.mcap"
    result = CliRunner().invoke(cli, ["simulate", args[0], "-o", str(out), *args[1:]])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and "error" in result.output
    assert "Traceback" not in result.output
    assert not out.exists()
