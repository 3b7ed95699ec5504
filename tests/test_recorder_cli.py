"""``imulog record`` as a user runs it: a subprocess reading an emulator on a real pty, stdin on a
pty for keyboard annotations; stopped by SIGINT/SIGTERM, killed by SIGKILL, or hitting a full disk.
"""

from __future__ import annotations

import io
import os
import random
import resource
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import conformance
from recorder_support import (
    ThreadedRecording,
    emulator_for,
    imulog_command,
    recording_started,
    spawn_recorder,
    synthetic_session,
    wait_until,
)

from imulog.cli.main import cli
from imulog.recorder.recording import RecordConfig, Recorder
from imulog.recorder.simulation.emulator import byte_stream, imu_frames
from imulog.recorder.status import Console
from imulog.schemas import topics
from imulog.schemas.errors import DeviceError, SessionFileError
from imulog.schemas.reader import read_session


class StderrLines:
    """Collects a subprocess's stderr lines in a thread (so a test can wait for one)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._thread.start()

    def _read(self, proc: subprocess.Popen) -> None:
        for raw in proc.stderr:
            self.lines.append(raw.decode("utf-8", "replace").rstrip("\n"))

    def has(self, text: str) -> bool:
        return any(text in line for line in self.lines)

    def join(self) -> str:
        self._thread.join(5)
        return "\n".join(self.lines)


@pytest.fixture
def imu_stream():
    """An imucsv emulator at 10x with a long session (it outlasts every test here)."""
    session = synthetic_session(n=60 * 120, seed=5)  # 120 s of session: 12 s at 10x
    emu = emulator_for("imucsv", session, rate=10.0)
    yield session, emu
    emu.stop()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_keyboard_annotations_and_clean_stop(tmp_path, imu_stream, sig):
    """Annotations typed on a terminal land on their topics, stamped when typed; SIGINT and
    SIGTERM finish the file (summary, indexes, footer)."""
    _, emu = imu_stream
    out = tmp_path / "typed.mcap"
    master, slave = os.openpty()
    proc = spawn_recorder(
        ["-o", str(out), "--device", emu.address, "--protocol", "imucsv"], stdin=slave
    )
    os.close(slave)
    err = StderrLines(proc)
    try:
        wait_until(lambda: err.has("keys:"), 10, "the recorder to start")
        wait_until(recording_started(out), 5, "the first chunk")
        typed = []
        for text, expect in [
            ("57\r", "speedometer 57 km/h"),
            ("o 12345.6\r", "odometer 12345.6"),
            ("m  pothole at the bridge\r", "note pothole at the bridge"),
            ("s", "phase static"),
            ("a", "phase accelerate"),
            ("c", "phase cruise"),
            ("b", "phase brake"),
            ("xyz\r", "unknown"),
        ]:
            before = time.time_ns()
            os.write(master, text.encode())
            wait_until(lambda e=expect: err.has(e), 5, f"the recorder to take {text!r}")
            typed.append((before, time.time_ns()))
        proc.send_signal(sig)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    log = err.join()
    assert "Traceback" not in log
    assert "recorded " in log.splitlines()[-1]
    got = read_session(out)
    assert got.loss is None  # complete: summary and footer written
    speed = got.speed[topics.SPEEDOMETER]
    assert len(speed) == 1
    assert speed.speed[0] == pytest.approx(57 / 3.6)
    assert speed.resolution[0] == pytest.approx(1 / 3.6)
    assert typed[0][0] <= speed.stamp_ns[0] <= typed[0][1]
    odo = got.distance[topics.ODOMETER]
    assert odo.distance[0] == pytest.approx(12_345_600.0) and odo.resolution[0] == 100.0
    assert typed[1][0] <= odo.stamp_ns[0] <= typed[1][1]
    ev = got.events
    rows = list(zip(ev.kind, ev.label, ev.text, strict=True))
    assert rows == [
        ("note", "", "pothole at the bridge"),
        ("phase", "static", ""),
        ("phase", "accelerate", ""),
        ("phase", "cruise", ""),
        ("phase", "brake", ""),
    ]
    for k, (before, after) in enumerate(typed[2:7]):
        assert before <= ev.stamp_ns[k] <= after
    assert len(got.imu) > 100


def _frames_on_disk(path: Path) -> int:
    """IMU frames of the complete chunks a recording in progress has on disk (0 before any)."""
    try:
        return len(read_session(path).imu)
    except SessionFileError:
        return 0


def test_sigkill_loses_only_the_chunk_in_progress_and_recover_conforms(tmp_path, imu_stream):
    """SIGKILL at a random moment (when the file holds a random number of frames, 1 to 2 s of
    the stream): every frame that was on disk is still there, exactly the first frames sent, in
    order. What is lost is the chunk in progress, which spans less than 1 s of log time
    (``test_chunks_span_at_most_chunk_seconds``): the file's whole loss is that second."""
    session, emu = imu_stream
    out = tmp_path / "killed.mcap"
    proc = spawn_recorder(
        ["-o", str(out), "--device", emu.address, "--protocol", "imucsv", "--quiet"]
    )
    at_least = random.randint(600, 1200)  # frames on disk when it is killed (10x: 1 to 2 s)
    try:
        wait_until(lambda: _frames_on_disk(out) >= at_least, 30, f"{at_least} frames on disk")
        proc.send_signal(signal.SIGKILL)
        proc.wait(5)
    finally:
        if proc.poll() is None:
            proc.kill()
    got = read_session(out)
    assert got.loss is not None  # no footer: it was killed
    assert len(got.imu) >= at_least
    # consecutive frames of the stream, from where this recorder came in, none left out
    sf = session.imu.specific_force
    first = int(np.argmin(np.abs(sf - got.imu.specific_force[0]).max(axis=1)))
    np.testing.assert_allclose(got.imu.specific_force, sf[first : first + len(got.imu)], rtol=1e-6)
    rec = subprocess.run(
        imulog_command("recover", str(out)), capture_output=True, text=True, timeout=60
    )
    assert rec.returncode == 0, rec.stderr
    copy = tmp_path / "killed.recovered.mcap"
    assert str(copy) in rec.stdout and "lost" in rec.stdout
    again = read_session(copy)
    assert again.loss is None and len(again.imu) == len(got.imu)
    check = conformance([copy])
    assert check.returncode == 0, check.stdout + check.stderr


def _limit_file_size(limit: int):
    def preexec() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # write() then fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return preexec


def test_full_disk_stops_with_a_clear_message_and_a_readable_file(tmp_path, imu_stream):
    _, emu = imu_stream
    out = tmp_path / "full.mcap"
    proc = spawn_recorder(
        ["-o", str(out), "--device", emu.address, "--protocol", "imucsv"],
        preexec_fn=_limit_file_size(150_000),
    )
    try:
        _, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    stderr = stderr.decode()
    assert proc.returncode == 2, stderr
    assert "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("imulog: error: ") and str(out) in last
    assert "too large" in last.lower() and "recover" in last
    got = read_session(out)
    assert len(got.imu) > 100
    assert out.stat().st_size <= 150_000


def test_bad_port_is_one_line(tmp_path):
    proc = subprocess.run(
        imulog_command(
            "record",
            "-o",
            str(tmp_path / "x.mcap"),
            "--device",
            str(tmp_path / "no-such-tty"),
            "--protocol",
            "imucsv",
        ),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2
    assert (
        proc.stderr
        == f"imulog: error: --device {tmp_path / 'no-such-tty'}: cannot open: no such device\n"
    )
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize("option", ["obd", "gps"])
def test_bad_reference_port_names_its_option(tmp_path, imu_stream, option):
    _, emu = imu_stream
    bad = str(tmp_path / "ttyNOPE")
    config = RecordConfig(
        output=tmp_path / "x.mcap", device=emu.address, protocol="imucsv", **{option: bad}
    )
    with pytest.raises(DeviceError) as err:
        Recorder(config).run()
    assert str(err.value) == f"--{option} {bad}: cannot open: no such device"
    assert not (tmp_path / "x.mcap").exists()


def _raw_bytes_in(path: Path) -> bytes:
    """The ``/imu/raw_bytes`` payloads of a session file, joined (read without imulog's reader,
    which needs IMU frames)."""
    from mcap.reader import make_reader

    from imulog.schemas.cdr import decode_raw_bytes

    with open(path, "rb") as f:
        msgs = make_reader(f).iter_messages(topics=[topics.RAW_BYTES])
        return b"".join(decode_raw_bytes(m.data)[2] for _, _, m in msgs)


def test_wrong_protocol_warns_once_then_fails_keeping_the_bytes(tmp_path, imu_stream):
    session, emu = imu_stream
    out = tmp_path / "wrong.mcap"
    console = io.StringIO()
    config = RecordConfig(
        output=out, device=emu.address, protocol="witmotion", no_frames_warning_s=0.3
    )
    rec = ThreadedRecording(config)
    rec.recorder.console = Console(stream=console)
    with rec:
        wait_until(lambda: "wrong --protocol" in console.getvalue(), 10, "the warning")
        wait_until(lambda: rec.recorder.sink.imu_bytes > 20_000, 10, "more bytes")
        rec.stop()
    warnings = [line for line in console.getvalue().splitlines() if "wrong --protocol" in line]
    assert len(warnings) == 1
    assert warnings[0].startswith("! no witmotion frames in ") and emu.address in warnings[0]
    assert isinstance(rec.error, DeviceError)
    assert str(rec.error).startswith(f"--device {emu.address}: no witmotion frames in ")
    assert "wrong --protocol or --baud?" in str(rec.error) and str(out) in str(rec.error)
    raw = _raw_bytes_in(out)  # the file is complete and keeps what came in
    assert len(raw) >= 20_000 and raw in byte_stream(imu_frames(session, "imucsv"))


def test_wrong_protocol_exits_2_with_one_line(tmp_path, imu_stream):
    _, emu = imu_stream
    out = tmp_path / "wrong.mcap"
    proc = subprocess.run(
        imulog_command(
            "record",
            "-o",
            str(out),
            "--device",
            emu.address,
            "--protocol",
            "witmotion",
            "--duration",
            "1",
            "--quiet",
        ),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"imulog: error: --device {emu.address}: no witmotion frames")
    assert proc.stderr.count("\n") == 1 and "--baud?" in proc.stderr
    assert _raw_bytes_in(out)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--baud", "0"], "'--baud': 0 is not in the range x>=1"),
        (["--gps-baud", "-9600"], "'--gps-baud': -9600 is not in the range x>=1"),
        (["-o", "drive.dat"], "drive.dat: a session file must end in .mcap"),
    ],
)
def test_bad_record_options_are_one_line(tmp_path, args, message):
    base = {"-o": str(tmp_path / "x.mcap"), "--device": "/dev/null", "--protocol": "imucsv"}
    for key, value in zip(args[::2], args[1::2], strict=True):
        base[key] = value
    result = CliRunner().invoke(cli, ["record", *[x for kv in base.items() for x in kv]])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and message in result.output, result.output
