"""The recording loop: reader threads -> one bounded queue -> one writer thread -> one MCAP file.

Threads (each does one thing):

- a :class:`~imulog.recorder.ports.PortReader` per serial/TCP source (the IMU, ``--gps``): reads
  chunks, stamps them with the host clock, queues them; reopens a vanished port with backoff;
- an :class:`~imulog.recorder.obd.ObdPoller` for ``--obd``: the ELM327 is request/response, so its
  runner writes the command the sans-I/O client asks for and queues the replies' readings;
- a :class:`~imulog.recorder.annotations.KeyboardReader` for what the operator types;
- the writer (:meth:`Recorder._consume`): parses the IMU bytes with the protocol's parser, stamps the
  samples (:class:`~imulog.recorder.stamping.Stamper`), writes every topic, batches the raw bytes
  (one ``/imu/raw_bytes`` message per port per ``raw_batch_s``) and closes a chunk every
  ``flush_interval_s`` (``fsync`` on), so a crash or power cut loses at most about that much;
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
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from imulog.recorder import annotations as ann
from imulog.recorder.calibration_guide import CalibrationGuide, GuideEvent, GuideMessage
from imulog.recorder.ports import Chunk, HostClock, PortItem, PortLost, PortReader, PortRestored
from imulog.recorder.references import Reading
from imulog.recorder.stamping import Stamper
from imulog.recorder.status import Console, Snapshot, format_status, format_summary
from imulog.schemas import topics
from imulog.schemas.errors import DeviceError, ImulogError, InputError, SessionFileError
from imulog.schemas.session import SessionMetadata
from imulog.schemas.summary import gap_counts
from imulog.schemas.version import imulog_version
from imulog.schemas.writer import SessionWriter

#: Default baud rate per protocol (the devices' factory settings; ignored by TCP and ptys).
DEFAULT_BAUD = {
    "witmotion": 9600,
    "vectornav": 115200,
    "imucsv": 115200,
    "csv": 115200,
    "motionnode": 0,
}
PROTOCOLS = tuple(DEFAULT_BAUD)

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


def make_parser(protocol: str, options: dict[str, Any]):
    """The driver's parser for ``protocol`` (``imulog.recorder.drivers.PARSERS``).

    Raises:
        InputError: unknown protocol or bad parser options.
    """
    from imulog.recorder.drivers import PARSERS

    factory = PARSERS.get(protocol)
    if factory is None:
        raise InputError(
            "--protocol", f"unknown protocol {protocol!r} (one of {', '.join(PARSERS)})"
        )
    try:
        return factory(**options)
    except (TypeError, ValueError) as err:
        raise InputError("--protocol", f"bad options for {protocol}: {err}") from err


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
        self.parser = make_parser(config.protocol, config.parser_options)
        self._retired_stats: list[Any] = []  # parsers of earlier connections
        self.stamper = Stamper(config.rate_hz, device_clock=config.device_clock)
        self.guide = (
            None
            if config.calibration is None
            else CalibrationGuide(
                repetitions=config.calibration.repetitions,
                hold_s=config.calibration.hold_s,
                still_std=config.calibration.still_std,
                window_s=config.calibration.window_s,
            )
        )
        self.gps_parser = None
        if config.gps:
            from imulog.recorder.references import NmeaSpeedParser

            self.gps_parser = NmeaSpeedParser()
        self.writer: SessionWriter | None = None
        self.readers: list[threading.Thread] = []
        self.keyboard: ann.KeyboardReader | None = None
        self.frames = 0
        self.mag_frames = 0
        self.incomplete = 0
        self.lost: dict[str, int] = {}  # port -> lost_ns
        self.gaps: list[tuple[str, int, int]] = []
        self.last_speed: tuple[float, str] | None = None
        self.start_ns = 0
        self._start_mono = 0.0
        self._raw: dict[str, list] = {}  # port -> [first read ns, last read ns, bytes]
        self._imu_batch: list[tuple[Any, int]] = []  # parsed and stamped, not yet written
        self.imu_bytes = 0  # read from the IMU port
        self.imu_samples = 0  # parsed from them (with or without specific force)
        self._first_imu_byte_ns: int | None = None
        self._warned_no_frames = False
        #: The IMU stamps written (ns), for the gap count at the end: 8 bytes a frame (a 10 h
        #: drive at 200 Hz: 58 MB), counted by the same function as ``imulog info``.
        self._written_stamps: list[np.ndarray] = []
        self.imu_gaps: tuple[int, int] | None = None
        #: The clock the IMU stamps are on, once the first samples came: "device" or "host".
        self.clock_used: str | None = None

    # -- public -----------------------------------------------------------------------------------
    def request_stop(self, reason: str) -> None:
        if not self.stop_event.is_set():
            self.stop_reason = reason
            self.stop_event.set()

    def parser_stats(self) -> dict[str, int]:
        """The IMU parser's counters summed over every connection."""
        total: dict[str, int] = {}
        for stats in [*self._retired_stats, self.parser.stats]:
            for key, value in vars(stats).items():
                total[key] = total.get(key, 0) + int(value)
        return total

    def snapshot(self) -> Snapshot:
        st = self.parser_stats()
        try:
            size = os.path.getsize(self.config.output)
        except OSError:
            size = 0
        speed, source = self.last_speed if self.last_speed else (None, "")
        typing = self.keyboard.editor.buffer if self.keyboard else ""
        return Snapshot(
            elapsed_s=(time.monotonic() - self._start_mono) if self._start_mono else 0.0,
            rate_hz=self.stamper.rate_hz(),
            frames=self.frames,
            dropped=st["dropped_samples"] + self.stamper.dropped + self.queue.dropped,
            rejected=st["rejected_frames"] + st["checksum_errors"],
            skipped_bytes=st["skipped_bytes"],
            file_bytes=size,
            last_speed_mps=speed,
            last_speed_source=source,
            disconnected=tuple(self.lost),
            gaps=len(self.gaps),
            imu_gaps=self.imu_gaps,
            guide=self.guide.status() if self.guide else "",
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
            self.writer = SessionWriter(
                cfg.output, self._metadata(), chunk_seconds=1.0, fsync=cfg.fsync
            )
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
        self.imu_gaps = gap_counts(
            np.concatenate(self._written_stamps) if self._written_stamps else np.empty(0, np.int64)
        )
        if self.imu_bytes and not self.imu_samples:
            raise DeviceError(
                f"--device {cfg.device}",
                f"{self._no_frames()} ({cfg.output} keeps them in {topics.RAW_BYTES})",
            )
        result = RecordResult(cfg.output, self.snapshot(), self.stop_reason, self.gaps)
        self.console.finish(result.summary())
        return result

    # -- setup ------------------------------------------------------------------------------------
    def _metadata(self) -> SessionMetadata:

        meta = self.config.metadata
        meta.kind = "calibration" if self.guide else meta.kind or "drive"
        meta.protocol = self.config.protocol
        meta.sensor = meta.sensor or self.config.protocol
        if meta.rate_hz is None:
            meta.rate_hz = self.config.rate_hz
        meta.started_at = (
            datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
        )
        meta.imulog_version = imulog_version()
        meta.extra.setdefault("device", self.config.device)
        return meta

    def _open_sources(self) -> None:
        cfg = self.config
        baud = cfg.baudrate or DEFAULT_BAUD.get(cfg.protocol) or 115200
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
                lambda msg: self.console.message(f"! {msg}"),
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
                    self._handle(source, item)
                if time.monotonic() >= next_flush:
                    self._flush()
                    next_flush = time.monotonic() + interval
            self._finish_gaps()
            self._flush()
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

    def _handle(self, source: str, item: Any) -> None:
        if isinstance(item, Chunk):
            if item.port in self.lost:
                self._data_again(item)
            self._raw_bytes(item)
            if source == "imu":
                self._imu(item)
            elif source == "gps" and self.gps_parser is not None:
                for reading in self.gps_parser.feed(item.data, item.host_ns):
                    self._reading(reading)
        elif isinstance(item, PortLost):
            self._lost(item)
        elif isinstance(item, PortRestored):
            self._restored(item)
        elif source == "key":
            self._annotation(item)
        elif source == "obd":
            self._obd(item)

    def _imu(self, chunk: Chunk) -> None:
        """Parse and stamp the bytes now; write the frames in batches of ``raw_batch_s`` (a
        frame at a time would cost a numpy round per 60 Hz frame)."""
        self.imu_bytes += len(chunk.data)
        if self._first_imu_byte_ns is None:
            self._first_imu_byte_ns = chunk.host_ns
        samples = self.parser.feed(chunk.data, chunk.host_ns)
        self.imu_samples += len(samples)
        if not samples:
            if (
                not self.imu_samples
                and not self._warned_no_frames
                and chunk.host_ns - self._first_imu_byte_ns >= self.config.no_frames_warning_s * 1e9
            ):
                self._warned_no_frames = True
                self.console.message(f"! {self._no_frames(from_port=True)}")
            return
        stamps = self.stamper.stamp_batch(samples)
        if self.clock_used is None:
            self._say_clock(samples[0])
        self._imu_batch.extend(zip(samples, stamps, strict=True))
        if chunk.host_ns - self._imu_batch[0][0].host_ns >= self.config.raw_batch_s * 1e9:
            self._write_imu_batch()

    def _say_clock(self, sample: Any) -> None:
        """Once, at the first samples: which clock the stamps are on. ``--clock device`` on a
        stream without device time (a WitMotion without 0x50 time frames, VectorNav ASCII) cannot
        keep the device's spacing: warn, and say the host clock is used."""
        has_time = sample.device_time_ns is not None
        self.clock_used = "device" if has_time else "host"
        if not self.config.device_clock:
            return
        if has_time:
            self.console.message(
                "  --clock device: stamps are the device's time plus a fixed offset; typed "
                "readings and events are put on the same clock"
            )
        else:
            self.console.message(
                f"! --clock device: {self.config.protocol} from {self.config.device} sends no "
                "device time; stamping with the host clock (as --clock anchored)"
            )

    def on_sample_clock(self, host_ns: int) -> int:
        """A host time (ns) on the clock of the IMU stamps: itself, unless the stamps keep the
        device's time (``--clock device`` on a device with a clock), whose offset from the host
        may grow (an emulator at 8x, a device clock that drifts); then the last sample's stamp
        plus the host time since it came. Typed readings and events, OBD readings and gap marks
        are stamped this way, so they line up with the samples."""
        st = self.stamper
        if self.clock_used != "device" or st.last_stamp_ns is None or st.last_host_ns is None:
            return host_ns
        return st.last_stamp_ns + (host_ns - st.last_host_ns)

    def _no_frames(self, from_port: bool = False) -> str:
        """``no witmotion frames in N bytes [from PORT]: wrong --protocol or --baud?``"""
        where = f" from {self.config.device}" if from_port else ""
        return (
            f"no {self.config.protocol} frames in {self.imu_bytes} bytes{where}: "
            "wrong --protocol or --baud?"
        )

    def _write_imu_batch(self) -> None:
        batch, self._imu_batch = self._imu_batch, []
        if not batch:
            return
        assert self.writer is not None
        imu = [(s, st) for s, st in batch if s.specific_force is not None]
        self.incomplete += len(batch) - len(imu)
        if imu:
            sf = np.array([s.specific_force for s, _ in imu], dtype=np.float64)
            gyro = np.array(
                [s.angular_rate if s.angular_rate is not None else (np.nan,) * 3 for s, _ in imu],
                dtype=np.float64,
            )
            stamp_ns = np.array([st for _, st in imu], dtype=np.int64)
            log_ns = np.array([s.host_ns for s, _ in imu], dtype=np.int64)
            self.writer.write_imu(stamp_ns, sf, gyro, log_ns=log_ns)
            self._written_stamps.append(stamp_ns)
            self.frames += len(imu)
            if self.config.frame_observer is not None:
                self.config.frame_observer(stamp_ns, sf, gyro)
            if self.guide is not None:
                self._guide(stamp_ns, sf)
        mag = [(s, st) for s, st in batch if s.magnetic_field is not None]
        if mag:
            self.writer.write_mag(
                np.array([st for _, st in mag], dtype=np.int64),
                np.array([s.magnetic_field for s, _ in mag], dtype=np.float64),
                log_ns=np.array([s.host_ns for s, _ in mag], dtype=np.int64),
            )
            self.mag_frames += len(mag)

    def _guide(self, stamp_ns: np.ndarray, sf: np.ndarray) -> None:
        assert self.guide is not None and self.writer is not None
        for out in self.guide.update(stamp_ns, sf):
            if isinstance(out, GuideEvent):
                self.writer.write_event(
                    out.stamp_ns, out.kind, out.label, out.text, log_ns=self.clock.now()
                )
            elif isinstance(out, GuideMessage):
                self.console.message(("! " if out.warning else "") + out.text)
        if self.guide.done:
            self.request_stop("calibration complete")

    def _reading(self, reading: Reading, log_ns: int | None = None) -> None:
        """Write ``reading`` on its topic, stamped on the IMU stamps' clock, logged at
        ``log_ns`` (default: its receive time)."""
        assert self.writer is not None
        stamp = self.on_sample_clock(reading.stamp_ns)
        log = reading.host_ns if log_ns is None else log_ns
        r = reading
        if not r.is_speed:
            self.writer.write_distance(r.topic, stamp, r.value, r.resolution, r.source, log_ns=log)
            return
        self.writer.write_speed(r.topic, stamp, r.value, r.resolution, r.source, log_ns=log)
        self.last_speed = (r.value, r.source)
        if self.config.speed_observer is not None:
            self.config.speed_observer(r.topic, stamp, r.value)

    def _obd(self, item: Any) -> None:
        from imulog.recorder.obd import ObdFailed

        if isinstance(item, ObdFailed):
            self.console.message(f"! {item.port}: {item.reason}; recording without OBD")
        elif isinstance(item, Reading):
            self._reading(item)

    def _annotation(self, item: ann.Annotation) -> None:
        assert self.writer is not None
        now = self.clock.now()
        if isinstance(item, Reading):  # typed on the host clock, logged when written
            self._reading(item, log_ns=now)
        elif isinstance(item, ann.EventMark):
            stamp = self.on_sample_clock(item.stamp_ns)
            self.writer.write_event(stamp, item.kind, item.label, item.text, log_ns=now)
        self.console.message(f"  {_hms(item.stamp_ns)} {item.describe()}")

    def _raw_bytes(self, chunk: Chunk) -> None:
        entry = self._raw.get(chunk.port)
        if entry is None:  # a block's stamp is its first read's host time
            entry = self._raw[chunk.port] = [chunk.host_ns, chunk.host_ns, bytearray()]
        first_ns, _, buf = entry
        entry[1] = chunk.host_ns  # its log time the last read's: the block's bytes came between
        buf += chunk.data
        # raw_batch_s=0: one block per read, so imulog reparse sees each read's own host time.
        if chunk.host_ns - first_ns >= self.config.raw_batch_s * 1e9 or len(buf) >= 65536:
            self._flush_raw(chunk.port)

    def _flush_raw(self, port: str | None = None) -> None:
        """Write the block of ``port`` (or of every port): ``header.stamp`` the host time of its
        first read, ``log_time`` that of its last (``imulog reparse`` spreads its bytes over the
        two)."""
        assert self.writer is not None
        for name in [port] if port else list(self._raw):
            entry = self._raw.pop(name, None)
            if entry and entry[2]:
                self.writer.write_raw_bytes(entry[0], name, bytes(entry[2]), log_ns=entry[1])

    def _flush(self) -> None:
        assert self.writer is not None
        self._write_imu_batch()
        self._flush_raw()
        self.writer.flush()

    def _lost(self, item: PortLost) -> None:
        self._flush_raw(item.port)
        self.lost[item.port] = item.host_ns
        self.console.message(f"! {item.port} lost ({item.reason}); reconnecting")

    def _restored(self, item: PortRestored) -> None:
        """The port is open again; the gap ends with its first data (a TCP peer may accept the
        connection long before it sends)."""
        if item.port == self.config.device:
            # A new connection starts a new stream (MotionNode resends its description; a
            # partial frame from before the gap is garbage): start a new parser.
            self._retired_stats.append(self.parser.stats)
            self.parser = make_parser(self.config.protocol, self.config.parser_options)
        self.console.message(f"  {item.port} open again")

    def _data_again(self, chunk: Chunk) -> None:
        assert self.writer is not None
        lost_ns = self.lost.pop(chunk.port)
        gap = (chunk.host_ns - lost_ns) / 1e9
        self.writer.write_event(
            self.on_sample_clock(lost_ns),
            "gap",
            "disconnect",
            f"port={chunk.port} gap={gap:.3f} s",
            log_ns=chunk.host_ns,
        )
        self.gaps.append((chunk.port, lost_ns, chunk.host_ns))
        self.console.message(f"  {chunk.port} back after {gap:.1f} s (gap marked in /events)")

    def _finish_gaps(self) -> None:
        assert self.writer is not None
        end = self.clock.now()
        for port, lost_ns in list(self.lost.items()):
            gap = (end - lost_ns) / 1e9
            self.writer.write_event(
                lost_ns,
                "gap",
                "disconnect",
                f"port={port} gap={gap:.3f} s (not back before the end)",
                log_ns=end,
            )
            self.gaps.append((port, lost_ns, end))
        self.lost.clear()
        if self.queue.dropped:
            self.writer.write_event(
                end,
                "gap",
                "overflow",
                f"{self.queue.dropped} reads dropped: the writer fell behind",
                log_ns=end,
            )

    def _close(self) -> None:
        if self.writer is None:
            return
        try:
            self.writer.close()
        except SessionFileError as err:
            if self.failure is None:
                self.failure = err
        except OSError as err:  # the writer's final file.close() flushing into a full disk
            if self.failure is None:
                self.failure = SessionFileError(
                    self.config.output, f"cannot finish: {err.strerror or err}"
                )


def _hms(stamp_ns: int) -> str:
    return datetime.fromtimestamp(stamp_ns / 1e9, UTC).strftime("%H:%M:%S")


def record(config: RecordConfig, console: Console | None = None) -> RecordResult:
    """Record one session (see :class:`Recorder`)."""
    return Recorder(config, console).run()


__all__ = [
    "CalibrationOptions",
    "PortItem",
    "RecordConfig",
    "RecordResult",
    "Recorder",
    "make_parser",
    "record",
]
