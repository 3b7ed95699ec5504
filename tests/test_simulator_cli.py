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
    args = [
        "simulate",
        "drive",
        "-o",
        str(out),
        "--speed",
        "50",
        "--distance",
        "600",
        "--static-time",
        "5",
        "--grade",
        "1",
        "--tilt",
        "0.5",
        "--stops",
        "1",
        "--seed",
        "4",
    ]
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
    result = CliRunner().invoke(
        cli,
        [
            "simulate",
            "calibration",
            "-o",
            str(out),
            "--repetitions",
            "1",
            "--hold",
            "2",
            "--rate",
            "50",
        ],
    )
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
        ["drive", "--static-time", "-1"],
        ["drive", "--end-static-time", "-5"],
        ["drive", "--stop-time", "-1", "--stops", "1"],
        ["drive", "--stops", "-1"],
        ["drive", "--distance", "-750"],
        ["drive", "--speed", "0"],
        ["drive", "--rate", "1e7"],
        ["drive", "--rate", "0"],
        ["calibration", "--hold", "0"],
        ["calibration", "--repetitions", "0"],
    ],
)
def test_bad_options_are_one_line_errors(tmp_path, args):
    out = tmp_path / "x.mcap"
    result = CliRunner().invoke(cli, ["simulate", args[0], "-o", str(out), *args[1:]])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and "error" in result.output
    assert "Traceback" not in result.output
    assert not out.exists()


def test_bad_speedup_is_named(tmp_path):
    result = CliRunner().invoke(
        cli, ["simulate", "drive", "--serve", "imucsv", "--speedup", "fast"]
    )
    assert result.exit_code == 2
    assert result.output == "imulog: error: --speedup: expected e.g. 10x or max, got 'fast'\n"


TINY = ["calibration", "--repetitions", "1", "--hold", "2", "--rate", "20"]


def test_existing_output_needs_force(tmp_path):
    out = tmp_path / "c.mcap"
    runner = CliRunner()
    assert runner.invoke(cli, ["simulate", *TINY, "-o", str(out)]).exit_code == 0
    before = out.read_bytes()
    again = runner.invoke(cli, ["simulate", *TINY, "--seed", "1", "-o", str(out)])
    assert again.exit_code == 2 and again.output.count("\n") == 1
    assert f"{out}: exists; choose another name or pass --force" in again.output
    assert out.read_bytes() == before
    out.unlink()  # the truth file alone is protected too
    truth = tmp_path / "c.mcap.truth.parquet"
    alone = runner.invoke(cli, ["simulate", *TINY, "-o", str(out)])
    assert alone.exit_code == 2 and f"{truth}: exists" in alone.output and not out.exists()
    forced = runner.invoke(cli, ["simulate", *TINY, "--seed", "1", "-o", str(out), "--force"])
    assert forced.exit_code == 0, forced.output
    assert read_truth(out)[1]["seed"] == 1


def test_paper_does_not_overwrite_without_force(tmp_path):
    (tmp_path / "calibration.mcap").write_bytes(b"someone's session")
    result = CliRunner().invoke(cli, ["simulate", "paper", "-o", str(tmp_path), "--hold", "1"])
    assert result.exit_code == 2 and "calibration.mcap: exists" in result.output
    assert (tmp_path / "calibration.mcap").read_bytes() == b"someone's session"


@pytest.mark.parametrize(
    "output, message",
    [
        ("drive.dat", "drive.dat: a session file must end in .mcap (imulog process finds *.mcap)"),
        ("/proc/x/a.mcap", "/proc/x/a.mcap: cannot write: cannot create the folder /proc/x"),
        ("/sys/a.mcap", "/sys/a.mcap: cannot write: "),
    ],
)
def test_bad_outputs_are_one_line_naming_the_output(tmp_path, output, message):
    target = str(tmp_path / output) if not output.startswith("/") else output
    result = CliRunner().invoke(cli, ["simulate", *TINY, "-o", target])
    assert result.exit_code == 2, result.output
    assert result.output.count("\n") == 1 and message in result.output, result.output
    assert ".tmp" not in result.output
