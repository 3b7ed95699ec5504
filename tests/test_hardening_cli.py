"""Bad input at the command line (issue 14, items 6, 7, 8 and 11): every one a single line naming
what is wrong, and nothing replaced, exposed or echoed that should not be."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from imulog.schemas import SessionMetadata, read_session, write_session
from tests.conftest import SAMPLES, make_session


def imulog(*args: str, timeout: float = 120, **kw: object) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "imulog.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        **kw,
    )


def one_error_line(proc: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("imulog: error: "), proc.stderr
    return lines[0]


# ---- item 6: import csv --------------------------------------------------------------------------
IMU_CSV = "time_s,ax,ay,az,gx,gy,gz\n" + "".join(
    f"{t / 100:.2f},0.1,0.2,9.8,0.01,0.02,0.03\n" for t in range(50)
)
MAPPING = """
[time]
column = "time_s"
unit = "s"
utc_offset_s = {offset}

[imu]
match_tolerance_s = {tolerance}

[imu.accel]
file = "{file}"
columns = ["ax", "ay", "az"]
unit = "m/s^2"
scale = {scale}
offset = {offset_value}

[imu.gyro]
file = "imu.csv"
columns = ["gx", "gy", "gz"]
unit = "rad/s"
{extra}
"""


def mapping(
    tmp_path: Path,
    *,
    offset="1.7e9",
    tolerance="0.0",
    file="imu.csv",
    scale="1.0",
    offset_value="0.0",
    extra="",
    csv=IMU_CSV,
) -> Path:
    (tmp_path / "imu.csv").write_text(csv)
    path = tmp_path / "m.toml"
    path.write_text(
        MAPPING.format(
            offset=offset,
            tolerance=tolerance,
            file=file,
            scale=scale,
            offset_value=offset_value,
            extra=extra,
        )
    )
    return path


@pytest.mark.parametrize(
    ("fields", "key"),
    [
        ({"offset": "inf"}, "utc_offset_s"),
        ({"offset": "nan"}, "utc_offset_s"),
        ({"offset": "1e300"}, "utc_offset_s"),
        ({"offset": str(2**63 - 1)}, "utc_offset_s"),
        ({"tolerance": "inf"}, "match_tolerance_s"),
        ({"tolerance": "nan"}, "match_tolerance_s"),
        ({"tolerance": "1e300"}, "match_tolerance_s"),
        ({"scale": "inf"}, "scale"),
        ({"scale": "nan"}, "scale"),
        ({"offset_value": "-inf"}, "offset"),
        (
            {
                "extra": '[[speed]]\ntopic = "gps"\nfile = "imu.csv"\ncolumn = "ax"\nunit = "m/s"\n'
                "where = 5"
            },
            "where",
        ),
        ({"file": "/etc/shadow"}, "file"),
        ({"file": "../outside.csv"}, "file"),
    ],
)
def test_import_refuses_bad_numbers_and_paths_naming_the_key(tmp_path, fields, key):
    """Item 6: a number that is not finite or in range, a `where` that is not a table, a CSV
    path outside the data folder: one line naming the key; no output written."""
    (tmp_path / "outside.csv").write_text(IMU_CSV)
    data = tmp_path / "data"
    data.mkdir()
    m = mapping(data, **fields)
    out = tmp_path / "out.mcap"
    line = one_error_line(imulog("import", "csv", str(m), "-o", str(out)))
    assert key in line and str(m) in line
    assert not out.exists()
    assert "root:" not in line


def test_import_rejects_deep_arrays_one_row_and_huge_stamps(tmp_path):
    """Item 6: a 5,000-deep array, a one-row CSV, stamps near int64 max: one line each, and
    nothing written."""
    out = tmp_path / "out.mcap"
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    one_error_line(imulog("import", "csv", str(deep), "-o", str(out)))
    one_row = mapping(tmp_path, csv="time_s,ax,ay,az,gx,gy,gz\n0.0,0.1,0.2,9.8,0.01,0.02,0.03\n")
    assert "at least 2" in one_error_line(imulog("import", "csv", str(one_row), "-o", str(out)))
    huge = "time_s,ax,ay,az,gx,gy,gz\n" + "".join(
        f"{9.2e9 + t},0.1,0.2,9.8,0.01,0.02,0.03\n" for t in range(3)
    )
    big = mapping(tmp_path, offset="0.0", csv=huge)
    assert "out of range" in one_error_line(imulog("import", "csv", str(big), "-o", str(out)))
    assert not out.exists()


def test_import_with_an_explicit_outside_path_still_works(tmp_path):
    """Item 6: the mapping may say the CSV is elsewhere; then it is read."""
    (tmp_path / "imu.csv").write_text(IMU_CSV)
    data = tmp_path / "data"
    data.mkdir()
    m = mapping(data, file=str(tmp_path / "imu.csv"))
    m.write_text("allow_outside_data_folder = true\n" + m.read_text())
    out = tmp_path / "out.mcap"
    proc = imulog("import", "csv", str(m), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert len(read_session(out).imu) == 50


# ---- item 7: simulate --serve --link --------------------------------------------------------------
@pytest.mark.parametrize("kind", ["file", "folder", "symlink elsewhere"])
def test_serve_link_refuses_to_replace_what_is_not_its_own(tmp_path, kind):
    """Item 7: --link naming a regular file (or a folder, or a symlink to a file) is refused in
    one line, and left as it was."""
    link = tmp_path / "imu"
    if kind == "file":
        link.write_text("precious")
    elif kind == "folder":
        link.mkdir()
    else:
        (tmp_path / "target").write_text("precious")
        link.symlink_to(tmp_path / "target")
    proc = imulog(
        "simulate",
        "drive",
        "--serve",
        "imucsv",
        "--link",
        str(link),
        "--speedup",
        "max",
        timeout=60,
    )
    line = one_error_line(proc)
    assert str(link) in line
    assert "not an emulator's symlink" in line or kind == "folder"  # click refuses a folder
    if kind == "file":
        assert link.read_text() == "precious" and not link.is_symlink()
    elif kind == "folder":
        assert link.is_dir() and not link.is_symlink()
    else:
        assert os.readlink(link) == str(tmp_path / "target")


def test_serve_link_replaces_its_own_stale_symlink(tmp_path):
    """Item 7: a symlink to a pseudo-terminal (an earlier emulator's) is taken over."""
    from imulog.recorder.simulation.emulator import Emulator

    link = tmp_path / "imu"
    link.symlink_to("/dev/pts/999")
    emulator = Emulator([(0, b"x")], link=link, rate=float("inf"), hold_open=False)
    emulator.start_serving()
    try:
        assert os.readlink(link) == emulator.slave_path
    finally:
        emulator.stop()
        emulator.join(5)
    assert not os.path.lexists(link)  # its own symlink is removed when it stops


# ---- item 8: view --serve-web ---------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening_addresses(port: int) -> set[str]:
    """The local addresses LISTEN sockets on ``port`` are bound to (Linux /proc/net/tcp*)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, _remote, state = line.split()[1:4]
            addr, hexport = local.split(":")
            if int(hexport, 16) == port and state == "0A":
                found.add(addr)
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/net")
@pytest.mark.parametrize("bind", [None, "0.0.0.0"])
def test_serve_web_listens_on_loopback_unless_told(tmp_path, bind):
    """Item 8: by default both the web viewer and the data server listen on 127.0.0.1 only
    (and the printed address is that one); --bind 0.0.0.0 shares them, with a warning."""
    web, grpc = _free_port(), _free_port()
    args = [
        sys.executable,
        "-m",
        "imulog.cli",
        "view",
        str(SAMPLES / "drive_40kmh.mcap"),
        "--serve-web",
        "--port",
        str(grpc),
        "--web-port",
        str(web),
    ]
    if bind:
        args += ["--bind", bind]
    proc = subprocess.Popen(
        args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        announced = proc.stdout.readline()
        assert "serving rerun's web viewer" in announced, proc.stderr.read()
        deadline = time.monotonic() + 20
        while not (_listening_addresses(web) and _listening_addresses(grpc)):
            assert time.monotonic() < deadline
            time.sleep(0.1)
        loopback = {"0100007F"}
        if bind is None:
            assert _listening_addresses(web) == loopback
            assert _listening_addresses(grpc) == loopback
            assert f"http://localhost:{web}/" in announced
        else:
            assert _listening_addresses(web) == {"00000000"}
            assert _listening_addresses(grpc) == {"00000000"}
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err = proc.stderr.read()
    assert ("warning: --bind 0.0.0.0" in err) == (bind is not None), err


# ---- item 11 ---------------------------------------------------------------------------------------
def test_info_escapes_control_characters_of_the_metadata(tmp_path):
    """Item 11: metadata holding a terminal escape sequence and a newline is printed escaped."""
    s = make_session(n=120)
    s.metadata = SessionMetadata(
        kind="drive",
        vehicle="car\x1b[2J\x1b]0;owned\x07",
        notes="line one\nline two",
        sensor="x\u202ey",
    )
    path = tmp_path / "meta.mcap"
    write_session(path, s)
    proc = imulog("info", str(path))
    assert proc.returncode == 0, proc.stderr
    assert "\x1b" not in proc.stdout and "\x07" not in proc.stdout and "\u202e" not in proc.stdout
    assert "car\\x1b[2J" in proc.stdout and "line one\\nline two" in proc.stdout
    assert json.loads(imulog("info", "--json", str(path)).stdout)["metadata"]["notes"] == (
        "line one\nline two"
    )


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("scale_factor", [-1.0, 0.0, 0.0]),
        ("scale_factor", [1e308, 0.0, 0.0]),
        ("bias", [None, 0.1, 0.1]),
        ("bias", ["nan", 0.0, 0.0]),
    ],
)
def test_an_unusable_calibration_json_is_refused_at_load(tmp_path, field, value):
    """Item 11: scale factor -1 or 1e308, or a NaN bias: one line naming the file and the value,
    before any drive is processed."""
    good = tmp_path / "cal.json"
    proc = imulog("calibrate", str(SAMPLES / "calibration.mcap"), "-o", str(good))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(good.read_text())
    doc[field] = [float(v) if v == "nan" else v for v in value]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    drive = tmp_path / "in"
    drive.mkdir()
    (drive / "d.mcap").write_bytes((SAMPLES / "drive_40kmh.mcap").read_bytes())
    out = tmp_path / "out"
    line = one_error_line(imulog("process", str(drive), "-o", str(out), "--calibration", str(bad)))
    assert str(bad) in line and field.split("_")[0] in line
    assert not (out / "summary.parquet").exists()
    line = one_error_line(
        imulog(
            "view",
            str(drive / "d.mcap"),
            "--calibration",
            str(bad),
            "--save",
            str(tmp_path / "v.rrd"),
        )
    )
    assert str(bad) in line


def test_a_file_name_with_a_newline_keeps_the_error_on_one_line(tmp_path):
    """Item 11: the one-line error stays one line (the newline is shown as \\n)."""
    bad = tmp_path / "bad\nname.mcap"
    bad.write_bytes(b"not a session at all")
    line = one_error_line(imulog("info", str(bad)))
    assert "bad\\nname.mcap" in line
    line = one_error_line(imulog("recover", str(bad)))
    assert "bad\\nname.mcap" in line
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "x\ny.mcap").write_bytes(b"garbage")
    proc = imulog("process", str(folder), "-o", str(tmp_path / "out"), "-j", "1")
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("imulog: error:")]
    assert len(errors) == 1 and re.search(r"x\\ny\.mcap", errors[0]), proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
