"""``imulog view`` where it cannot show anything: one line naming the alternatives, exit code 2,
no traceback; and the display check itself."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from imulog.cli.common import EXIT_USER_ERROR
from imulog.cli.main import cli
from imulog.schemas.writer import write_session
from imulog.viewers.spawn import display_available
from tests.conftest import make_session

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="DISPLAY is Linux's")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def one_line_error(output: str) -> str:
    lines = [line for line in output.splitlines() if line.strip()]
    assert len(lines) == 1, output
    assert "Traceback" not in output
    assert lines[0].startswith("imulog: error: ")
    return lines[0]


@pytest.mark.parametrize(
    ("environ", "platform", "expected"),
    [
        ({}, "linux", False),
        ({"DISPLAY": ""}, "linux", False),
        ({"DISPLAY": ":0"}, "linux", True),
        ({"WAYLAND_DISPLAY": "wayland-0"}, "linux", True),
        ({}, "freebsd14", False),
        ({}, "darwin", True),
        ({}, "win32", True),
    ],
)
def test_display_available(environ: dict[str, str], platform: str, expected: bool) -> None:
    assert display_available(environ, platform) is expected


@linux_only
def test_no_display_says_so_and_names_the_alternatives(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = CliRunner().invoke(cli, ["view", str(tmp_path)])
    assert result.exit_code == EXIT_USER_ERROR
    line = one_line_error(result.output)
    assert "no display" in line and "DISPLAY" in line
    assert "--save FILE.rrd" in line and "--serve-web" in line


@pytest.fixture
def session_file(tmp_path: Path) -> Path:
    path = tmp_path / "drive.mcap"
    write_session(path, make_session())
    return path


@linux_only
def test_viewer_that_cannot_start_says_so(
    session_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A display, but no ``rerun`` executable on PATH: rerun's spawn fails; the message says so
    and names the alternatives too."""
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setenv("PATH", str(tmp_path / "no-bin"))
    result = CliRunner().invoke(cli, ["view", str(session_file), "--port", str(free_port())])
    assert result.exit_code == EXIT_USER_ERROR
    line = one_line_error(result.output)
    assert "could not be started" in line
    assert "--save FILE.rrd" in line and "--serve-web" in line


def test_connect_to_nothing(session_file: Path) -> None:
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    result = CliRunner().invoke(cli, ["view", str(session_file), "--connect", url])
    assert result.exit_code == EXIT_USER_ERROR
    assert "no rerun viewer answers there" in one_line_error(result.output)


def test_one_target_only(session_file: Path, tmp_path: Path) -> None:
    result = CliRunner().invoke(
        cli, ["view", str(session_file), "--save", str(tmp_path / "x.rrd"), "--serve-web"]
    )
    assert result.exit_code == EXIT_USER_ERROR
    assert "at most one of --save, --connect, --serve-web" in result.output
    assert not (tmp_path / "x.rrd").exists()


def test_sessions_folder_is_not_results(session_file: Path, tmp_path: Path) -> None:
    result = CliRunner().invoke(cli, ["view", str(tmp_path), "--save", str(tmp_path / "x.rrd")])
    assert result.exit_code == EXIT_USER_ERROR
    assert "holds sessions, not results: run `imulog process" in one_line_error(result.output)
    assert not list(tmp_path.glob("*.rrd")) and not list(tmp_path.glob(".*.tmp"))


def test_save_into_missing_folder(session_file: Path, tmp_path: Path) -> None:
    result = CliRunner().invoke(
        cli, ["view", str(session_file), "--save", str(tmp_path / "nope" / "x.rrd")]
    )
    assert result.exit_code == EXIT_USER_ERROR
    assert "its folder does not exist" in one_line_error(result.output)


def test_calibration_session_is_not_a_drive(tmp_path: Path) -> None:
    session = make_session()
    session.metadata.kind = "calibration"
    path = tmp_path / "cal.mcap"
    write_session(path, session)
    result = CliRunner().invoke(cli, ["view", str(path), "--save", str(tmp_path / "x.rrd")])
    assert result.exit_code == EXIT_USER_ERROR
    assert "is a calibration session, not a drive" in one_line_error(result.output)
    assert not list(tmp_path.glob("*.rrd"))
