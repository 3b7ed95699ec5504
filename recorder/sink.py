"""The session sink: what the sources deliver, written to one session file, on the caller's thread.

:class:`SessionSink` starts no threads and never waits: it is handed the items the reader threads
queue (:meth:`SessionSink.handle`) and turns them into messages of one
:class:`~imulog.schemas.writer.SessionWriter`:

- IMU chunks: parsed with the protocol's parser, stamped (:class:`~imulog.recorder.stamping.Stamper`)
  and written in batches of ``raw_batch_s`` on ``/imu/data_raw`` and ``/imu/mag``;
- every port's bytes, untouched, in blocks of ``raw_batch_s`` on ``/imu/raw_bytes``;
- GPS chunks: parsed to speed readings; :class:`~imulog.recorder.references.Reading` objects (OBD,
  GPS, typed) on their own topic, stamped on the clock of the IMU stamps (:meth:`on_sample_clock`);
- typed events on ``/events``; a port lost and back as a ``gap`` event; the calibration guide's
  events (with ``--calibration``);
- the counters the status line shows.

The recording loop (:class:`~imulog.recorder.recording.Recorder`) owns the threads, the queue, the
signals and the console, and decides when to :meth:`~SessionSink.flush`. A test drives a sink
directly: :meth:`~SessionSink.open`, items, :meth:`~SessionSink.finish`, :meth:`~SessionSink.close`,
then read the file back.
"""

from __future__ import annotations

from collections.abc import Callable
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import numpy as np

from imulog.recorder import annotations as ann
from imulog.recorder.calibration_guide import CalibrationGuide, GuideEvent, GuideMessage
from imulog.recorder.drivers import make_parser
from imulog.recorder.drivers.frames import frames_from_samples
from imulog.recorder.obd import ObdFailed
from imulog.recorder.ports import Chunk, PortLost, PortRestored
from imulog.recorder.references import NmeaSpeedParser, Reading
from imulog.recorder.stamping import Stamper
from imulog.schemas.errors import SessionFileError
from imulog.schemas.events import DISCONNECT, GAP_KIND, OVERFLOW, disconnect_text, overflow_text
from imulog.schemas.session import SessionMetadata
from imulog.schemas.summary import gap_counts
from imulog.schemas.version import imulog_version
from imulog.schemas.writer import SessionWriter

if TYPE_CHECKING:
    from imulog.recorder.recording import RecordConfig


def _nothing(_text: str) -> None:
    """The default of a callback nobody listens to."""


class SessionSink:
    """Writes one recording session (see the module docstring); no threads.

    ``config`` says what is recorded (protocol, parser options, ``raw_batch_s``, the observers,
    ``--calibration``, ``--gps``, the output file); ``clock`` is the host clock (UTC ns) that log
    times of the recorder's own messages (typed annotations, guide events, the end of a gap) are
    taken from; ``say`` shows one console line; ``request_stop`` is called with a reason when the
    calibration guide is done.

    Raises:
        InputError: an unknown protocol or bad parser options.
    """

    def __init__(
        self,
        config: RecordConfig,
        *,
        clock: Callable[[], int],
        say: Callable[[str], None] = _nothing,
        request_stop: Callable[[str], None] = _nothing,
    ) -> None:
        self.config = config
        self.clock = clock
        self.say = say
        self.request_stop = request_stop
        self.parser = make_parser(config.protocol, config.parser_options)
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
        self.gps_parser = NmeaSpeedParser() if config.gps else None
        self.writer: SessionWriter | None = None
        self.frames = 0
        self.mag_frames = 0
        self.incomplete = 0
        self.lost: dict[str, int] = {}  # port -> lost_ns
        self.gaps: list[tuple[str, int, int]] = []  # (port, lost_ns, back_ns or end)
        self.last_speed: tuple[float, str] | None = None  # (m/s, source)
        self._raw: dict[str, list] = {}  # port -> [first read ns, last read ns, bytes]
        self._imu_batch: list[tuple[Any, int]] = []  # parsed and stamped, not yet written
        self.imu_bytes = 0  # read from the IMU port
        self.imu_samples = 0  # parsed from them (with or without specific force)
        self._first_imu_byte_ns: int | None = None
        self._warned_no_frames = False
        #: The IMU stamps written (ns), for the gap count at the end: 8 bytes a frame (a 10 h
        #: drive at 200 Hz: 58 MB), counted by the same function as ``imulog info``.
        self._written_stamps: list[np.ndarray] = []
        #: ``(gaps, frames missing)`` in the IMU stamps written, once :meth:`finish` ran.
        self.imu_gaps: tuple[int, int] | None = None
        #: The clock the IMU stamps are on, once the first samples came: "device" or "host".
        self.clock_used: str | None = None

    # -- the file ---------------------------------------------------------------------------------
    def open(self) -> None:
        """Create the output file and write its ``imulog.session`` metadata.

        Raises:
            SessionFileError: the file cannot be created.
        """
        cfg = self.config
        self.writer = SessionWriter(
            cfg.output, self._metadata(), chunk_seconds=1.0, fsync=cfg.fsync
        )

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

    def flush(self) -> None:
        """Write the IMU batch and the raw-byte blocks in progress and close the chunk (on disk
        with ``fsync``)."""
        assert self.writer is not None
        self._write_imu_batch()
        self._flush_raw()
        self.writer.flush()

    def finish(self, dropped_reads: int = 0) -> None:
        """End the session's data: a ``gap`` event for each port not back before the end, an
        ``overflow`` event for ``dropped_reads`` reads the queue dropped, then :meth:`flush`; and
        count the gaps in the IMU stamps written (:attr:`imu_gaps`)."""
        self._finish_gaps(dropped_reads)
        self.flush()
        self.imu_gaps = gap_counts(
            np.concatenate(self._written_stamps) if self._written_stamps else np.empty(0, np.int64)
        )

    def close(self) -> None:
        """Write the summary and footer and close the file (safe to call twice, or unopened).

        Raises:
            SessionFileError: the end could not be written (a full disk); the file is readable up
                to its last complete chunk.
        """
        if self.writer is None:
            return
        try:
            self.writer.close()
        except OSError as err:  # the writer's final file.close() flushing into a full disk
            raise SessionFileError(
                self.config.output, f"cannot finish: {err.strerror or err}"
            ) from err

    # -- items ------------------------------------------------------------------------------------
    def handle(self, source: str, item: Any) -> None:
        """One item of the queue: ``source`` is the queue's label of who sent it (``"imu"``,
        ``"gps"``, ``"obd"``, ``"key"``); ``item`` a :class:`Chunk`, :class:`PortLost`,
        :class:`PortRestored`, :class:`Reading`, :class:`ObdFailed` or a typed annotation."""
        if isinstance(item, Chunk):
            if item.port in self.lost:
                self._data_again(item)
            self._raw_bytes(item)
            if source == "imu":
                self.imu(item)
            elif source == "gps" and self.gps_parser is not None:
                for reading in self.gps_parser.feed(item.data, item.host_ns):
                    self.reading(reading)
        elif isinstance(item, PortLost):
            self._lost(item)
        elif isinstance(item, PortRestored):
            self._restored(item)
        elif source == "key":
            self.annotation(item)
        elif isinstance(item, Reading):
            self.reading(item)
        elif isinstance(item, ObdFailed):
            self.say(f"! {item.port}: {item.reason}; recording without OBD")

    def imu(self, chunk: Chunk) -> None:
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
                self.say(f"! {self.no_frames(from_port=True)}")
            return
        stamps = self.stamper.stamp_batch(samples)
        if self.clock_used is None:
            self._say_clock(samples[0])
        self._imu_batch.extend(zip(samples, stamps, strict=True))
        if chunk.host_ns - self._imu_batch[0][0].host_ns >= self.config.raw_batch_s * 1e9:
            self._write_imu_batch()

    def reading(self, reading: Reading, log_ns: int | None = None) -> None:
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

    def annotation(self, item: ann.Annotation) -> None:
        """What the operator typed: a reading or an event, logged now (it was typed on the host
        clock, and may have taken seconds to type); echoed on the console."""
        assert self.writer is not None
        now = self.clock()
        if isinstance(item, Reading):
            self.reading(item, log_ns=now)
        elif isinstance(item, ann.EventMark):
            stamp = self.on_sample_clock(item.stamp_ns)
            self.writer.write_event(stamp, item.kind, item.label, item.text, log_ns=now)
        self.say(f"  {_hms(item.stamp_ns)} {item.describe()}")

    # -- clocks -----------------------------------------------------------------------------------
    def _say_clock(self, sample: Any) -> None:
        """Once, at the first samples: which clock the stamps are on. ``--clock device`` on a
        stream without device time (a WitMotion without 0x50 time frames, VectorNav ASCII) cannot
        keep the device's spacing: warn, and say the host clock is used."""
        has_time = sample.device_time_ns is not None
        self.clock_used = "device" if has_time else "host"
        if not self.config.device_clock:
            return
        if has_time:
            self.say(
                "  --clock device: stamps are the device's time plus a fixed offset; typed "
                "readings and events are put on the same clock"
            )
        else:
            self.say(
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

    # -- counters ---------------------------------------------------------------------------------
    def parser_stats(self) -> dict[str, int]:
        """The IMU parser's counters (over every connection: a reconnect resets the parser and
        keeps them)."""
        return {key: int(value) for key, value in vars(self.parser.stats).items()}

    def no_frames(self, from_port: bool = False) -> str:
        """``no witmotion frames in N bytes [from PORT]: wrong --protocol or --baud?``"""
        where = f" from {self.config.device}" if from_port else ""
        return (
            f"no {self.config.protocol} frames in {self.imu_bytes} bytes{where}: "
            "wrong --protocol or --baud?"
        )

    # -- IMU frames -------------------------------------------------------------------------------
    def _write_imu_batch(self) -> None:
        batch, self._imu_batch = self._imu_batch, []
        if not batch:
            return
        assert self.writer is not None
        imu, mag = frames_from_samples([s for s, _ in batch], [st for _, st in batch])
        self.incomplete += len(batch) - len(imu)
        if len(imu):
            self.writer.write_imu(
                imu.stamp_ns, imu.specific_force, imu.angular_rate, log_ns=imu.log_ns
            )
            self._written_stamps.append(imu.stamp_ns)
            self.frames += len(imu)
            if self.config.frame_observer is not None:
                self.config.frame_observer(imu.stamp_ns, imu.specific_force, imu.angular_rate)
            if self.guide is not None:
                self._guide(imu.stamp_ns, imu.specific_force)
        if len(mag):
            self.writer.write_mag(mag.stamp_ns, mag.magnetic_field, log_ns=mag.log_ns)
            self.mag_frames += len(mag)

    def _guide(self, stamp_ns: np.ndarray, sf: np.ndarray) -> None:
        assert self.guide is not None and self.writer is not None
        for out in self.guide.update(stamp_ns, sf):
            if isinstance(out, GuideEvent):
                self.writer.write_event(
                    out.stamp_ns, out.kind, out.label, out.text, log_ns=self.clock()
                )
            elif isinstance(out, GuideMessage):
                self.say(("! " if out.warning else "") + out.text)
        if self.guide.done:
            self.request_stop("calibration complete")

    # -- raw bytes --------------------------------------------------------------------------------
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

    # -- gaps -------------------------------------------------------------------------------------
    def _lost(self, item: PortLost) -> None:
        self._flush_raw(item.port)
        self.lost[item.port] = item.host_ns
        self.say(f"! {item.port} lost ({item.reason}); reconnecting")

    def _restored(self, item: PortRestored) -> None:
        """The port is open again; the gap ends with its first data (a TCP peer may accept the
        connection long before it sends)."""
        if item.port == self.config.device:
            # A new connection starts a new stream (MotionNode resends its description; a
            # partial frame from before the gap is garbage).
            self.parser.reset()
        self.say(f"  {item.port} open again")

    def _data_again(self, chunk: Chunk) -> None:
        assert self.writer is not None
        lost_ns = self.lost.pop(chunk.port)
        gap = (chunk.host_ns - lost_ns) / 1e9
        self.writer.write_event(
            self.on_sample_clock(lost_ns),
            GAP_KIND,
            DISCONNECT,
            disconnect_text(chunk.port, gap),
            log_ns=chunk.host_ns,
        )
        self.gaps.append((chunk.port, lost_ns, chunk.host_ns))
        self.say(f"  {chunk.port} back after {gap:.1f} s (gap marked in /events)")

    def _finish_gaps(self, dropped_reads: int) -> None:
        assert self.writer is not None
        end = self.clock()
        for port, lost_ns in list(self.lost.items()):
            gap = (end - lost_ns) / 1e9
            self.writer.write_event(
                lost_ns,
                GAP_KIND,
                DISCONNECT,
                disconnect_text(port, gap, back=False),
                log_ns=end,
            )
            self.gaps.append((port, lost_ns, end))
        self.lost.clear()
        if dropped_reads:
            self.writer.write_event(
                end,
                GAP_KIND,
                OVERFLOW,
                overflow_text(dropped_reads),
                log_ns=end,
            )


def _hms(stamp_ns: int) -> str:
    return datetime.fromtimestamp(stamp_ns / 1e9, UTC).strftime("%H:%M:%S")


__all__ = ["SessionSink"]
