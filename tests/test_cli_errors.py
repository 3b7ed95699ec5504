"""Bad command lines: every click usage error is one line on stderr (``imulog: error: <command>:
<what is wrong> (<command> --help)``), exit code 2, no traceback; ``--help`` and ``--version``
are as click makes them. Run as a user runs them, through ``python -m imulog.cli``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from imulog.cli.common import EXIT_USER_ERROR
from imulog.cli.main import OneLineUsageError, cli
from tests.conftest import SAMPLES

DRIVE = str(SAMPLES / "drive_40kmh.mcap")
PROG = "python -m imulog.cli"

#: (case id, arguments, command named in the line, what the line must say)
CASES = [
    (
        "missing-path",
        ["process", "nope"],
        "process",
        "Invalid value for 'FOLDER': Path 'nope' does not exist.",
    ),
    ("jobs-0", ["process", "-j", "0", str(SAMPLES)], "process", "'-j' / '--jobs': 0 is not in"),
    ("no-such-option", ["process", "--bogus", str(SAMPLES)], "process", "No such option '--bogus'"),
    ("missing-argument", ["calibrate"], "calibrate", "Missing argument 'SESSION'."),
    (
        "negative-duration",
        ["record", "--duration", "-5", "x.mcap"],
        "record",
        "Invalid value for '--duration': -5",
    ),
    (
        "bad-choice",
        ["process", "--method", "foo", str(SAMPLES)],
        "process",
        "Invalid value for '--method': 'foo' is not one of",
    ),
    (
        "port-too-big",
        ["view", "--port", "99999", DRIVE],
        "view",
        "Invalid value for '--port': 99999 is not in the range 1<=x<=65535.",
    ),
    ("web-port-0", ["view", "--web-port", "0", DRIVE], "view", "'--web-port': 0 is not in"),
    ("no-such-command", ["frob"], "", "No such command 'frob'."),
    ("group-option", ["--bogus"], "", "No such option '--bogus'"),
]


def _python_m(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "imulog.cli", *args],
        cwd=cwd,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


@pytest.fixture(scope="module")
def ran(tmp_path_factory) -> dict[str, tuple[int, str, str]]:
    """Every case (and --help, --version) run at once, as separate processes: case id ->
    (exit code, stdout, stderr)."""
    cwd = tmp_path_factory.mktemp("cwd")
    cases = {name: args for name, args, _, _ in CASES}
    cases |= {"help": ["process", "--help"], "version": ["--version"]}
    procs = {name: _python_m(args, cwd) for name, args in cases.items()}
    out = {}
    for name, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=60)
        out[name] = (proc.returncode, stdout, stderr)
    return out


@pytest.mark.parametrize(
    ("name", "command", "says"), [(c[0], c[2], c[3]) for c in CASES], ids=[c[0] for c in CASES]
)
def test_usage_error_is_one_line(ran, name: str, command: str, says: str) -> None:
    code, stdout, stderr = ran[name]
    assert code == EXIT_USER_ERROR, stderr
    assert stdout == ""
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    line = lines[0]
    prefix = f"imulog: error: {command}: " if command else "imulog: error: "
    assert line.startswith(prefix), line
    assert says in line
    assert line.endswith(f"({PROG}{' ' + command if command else ''} --help)"), line
    assert "Usage:" not in line and "Traceback" not in stderr


def test_help_and_version_unchanged(ran) -> None:
    code, stdout, stderr = ran["help"]
    assert code == 0 and stderr == ""
    assert stdout.startswith(f"Usage: {PROG} process [OPTIONS] FOLDER")
    code, stdout, stderr = ran["version"]
    assert code == 0 and stderr == "" and stdout.startswith("imulog, version ")


def test_nested_command_names_its_path() -> None:
    result = CliRunner().invoke(cli, ["import", "csv", "--nope"], prog_name="imulog")
    assert result.exit_code == EXIT_USER_ERROR
    assert result.output.strip().startswith("imulog: error: import csv: No such option '--nope'")
    assert result.output.strip().endswith("(imulog import csv --help)")


def test_without_standalone_mode(tmp_path: Path) -> None:
    """``main(standalone_mode=False)``: ``ctx.exit`` still returns its code, a usage error is
    raised (still a ``click.UsageError``), a command's ``fail`` still exits with its code."""
    assert cli.main(["--version"], standalone_mode=False) == 0
    assert cli.main(["process", "--help"], standalone_mode=False) == 0
    with pytest.raises(click.UsageError) as caught:
        cli.main(["process", str(tmp_path / "nope")], standalone_mode=False)
    assert isinstance(caught.value, OneLineUsageError) and caught.value.exit_code == 2
    with pytest.raises(SystemExit) as exited:
        cli.main(["calibrate", DRIVE, "-o", str(tmp_path / "cal.txt")], standalone_mode=False)
    assert exited.value.code == EXIT_USER_ERROR
