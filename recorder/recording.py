"""The recording loop: reader threads -> one bounded queue -> one writer thread -> one MCAP file.

Threads (each does one thing):

- a :class:`~imulog.recorder.ports.PortReader` per serial/TCP source (the IMU, ``--gps``): reads
  chunks, stamps them with the host clock, queues them; reopens a vanished port with backoff;
- an :class:`~imulog.recorder.obd.ObdPoller` for ``--obd``: the ELM327 is request/response, so its
  runner writes the command the sans-I/O client asks for and queues the replies' readings;
- a :class:`~imulog.recorder.annotations.KeyboardReader` for what the operator types;
- the writer (:meth:`Recorder._consume`): hands each queued item to the
  :class:`~imulog.recorder.sink.SessionSink`, which parses, stamps and writes every topic (see
  :mod:`imulog.recorder.sink`), and has it close a chunk every ``flush_interval_s`` (``fsync``
  on), so a crash or power cut loses at most about that much;
- the caller's thread (:meth:`Recorder.run`): waits, redraws the status line, and turns SIGINT,
  SIGTERM and SIGHUP into a clean stop (summary and footer written).

A full disk (or any write error) stops the recording with a :class:`SessionFileError`; what was
written up to the last complete chunk stays readable (``imulog recover`` makes an indexed copy).
"""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from imulog.recorder import annotations as ann
from imulog.recorder.drivers import protocol
from imulog.recorder.ports import HostClock, PortReader
from imulog.recorder.sink import SessionSink
from imulog.recorder.status import Console, Snapshot, format_status, format_summary
from imulog.schemas import topics
from imulog.schemas.errors import DeviceError, ImulogError, SessionFileError
from imulog.schemas.session import SessionMetadata

_STOP = object()


@dataclass
class CalibrationOptions:
    """``--calibration``: ``repetitions`` rounds of six positions held ``hold_s`` each."""

    repetitions: int = 5
    hold_s: float = 60.0
    still_std: float = 0.1  # m/s^2 per axis over window_s
    window_s: float = 1.0


@dataclass
class RecordConfig:
    """Everything ``imulog record`` needs. Times in s; ``rate_hz`` is the device's nominal rate if
    known (it only goes into the metadata and spreads samples that have no device clock)."""

    output: Path
    device: str
    protocol: str
    baudrate: int | None = None
    parser_options: dict[str, Any] = field(default_factory=dict)
    obd: str | None = None
    obd_baudrate: int = 38400
    obd_options: dict[str, Any] = field(default_factory=dict)  # Elm327Client keyword arguments
    gps: str | None = None
    gps_baudrate: int = 9600
    calibration: CalibrationOptions | None = None
    metadata: SessionMetadata = field(default_factory=SessionMetadata)
    rate_hz: float | None = None
    device_clock: bool = False  # stamps = device time + a fixed offset (see stamping.Stamper)
    duration_s: float | None = None
    keyboard_fd: int | None = None
    flush_interval_s: float = 0.5
    raw_batch_s: float = 0.1  # 0: one /imu/raw_bytes block per read (reparse then is exact)
    fsync: bool = True
    queue_size: int = 20000
    status_interval_s: float = 0.5
    #: Warn once when the IMU port has sent bytes for this long (s) without one frame parsing:
    #: the wrong ``--protocol`` or ``--baud``.
    no_frames_warning_s: float = 3.0
    #: Called after each batch of IMU frames is written: ``(stamp_ns (n,), specific_force (n, 3),
    #: angular_rate (n, 3))``; for a live view. It must return quickly (it runs on the writer thread).
    frame_observer: Callable[[np.ndarray, np.ndarray, np.ndarray], None] | None = None
    #: Called after each speed reading is written: ``(topic, stamp_ns, speed m/s)``.
    speed_observer: Callable[[str, int, float], None] | None = None


@dataclass
class RecordResult:
    """What :meth:`Recorder.run` recorded."""

    path: Path
    snapshot: Snapshot
    stop_reason: str
    gaps: list[tuple[str, int, int]]  # (port, lost_ns, restored_ns or end)

    def summary(self) -> str:
        return format_summary(str(self.path), self.snapshot)


class _Queue:
    """The bounded queue between the readers and the writer; a full queue drops and counts."""

    def __init__(self, size: int) -> None:
        self.q: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=size)
        self.dropped = 0

    def put(self, source: str, item: Any) -> None:
        try:
            self.q.put_nowait((source, item))
        except queue.Full:
            self.dropped += 1

    def sink(self, source: str) -> Callable[[Any], None]:
        return lambda item: self.put(source, item)


class Recorder:
    """One recording session (see the module docstring). Use :meth:`run` once."""

    def __init__(self, config: RecordConfig, console: Console | None = None) -> None:
        self.config = config
        self.console = console or Console(quiet=True)
        self.clock = HostClock()
        self.stop_event = threading.Event()
        self.stop_reason = ""
        self.failure: ImulogError | None = None
        self.queue = _Queue(config.queue_size)
        self.sink = SessionSink(
            config, clock=self.clock.now, say=self._say, request_stop=self.request_stop
        )
        self.readers: list[threading.Thread] = []
        self.keyboard: ann.KeyboardReader | None = None
        self.start_ns = 0
        self._start_mono = 0.0

    # -- public -----------------------------------------------------------------------------------
    def request_stop(self, reason: str) -> None:
        if not self.stop_event.is_set():
            self.stop_reason = reason
            self.stop_event.set()

    def snapshot(self) -> Snapshot:
        sink = self.sink
        st = sink.parser_stats()
        try:
            size = os.path.getsize(self.config.output)
        except OSError:
            size = 0
        speed, source = sink.last_speed if sink.last_speed else (None, "")
        typing = self.keyboard.editor.buffer if self.keyboard else ""
        return Snapshot(
            elapsed_s=(time.monotonic() - self._start_mono) if self._start_mono else 0.0,
            rate_hz=sink.stamper.rate_hz(),
            frames=sink.frames,
            dropped=st["dropped_samples"] + sink.stamper.dropped + self.queue.dropped,
            rejected=st["rejected_frames"] + st["checksum_errors"],
            skipped_bytes=st["skipped_bytes"],
            file_bytes=size,
            last_speed_mps=speed,
            last_speed_source=source,
            disconnected=tuple(sink.lost),
            gaps=len(sink.gaps),
            imu_gaps=sink.imu_gaps,
            guide=sink.guide.status() if sink.guide else "",
            typing=typing,
        )

    def run(self) -> RecordResult:
        """Record until stopped (signal, ``duration_s``, calibration done, or a write error).

        Raises:
            DeviceError: a port cannot be opened at the start, or the IMU sent bytes but not
                one frame parsed (the file is complete, the bytes are in ``/imu/raw_bytes``).
            SessionFileError: the output cannot be created, or writing failed (disk full); the
                file is then readable up to its last complete chunk.
        """
        cfg = self.config
        self._open_sources()
        try:
            self.sink.open()
        except ImulogError:
            self._stop_threads()
            raise
        self.start_ns = self.clock.now()
        self._start_mono = time.monotonic()
        consumer = threading.Thread(target=self._consume, name="writer", daemon=True)
        with self._signals(), self._keyboard():
            consumer.start()
            for reader in self.readers:
                reader.start()
            if self.keyboard is not None:
                self.keyboard.start()
            self._say_hello()
            self._wait()
            self._stop_threads()
            self.queue.q.put(("", _STOP))  # after everything the readers queued
            consumer.join()
        self._close()
        if self.failure is not None:
            raise self.failure
        if self.sink.imu_bytes and not self.sink.imu_samples:
            raise DeviceError(
                f"--device {cfg.device}",
                f"{self.sink.no_frames()} ({cfg.output} keeps them in {topics.RAW_BYTES})",
            )
        result = RecordResult(cfg.output, self.snapshot(), self.stop_reason, self.sink.gaps)
        self.console.finish(result.summary())
        return result

    # -- setup ------------------------------------------------------------------------------------
    def _open_sources(self) -> None:
        cfg = self.config
        baud = cfg.baudrate or protocol(cfg.protocol).default_baud
        imu = PortReader(
            cfg.device,
            self.queue.sink("imu"),
            self.stop_event,
            baudrate=baud,
            clock=self.clock,
            label="--device",
        )
        sources: list[threading.Thread] = [imu]
        if cfg.gps:
            sources.append(
                PortReader(
                    cfg.gps,
                    self.queue.sink("gps"),
                    self.stop_event,
                    baudrate=cfg.gps_baudrate,
                    clock=self.clock,
                    label="--gps",
                )
            )
        if cfg.obd:
            from imulog.recorder.obd import ObdPoller

            sources.append(
                ObdPoller(
                    cfg.obd,
                    self.queue.sink("obd"),
                    self.stop_event,
                    baudrate=cfg.obd_baudrate,
                    clock=self.clock,
                    client_options=cfg.obd_options,
                    label="--obd",
                )
            )
        try:
            for source in sources:
                source.open_first()  # type: ignore[attr-defined]
                self.readers.append(source)
        except DeviceError:
            self._stop_threads()
            raise

    @contextlib.contextmanager
    def _keyboard(self) -> Iterator[None]:
        fd = self.config.keyboard_fd
        if fd is None:
            yield
            return
        with ann.cbreak(fd):
            self.keyboard = ann.KeyboardReader(
                fd,
                self.queue.sink("key"),
                lambda msg: self._say(f"! {msg}"),
                self.stop_event,
                self.clock.now,
            )
            yield

    @contextlib.contextmanager
    def _signals(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        names = {
            signal.SIGINT: "interrupted (SIGINT)",
            signal.SIGTERM: "terminated (SIGTERM)",
            signal.SIGHUP: "hang-up (SIGHUP)",
        }
        saved = {}
        for sig, reason in names.items():
            saved[sig] = signal.signal(sig, lambda _s, _f, r=reason: self.request_stop(r))
        try:
            yield
        finally:
            for sig, handler in saved.items():
                signal.signal(sig, handler)

    def _say(self, text: str) -> None:
        """One line on the console (the console may be replaced until :meth:`run`)."""
        self.console.message(text)

    def _say_hello(self) -> None:
        cfg = self.config
        self.console.message(
            f"recording {cfg.device} ({cfg.protocol}) to {cfg.output}; "
            "Ctrl-C stops and finishes the file"
        )
        if self.keyboard is not None:
            self.console.message(ann.HELP)

    def _wait(self) -> None:
        cfg = self.config
        while not self.stop_event.wait(cfg.status_interval_s):
            self.console.status(format_status(self.snapshot()))
            if cfg.duration_s is not None and time.monotonic() - self._start_mono >= cfg.duration_s:
                self.request_stop("duration reached")

    def _stop_threads(self) -> None:
        self.stop_event.set()
        for reader in self.readers:
            if reader.is_alive():
                reader.join(timeout=3.0)
        if self.keyboard is not None and self.keyboard.is_alive():
            self.keyboard.join(timeout=1.0)

    # -- the writer thread -----------------------------------------------------------------------
    def _consume(self) -> None:
        interval = self.config.flush_interval_s
        next_flush = time.monotonic() + interval
        q = self.queue.q
        try:
            while True:
                try:
                    source, item = q.get(timeout=max(next_flush - time.monotonic(), 0.0))
                except queue.Empty:
                    source, item = "", None
                if item is _STOP:
                    break
                if item is not None:
                    self.sink.handle(source, item)
                if time.monotonic() >= next_flush:
                    self.sink.flush()
                    next_flush = time.monotonic() + interval
            self.sink.finish(self.queue.dropped)
        except SessionFileError as err:
            self.failure = SessionFileError(
                err.path,
                f"{err.reason}; recording stopped, the file is readable up to its last "
                f"complete chunk (imulog recover {err.path} makes an indexed copy)",
            )
            self.request_stop("write error")
            while True:  # let the readers finish queueing; nothing more can be written
                try:
                    if q.get(timeout=0.5)[1] is _STOP:
                        break
                except queue.Empty:
                    if not any(r.is_alive() for r in self.readers):
                        break

    def _close(self) -> None:
        try:
            self.sink.close()
        except SessionFileError as err:
            if self.failure is None:
                self.failure = err


def record(config: RecordConfig, console: Console | None = None) -> RecordResult:
    """Record one session (see :class:`Recorder`)."""
    return Recorder(config, console).run()


__all__ = [
    "CalibrationOptions",
    "RecordConfig",
    "RecordResult",
    "Recorder",
    "record",
]
