"""Shared pieces of the recorder tests: a synthetic session with known values, emulators on real
pseudo-terminals (or TCP), the recorder in a thread or as an ``imulog record`` subprocess, and a
deadline-bounded wait."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from imulog.recorder.recording import RecordConfig, Recorder
from imulog.recorder.simulation.emulator import Emulator, Faults, build_emulator
from imulog.schemas.session import ImuFrames, MagFrames, Session, SessionMetadata

START_NS = 1_700_000_000_000_000_000

#: Half the quantisation step of each protocol on the wire, per quantity (absolute, SI), or a
#: relative tolerance for the float formats: what "equal to what the emulator sent" allows.
QUANTUM = {
    "witmotion": {
        "sf": 16 * 9.80665 / 32768 / 2 + 1e-12,
        "ar": np.radians(2000) / 32768 / 2 + 1e-12,
        "mag": 1e-7 / 2 + 1e-15,
    },
    "vectornav": {"sf": 0.0005 + 1e-12, "ar": 5e-7 + 1e-12, "mag": 5e-9 + 1e-16},
    "imucsv": {"rtol": 1e-6},
    "motionnode": {"rtol": 2e-7},
}


def synthetic_session(n: int = 240, rate_hz: float = 60.0, seed: int = 1) -> Session:
    """``n`` frames of arbitrary values within a MEMS IMU's ranges (+-20 m/s^2, +-3 rad/s,
    +-60 uT) at ``rate_hz``."""
    rng = np.random.default_rng(seed)
    t = START_NS + np.round(np.arange(n) * 1e9 / rate_hz).astype(np.int64)
    sf = rng.uniform(-20, 20, (n, 3))
    ar = rng.uniform(-3, 3, (n, 3))
    mag = rng.uniform(-6e-5, 6e-5, (n, 3))
    return Session(SessionMetadata(rate_hz=rate_hz), ImuFrames(t, sf, ar), MagFrames(t, mag))


def assert_values_equal(protocol: str, got: np.ndarray, sent: np.ndarray, what: str) -> None:
    """``got`` equals ``sent`` within the protocol's quantisation of ``what`` (sf, ar, mag)."""
    q = QUANTUM[protocol]
    assert got.shape == sent.shape, (got.shape, sent.shape)
    if "rtol" in q:
        np.testing.assert_allclose(got, sent, rtol=q["rtol"], atol=1e-12)
    else:
        np.testing.assert_array_less(np.abs(got - sent), q[what])


def emulator_for(
    protocol: str, session: Session, *, rate: float = 10.0, faults: Faults | None = None, **kwargs
) -> Emulator:
    """A started emulator streaming ``session`` in ``protocol`` (a pty, or TCP as the protocol
    table says; see :func:`build_emulator` for ``kwargs``)."""
    emu = build_emulator(protocol, session, rate=rate, faults=faults, **kwargs)
    emu.start_serving()
    return emu


def wait_until(
    predicate: Callable[[], bool], timeout: float, what: str, step: float = 0.02
) -> None:
    """Poll ``predicate`` until true; fail naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(step)


def wait_stable(value: Callable[[], object], timeout: float, what: str, quiet: float = 0.3) -> None:
    """Wait until ``value()`` has not changed for ``quiet`` s (e.g. a counter that stopped)."""
    deadline = time.monotonic() + timeout
    last, since = value(), time.monotonic()
    while time.monotonic() - since < quiet:
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)
        now = value()
        if now != last:
            last, since = now, time.monotonic()


class ThreadedRecording:
    """A :class:`Recorder` running in a thread (signals are the subprocess tests' business)."""

    def __init__(self, config: RecordConfig) -> None:
        self.recorder = Recorder(config)
        self.result = None
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        try:
            self.result = self.recorder.run()
        except BaseException as err:  # noqa: BLE001 - handed to the test
            self.error = err

    def __enter__(self) -> ThreadedRecording:
        self.thread.start()
        return self

    def stop(self) -> None:
        self.recorder.request_stop("test")
        self.thread.join(10)
        assert not self.thread.is_alive(), "recorder did not stop"

    def __exit__(self, *exc: object) -> None:
        if self.thread.is_alive():
            self.stop()


def imulog_command(command: str, *args: str) -> list[str]:
    """``imulog COMMAND ARGS`` as a process: the command's own click object, without the import of
    every other command (``imulog`` itself imports the viewers and the pipeline: seconds)."""
    module = "import_" if command == "import" else command
    code = f"from imulog.cli.{module} import {command} as c; c(prog_name='imulog {command}')"
    return [sys.executable, "-c", code, *args]


def spawn_recorder(
    args: list[str], *, stdin=subprocess.DEVNULL, preexec_fn=None, env: dict[str, str] | None = None
) -> subprocess.Popen:
    """``imulog record ARGS`` as a subprocess, stderr captured."""
    return subprocess.Popen(
        imulog_command("record", *args),
        stdin=stdin,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        preexec_fn=preexec_fn,
        env={**os.environ, **(env or {})},
    )


def recording_started(path: Path) -> Callable[[], bool]:
    """True once ``path`` exists and has its first chunk (IMU data) on disk."""

    def check() -> bool:
        try:
            return path.stat().st_size > 2000
        except FileNotFoundError:
            return False

    return check
