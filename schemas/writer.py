"""Writing sessions: ``SessionWriter`` for a live recording, ``write_session`` for a whole Session."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

import numpy as np
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, Writer
from numpy.typing import ArrayLike

from imulog.schemas import cdr, topics
from imulog.schemas.definitions import schema_text
from imulog.schemas.errors import SessionFileError
from imulog.schemas.session import DistanceReadings, Session, SessionMetadata, SpeedReadings

_FRAME_ID = topics.IMU_FRAME_ID.encode()
_LIBRARY = "imulog"


def _as_ns(stamp_ns: ArrayLike) -> np.ndarray:
    return np.atleast_1d(np.asarray(stamp_ns, dtype=np.int64))


def _log_ns(stamp_ns: np.ndarray, log_ns: ArrayLike | None) -> np.ndarray:
    return stamp_ns if log_ns is None else np.broadcast_to(_as_ns(log_ns), stamp_ns.shape)


class SessionWriter:
    """Writes one session to an MCAP file (profile ``ros2``, ``cdr``, zstd chunks, full indexes).

    The ``imulog.session`` metadata record is written first, so a file cut short still has it.
    A chunk is closed when it would span more than ``chunk_seconds`` of log time (and on
    :meth:`flush`); with ``fsync`` every closed chunk is also forced to disk, so a power cut loses
    at most the chunk in progress. Channels are registered on first use.

    Raises:
        SessionFileError: the file cannot be created or written (names the file and the OS error).
    """

    def __init__(
        self,
        path: str | Path,
        metadata: SessionMetadata,
        chunk_seconds: float | None = 1.0,
        fsync: bool = False,
        chunk_size: int = 4 * 1024 * 1024,
    ) -> None:
        self.path = Path(path)
        self._chunk_ns = None if chunk_seconds is None else int(chunk_seconds * 1e9)
        self._fsync = fsync
        self._chunk_start_ns: int | None = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._closed = False
        try:
            self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - closed in close()
            self._mcap = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            self._mcap.start(profile=Profile.ROS2, library=_LIBRARY)
            self._mcap.add_metadata(topics.METADATA_NAME, metadata.to_record())
            self._file.flush()
        except OSError as err:
            raise SessionFileError(self.path, f"cannot write: {err.strerror or err}") from err

    # -- channels ---------------------------------------------------------------------------
    def _channel(self, topic: str) -> int:
        channel_id = self._channels.get(topic)
        if channel_id is None:
            type_name = topics.TOPIC_TYPES[topic]
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                schema_id = self._mcap.register_schema(
                    type_name, SchemaEncoding.ROS2, schema_text(type_name).encode()
                )
                self._schemas[type_name] = schema_id
            channel_id = self._mcap.register_channel(topic, MessageEncoding.CDR, schema_id)
            self._channels[topic] = channel_id
        return channel_id

    def _add(self, channel_id: int, stamp_ns: int, log_ns: int, data: bytes) -> None:
        if self._closed:
            raise SessionFileError(self.path, "write after close")
        if self._chunk_ns is not None:
            if self._chunk_start_ns is None:
                self._chunk_start_ns = log_ns
            elif log_ns - self._chunk_start_ns >= self._chunk_ns:
                self.flush()
                self._chunk_start_ns = log_ns
        try:
            self._mcap.add_message(channel_id, log_ns, data, stamp_ns)
        except OSError as err:
            raise SessionFileError(self.path, f"cannot write: {err.strerror or err}") from err

    def _add_rows(
        self, topic: str, rows: np.ndarray, stamp_ns: np.ndarray, log_ns: np.ndarray
    ) -> None:
        channel_id = self._channel(topic)
        payload = rows.tobytes()
        size = rows.dtype.itemsize
        for i, (stamp, log) in enumerate(zip(stamp_ns.tolist(), log_ns.tolist(), strict=True)):
            self._add(channel_id, stamp, log, payload[i * size : (i + 1) * size])

    # -- messages ---------------------------------------------------------------------------
    def write_imu(
        self,
        stamp_ns: ArrayLike,
        specific_force: ArrayLike,
        angular_rate: ArrayLike,
        log_ns: ArrayLike | None = None,
    ) -> None:
        """One IMU frame or n frames: ``stamp_ns`` int (n,), ``specific_force`` (n, 3) m/s^2,
        ``angular_rate`` (n, 3) rad/s, ``log_ns`` host receive time (defaults to ``stamp_ns``)."""
        stamps = _as_ns(stamp_ns)
        sf = np.asarray(specific_force, dtype=np.float64).reshape(-1, 3)
        gyro = np.asarray(angular_rate, dtype=np.float64).reshape(-1, 3)
        rows = cdr.encode_imu(stamps, sf, gyro, _FRAME_ID)
        self._add_rows(topics.IMU, rows, stamps, _log_ns(stamps, log_ns))

    def write_mag(
        self, stamp_ns: ArrayLike, magnetic_field: ArrayLike, log_ns: ArrayLike | None = None
    ) -> None:
        """One magnetometer frame or n frames, ``magnetic_field`` (n, 3) in tesla."""
        stamps = _as_ns(stamp_ns)
        rows = cdr.encode_mag(
            stamps, np.asarray(magnetic_field, dtype=np.float64).reshape(-1, 3), _FRAME_ID
        )
        self._add_rows(topics.MAG, rows, stamps, _log_ns(stamps, log_ns))

    def _write_readings(
        self,
        topic: str,
        stamp_ns: ArrayLike,
        value: ArrayLike,
        resolution: ArrayLike,
        source: str | Sequence[str],
        log_ns: ArrayLike | None,
    ) -> None:
        stamps = _as_ns(stamp_ns)
        n = len(stamps)
        values = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,))
        res = np.broadcast_to(np.asarray(resolution, dtype=np.float64), (n,))
        sources = [source] * n if isinstance(source, str) else list(source)
        logs = _log_ns(stamps, log_ns)
        channel_id = self._channel(topic)
        for i in range(n):
            data = cdr.encode_reading(
                int(stamps[i]), "", float(values[i]), float(res[i]), sources[i]
            )
            self._add(channel_id, int(stamps[i]), int(logs[i]), data)

    def write_speed(
        self,
        topic: str,
        stamp_ns: ArrayLike,
        speed: ArrayLike,
        resolution: ArrayLike,
        source: str | Sequence[str],
        log_ns: ArrayLike | None = None,
    ) -> None:
        """Speed reading(s) on ``topic`` (one of ``topics.SPEED_TOPICS``): m/s, resolution m/s."""
        if topics.TOPIC_TYPES.get(topic) != topics.SPEED_TYPE:
            raise ValueError(f"{topic} is not a speed topic")
        self._write_readings(topic, stamp_ns, speed, resolution, source, log_ns)

    def write_distance(
        self,
        topic: str,
        stamp_ns: ArrayLike,
        distance: ArrayLike,
        resolution: ArrayLike,
        source: str | Sequence[str],
        log_ns: ArrayLike | None = None,
    ) -> None:
        """Odometer reading(s) on ``topic``: m, resolution m."""
        if topics.TOPIC_TYPES.get(topic) != topics.DISTANCE_TYPE:
            raise ValueError(f"{topic} is not a distance topic")
        self._write_readings(topic, stamp_ns, distance, resolution, source, log_ns)

    def write_event(
        self, stamp_ns: int, kind: str, label: str, text: str = "", log_ns: int | None = None
    ) -> None:
        """One event on ``/events`` (see :class:`imulog.schemas.session.Events` for the kinds)."""
        data = cdr.encode_event(int(stamp_ns), "", kind, label, text)
        self._add(
            self._channel(topics.EVENTS),
            int(stamp_ns),
            int(stamp_ns if log_ns is None else log_ns),
            data,
        )

    def write_raw_bytes(
        self, stamp_ns: int, port: str, data: bytes, log_ns: int | None = None
    ) -> None:
        """A block of the untouched byte stream read from ``port``."""
        payload = cdr.encode_raw_bytes(int(stamp_ns), "", port, bytes(data))
        log = int(stamp_ns if log_ns is None else log_ns)
        self._add(self._channel(topics.RAW_BYTES), int(stamp_ns), log, payload)

    # -- lifecycle --------------------------------------------------------------------------
    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS (and the disk, with fsync)."""
        try:
            self._mcap.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        except OSError as err:
            raise SessionFileError(self.path, f"cannot write: {err.strerror or err}") from err
        self._chunk_start_ns = None

    def close(self) -> None:
        """Write the summary and footer and close the file. Safe to call twice.

        Raises:
            SessionFileError: the end of the file could not be written (a full disk, say); what
                was written before stays readable up to its last complete chunk.
        """
        if self._closed:
            return
        self._closed = True
        try:
            try:
                self._mcap.finish()
                self._file.flush()
                if self._fsync:
                    os.fsync(self._file.fileno())
            finally:
                self._file.close()
        except OSError as err:
            raise SessionFileError(self.path, f"cannot finish: {err.strerror or err}") from err

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _rows_bytes(rows: np.ndarray) -> list[bytes]:
    """The CDR payload of each row of a structured array from :mod:`imulog.schemas.cdr`."""
    blob, size = rows.tobytes(), rows.dtype.itemsize
    return [blob[i * size : (i + 1) * size] for i in range(len(rows))]


def _payloads(session: Session) -> Iterator[tuple[str, np.ndarray, np.ndarray, list[bytes]]]:
    """``(topic, stamp_ns, log_ns, CDR payloads)`` of every topic of ``session`` that has data;
    IMU and magnetometer frames encoded in bulk."""
    imu, mag = session.imu, session.mag
    rows = cdr.encode_imu(imu.stamp_ns, imu.specific_force, imu.angular_rate, _FRAME_ID)
    yield topics.IMU, imu.stamp_ns, imu.log_ns, _rows_bytes(rows)
    if len(mag):
        rows = cdr.encode_mag(mag.stamp_ns, mag.magnetic_field, _FRAME_ID)
        yield topics.MAG, mag.stamp_ns, mag.log_ns, _rows_bytes(rows)
    readings: list[tuple[str, SpeedReadings | DistanceReadings, np.ndarray]]
    readings = [(t, r, r.speed) for t, r in session.speed.items()]
    readings += [(t, r, r.distance) for t, r in session.distance.items()]
    for topic, r, values in readings:
        columns = zip(
            r.stamp_ns.tolist(), values.tolist(), r.resolution.tolist(), r.source, strict=True
        )
        yield (
            topic,
            r.stamp_ns,
            r.log_ns,
            [cdr.encode_reading(s, "", v, q, str(src)) for s, v, q, src in columns],
        )
    ev = session.events
    events = zip(ev.stamp_ns.tolist(), ev.kind, ev.label, ev.text, strict=True)
    yield (
        topics.EVENTS,
        ev.stamp_ns,
        ev.log_ns,
        [cdr.encode_event(s, "", k, lab, t) for s, k, lab, t in events],
    )
    raw = session.raw_bytes
    blocks = zip(raw.stamp_ns.tolist(), raw.port, raw.data, strict=True)
    yield (
        topics.RAW_BYTES,
        raw.stamp_ns,
        raw.log_ns,
        [cdr.encode_raw_bytes(s, "", p, d) for s, p, d in blocks],
    )


def write_session(path: str | Path, session: Session, chunk_seconds: float | None = 1.0) -> None:
    """Write a whole in-memory ``Session`` to ``path``, all topics merged in log-time order.

    Raises:
        SessionFileError: the file cannot be written.
    """
    parts = [p for p in _payloads(session) if len(p[1])]
    topic_of = np.concatenate(
        [np.full(len(stamp), k) for k, (_t, stamp, _l, _d) in enumerate(parts)]
    )
    stamp_all = np.concatenate([stamp for _t, stamp, _l, _d in parts]).tolist()
    log_all = np.concatenate([log for _t, _s, log, _d in parts])
    payloads = [d for _t, _s, _l, data in parts for d in data]
    order = np.argsort(log_all, kind="stable").tolist()
    log_list, topic_list = log_all.tolist(), topic_of.tolist()
    with SessionWriter(path, session.metadata, chunk_seconds=chunk_seconds) as writer:
        channel = [writer._channel(topic) for topic, _s, _l, _d in parts]
        for i in order:
            writer._add(channel[topic_list[i]], stamp_all[i], log_list[i], payloads[i])
