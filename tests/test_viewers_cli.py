"""``imulog view`` where it cannot show anything: one line naming the alternatives, exit code 2,
no traceback; and the display check itself."""

from __future__ import annotations

import ast
import socket
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from imulog.cli.common import EXIT_USER_ERROR
from imulog.cli.main import cli
from imulog.schemas.writer import write_session
from imulog.viewers.errors import ViewerError
from imulog.viewers.spawn import Target, _save_reason, display_available
from imulog.viewers.view import view
from tests.conftest import REPO, make_session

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
    line = one_line_error(result.output)
    assert "is a calibration session, not a drive session" in line
    assert "a drive session (.mcap)" in line and f"imulog calibrate {path}" in line
    assert not list(tmp_path.glob("*.rrd"))


def test_save_must_be_an_rrd_and_never_replaces_a_session(session_file: Path) -> None:
    """``--save good.mcap`` once replaced a session with a recording: a name not ending in .rrd
    is refused, with or without --force, and the session is untouched."""
    before = session_file.read_bytes()
    other = session_file.with_name("good.mcap")
    other.write_bytes(before)
    for extra in ([], ["--force"]):
        result = CliRunner().invoke(cli, ["view", str(session_file), "--save", str(other), *extra])
        assert result.exit_code == EXIT_USER_ERROR
        line = one_line_error(result.output)
        assert line.startswith(f"imulog: error: {other}: ") and "ending in .rrd" in line
    assert other.read_bytes() == before == session_file.read_bytes()


def test_save_keeps_an_existing_rrd_unless_forced(session_file: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "old.rrd"
    rrd.write_bytes(b"an older recording")
    result = CliRunner().invoke(cli, ["view", str(session_file), "--save", str(rrd)])
    assert result.exit_code == EXIT_USER_ERROR
    assert "exists; give --force to replace it" in one_line_error(result.output)
    assert rrd.read_bytes() == b"an older recording"
    result = CliRunner().invoke(cli, ["view", str(session_file), "--save", str(rrd), "--force"])
    assert result.exit_code == 0, result.output
    assert rrd.read_bytes()[:4] == b"RRF2"  # rerun's file magic
    assert not list(tmp_path.glob(".*.tmp"))


def test_force_needs_save(session_file: Path) -> None:
    result = CliRunner().invoke(cli, ["view", str(session_file), "--force"])
    assert result.exit_code == EXIT_USER_ERROR
    assert "--force applies to --save only" in one_line_error(result.output)


@linux_only
@pytest.mark.skipif(not Path("/sys/kernel").is_dir(), reason="needs sysfs")
def test_save_where_it_cannot_be_written_names_the_rrd(session_file: Path) -> None:
    """sysfs refuses new files even to root (the case where rerun's own error named its
    temporary file): the line names the .rrd asked for."""
    target = "/sys/kernel/imulog-test.rrd"
    result = CliRunner().invoke(cli, ["view", str(session_file), "--save", target])
    assert result.exit_code == EXIT_USER_ERROR
    line = one_line_error(result.output)
    assert line.startswith(f"imulog: error: {target}: cannot write (")
    assert ".tmp" not in line


def test_rerun_save_error_names_the_rrd_not_its_temporary() -> None:
    err = RuntimeError(
        "Failed to create file: Permission denied (os error 13), path: /sys/.a.rrd.30802.9f3c1a2b.tmp"
    )
    assert _save_reason(err) == "Permission denied"


def test_the_views_take_tables_not_sessions(session_file: Path, tmp_path: Path) -> None:
    """The library's ``view`` shows what the pipeline wrote; a session is processed by its
    caller (``imulog view FILE.mcap`` does it in the command) and no file is left behind."""
    with pytest.raises(ViewerError, match="is a session, not results"):
        view(session_file, Target.save(tmp_path / "x.rrd"))
    assert not list(tmp_path.glob("*.rrd")) and not list(tmp_path.glob(".*.tmp"))


def test_the_viewers_import_no_processing_code() -> None:
    """The viewers read the pipeline's tables: from ``imulog.pipeline`` they import the table
    definitions and the Parquet metadata keys, the trapezoid step (the live view) and the noise
    terms' names (the Allan plot), never a stage or the runner."""
    allowed = {"columns", "names", "parquet_io", "integrate", "noise"}
    for path in sorted((REPO / "viewers").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            if isinstance(node, ast.ImportFrom) and node.module == "imulog.pipeline":
                names = [f"imulog.pipeline.{a.name}" for a in node.names]
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for name in names:
                if name.startswith("imulog.pipeline."):
                    assert name.split(".")[2] in allowed, f"{path.name} imports {name}"
