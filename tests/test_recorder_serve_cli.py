"""The user's path end to end: ``imulog simulate --serve`` emulators on real ptys (IMU, ELM327,
NMEA) and ``imulog record`` reading them, as separate processes."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from recorder_support import wait_until

from imulog.recorder.simulation import simulate
from imulog.schemas import read_session, topics

SIM = ["drive", "--static-time", "5", "--distance", "200", "--seed", "3"]


def start_emulator(protocol: str, link: Path) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "imulog.cli",
        "simulate",
        *SIM,
        "--serve",
        protocol,
        "--speedup",
        "5x",
        "--link",
        str(link),
    ]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(paths: list[Path], deadline_s: float = 60.0) -> None:
    end = time.monotonic() + deadline_s
    while not all(p.exists() for p in paths):
        assert time.monotonic() < end, f"emulators did not open {paths}"
        time.sleep(0.05)


def test_record_from_served_imu_obd_and_gps(tmp_path):
    links = {p: tmp_path / p for p in ("imucsv", "elm327", "nmea")}
    emulators = [start_emulator(p, link) for p, link in links.items()]
    try:
        wait_for(list(links.values()))
        out = tmp_path / "rec.mcap"
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "imulog.cli",
                "record",
                "-o",
                str(out),
                "--device",
                str(links["imucsv"]),
                "--protocol",
                "imucsv",
                "--obd",
                str(links["elm327"]),
                "--gps",
                str(links["nmea"]),
                "--clock",
                "device",
                "--duration",
                "4",
                "--quiet",
                "--no-keyboard",
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert result.returncode == 0, result.stderr
    finally:
        for e in emulators:
            e.terminate()
            e.wait(10)
    recorded = read_session(out)
    assert recorded.loss is None
    truth = simulate("drive", static_s=5.0, distance_m=200.0, seed=3)[0].session
    # Every recorded IMU frame is a frame the emulator sent ($IMU prints 7 significant digits).
    sent = {tuple(np.round(row, 4)) for row in truth.imu.specific_force}
    got = np.round(recorded.imu.specific_force, 4)
    assert len(got) >= 60  # frames came (how many in the 4 s depends on the machine's load)
    matched = sum(tuple(row) in sent for row in got)
    assert matched >= 0.99 * len(got)
    obd = recorded.speed[topics.OBD_SPEED]
    assert len(obd) > 5
    np.testing.assert_allclose(obd.speed * 3.6, np.round(obd.speed * 3.6), atol=1e-9)  # whole km/h
    assert obd.speed.max() <= 40 / 3.6 + 1e-9  # the drive's target speed, 40 km/h
    gps = recorded.speed[topics.GPS_SPEED]
    assert len(gps) >= 3 and np.all(gps.speed >= 0) and gps.speed.max() < 40 / 3.6 * 1.01
    odo = recorded.distance[topics.ODOMETER]
    assert len(odo) >= 1 and np.all(odo.resolution == 100.0)


# --- the emulator process itself: it ends cleanly, with or without a reader that hangs up --------

SHORT = ["drive", "--static-time", "1", "--distance", "100", "--seed", "3"]


def _serve_max(link: Path) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "imulog.cli",
        "simulate",
        *SHORT,
        "--serve",
        "imucsv",
        "--speedup",
        "max",
        "--link",
        str(link),
    ]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _read(link: Path, limit: int | None = None) -> bytes:
    """Read ``link`` as ``imulog record`` does (pyserial) until ``limit`` bytes or the emulator
    closes the pty."""
    import serial

    port = serial.serial_for_url(str(link), timeout=0.5)
    got = bytearray()
    try:
        while limit is None or len(got) < limit:
            try:
                got += port.read(4096)
            except serial.SerialException:
                break  # the emulator closed the pty: the end of the stream
    finally:
        port.close()
    return bytes(got)


def _expected_stream() -> bytes:
    from imulog.recorder.simulation.emulator import byte_stream, imu_frames

    session = simulate("drive", static_s=1.0, distance_m=100.0, seed=3)[0].session
    return byte_stream(imu_frames(session, "imucsv"))


def _finished(proc: subprocess.Popen) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    return proc.returncode, err


def test_serve_at_max_speed_ends_cleanly(tmp_path):
    """The command, read to its end: every byte of the stream, then exit code 0."""
    whole = tmp_path / "whole"
    proc = _serve_max(whole)
    wait_for([whole])
    got = _read(whole)
    code, err = _finished(proc)
    assert code == 0 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1].startswith("imulog: serving imucsv")
    assert got == _expected_stream()


def test_serve_ends_cleanly_after_a_reader_hung_up(tmp_path):
    """The command's serving loop (:func:`imulog.recorder.simulation.emulator.serve`), in a thread so the
    test can wait for the emulator to notice the hang-up instead of sleeping: its first reader
    hangs up in the middle of the stream, a second reads the rest, and the loop returns."""
    from imulog.recorder.simulation.emulator import build_emulator, serve

    session = simulate("drive", static_s=1.0, distance_m=100.0, seed=3)[0].session
    link = tmp_path / "hung"
    emu = build_emulator("imucsv", session, rate=float("inf"), link=link)
    failed: list[BaseException] = []

    def run() -> None:
        try:
            serve(emu, lambda address: None)
        except BaseException as err:  # noqa: BLE001 - handed to the test
            failed.append(err)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        wait_for([link])
        first = _read(link, limit=20_000)  # then hang up in the middle of the stream
        wait_until(lambda: not emu.connected.is_set(), 10, "the emulator to notice the hang-up")
        second = _read(link)  # a new reader gets the rest, and the emulator ends
        thread.join(30)
    finally:
        emu.stop()
    assert not thread.is_alive() and not failed and emu.error is None, failed
    stream = _expected_stream()
    assert stream.startswith(first[:20_000]) and len(second) > 100_000
    assert stream.endswith(second[-100_000:])
