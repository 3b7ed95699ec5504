"""Reading sessions: MCAP -> per-topic numpy arrays, fast, and safely from damaged files.

:func:`read_session` walks the file with :mod:`imulog.schemas.mcap_walk` (records, chunks,
message indexes and what damage costs: see there) and decodes the messages the walk hands over.
The fixed-size IMU and magnetometer records of a group of chunks are decoded with one numpy
structured view. Records that do not fit the fixed layout (a different ``frame_id`` length,
big-endian CDR, ...) fall back to ``mcap_ros2``'s decoder (through its public
:class:`~mcap_ros2.decoder.DecoderFactory`), which is also the reference the fast path is tested
against. The low-rate topics are decoded one message at a time, by :mod:`imulog.schemas.cdr` when
their schema is ours. A message that does not decode is dropped, and so is a duplicated message;
each is counted in :class:`~imulog.schemas.session.ReadLoss`.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Schema
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap_ros2.decoder import DecoderFactory

from imulog.schemas import cdr, topics
from imulog.schemas.definitions import schema_text
from imulog.schemas.errors import SessionFileError
from imulog.schemas.mcap_records import (
    INT64_MAX,
    MSG_PREFIX,
    MSG_PREFIX_DTYPE,
    rows_at,
    u32_at,
    u64_at,
)
from imulog.schemas.mcap_walk import Channel, LossReport, McapWalk, walk_file
from imulog.schemas.session import (
    DistanceReadings,
    Events,
    ImuFrames,
    MagFrames,
    RawByteBlocks,
    Session,
    SessionMetadata,
    SpeedReadings,
)

_FIXED_TOPICS = {topics.IMU: cdr.imu_dtype, topics.MAG: cdr.mag_dtype}
_EXPECTED_TYPES = {
    t: (topics.TOPIC_TYPES[t], topics.TOPIC_TYPES[t].replace("/msg/", "/")) for t in _FIXED_TOPICS
}
#: Low-rate topics read one message at a time.
_READ_TOPICS = {*topics.SPEED_TOPICS, *topics.DISTANCE_TOPICS, topics.EVENTS, topics.RAW_BYTES}
_FAST_DECODERS = {
    topics.SPEED_TYPE: cdr.decode_reading,
    topics.DISTANCE_TYPE: cdr.decode_reading,
    topics.EVENT_TYPE: cdr.decode_event,
    topics.RAW_BYTES_TYPE: cdr.decode_raw_bytes,
}


def read_session(
    path: str | Path,
    *,
    raw_bytes: bool = False,
    head_only: bool = False,
    require_imu: bool = True,
    threads: bool = True,
) -> Session:
    """Read a session file into per-topic arrays (see :mod:`imulog.schemas.session`).

    A truncated file (a recorder killed mid-write) is read up to its last complete chunk, a
    damaged one as far as its checks allow (see :mod:`imulog.schemas.mcap_walk`), and
    ``session.loss`` says what was lost, dropped or repaired. ``raw_bytes`` also decodes
    ``/imu/raw_bytes``. ``head_only`` reads only up to the first chunk with IMU frames: the
    metadata and the start, cheaply (``loss`` then says nothing about the rest of the file).
    Without ``require_imu`` a file with no ``/imu/data_raw`` frames (a recording made with the
    wrong ``--protocol`` keeps only its raw bytes) reads as a session with no IMU frames.
    ``threads``: decompress and check the chunks on a second thread, overlapping with the walk
    (15 % faster on a free core); off in a process pool with one worker per core, where the
    thread only competes.

    Raises:
        SessionFileError: the file is missing, empty, not a regular file, not MCAP, has chunks
            whose compression needs a package that is not installed, or (with ``require_imu``)
            has no ``/imu/data_raw`` frames. Nothing else, whatever the bytes.
    """
    path = Path(path)
    report = LossReport()
    decoded = _Decoded(report)
    walk = walk_file(
        path,
        decoded,
        report,
        expected_types=_EXPECTED_TYPES,
        head_only=head_only,
        threads=threads,
    )
    return _assemble(walk, decoded, raw_bytes, require_imu)


# ---- decoders ------------------------------------------------------------------------------------
@cache
def _schema_bytes(type_name: str) -> bytes:
    return schema_text(type_name).encode()


@lru_cache(maxsize=64)
def _reference_decoder(schema_name: str, schema_data: bytes) -> Callable[[bytes], Any]:
    """mcap_ros2's decoder of a message with this ``ros2msg`` schema, as CDR (what the channel
    record says of its encodings is not asked, as on the fast path).

    Raises:
        whatever mcap_ros2 raises on a schema it cannot parse.
    """
    schema = Schema(id=0, name=schema_name, encoding=SchemaEncoding.ROS2, data=schema_data)
    decoder = DecoderFactory().decoder_for(MessageEncoding.CDR, schema)
    if decoder is None:  # not for these encodings
        raise ValueError(f"no mcap_ros2 decoder for {schema_name!r}")
    return decoder


def _reference(channel: Channel, data: bytes) -> Any:
    """One message of ``channel`` decoded by the reference decoder (mcap_ros2)."""
    return _reference_decoder(channel.schema_name, channel.schema_data)(data)


def _fields(channel: Channel, data: bytes) -> tuple:
    """The fields imulog reads of a low-rate message, as :mod:`imulog.schemas.cdr`'s decoders
    return them: through our own codec when the schema is ours, else through the reference."""
    fast = _FAST_DECODERS.get(channel.schema_name)
    if fast is not None and channel.schema_data == _schema_bytes(channel.schema_name):
        return fast(data)
    return _fields_of(_reference(channel, data), channel.schema_name)


def _fields_of(msg: Any, schema_name: str) -> tuple:
    """The fields of a message decoded by mcap_ros2, in the order of the fast decoders."""
    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    name = schema_name.replace("/msg/", "/")
    if name == "imulog_msgs/SpeedReading":
        return stamp, float(msg.speed), float(msg.resolution), str(msg.source)
    if name == "imulog_msgs/DistanceReading":
        return stamp, float(msg.distance), float(msg.resolution), str(msg.source)
    if name == "imulog_msgs/Event":
        return stamp, str(msg.kind), str(msg.label), str(msg.text)
    if name == "imulog_msgs/RawBytes":
        return stamp, str(msg.port), bytes(msg.data)
    raise ValueError(f"unexpected schema {schema_name!r}")


def _vec(v: Any) -> np.ndarray:
    return np.array([[float(v.x), float(v.y), float(v.z)]], dtype=np.float64)


# ---- what the walk hands over --------------------------------------------------------------------
@dataclass
class _Fixed:
    """Gathered message records of one fixed-layout channel."""

    stamp: list[np.ndarray] = field(default_factory=list)
    log: list[np.ndarray] = field(default_factory=list)
    a: list[np.ndarray] = field(default_factory=list)
    b: list[np.ndarray] = field(default_factory=list)


class _Decoded:
    """The messages of a walk (its :class:`~imulog.schemas.mcap_walk.MessageSink`): the
    fixed-layout topics decoded as they come, the low-rate ones kept as ``(log_ns, data)`` until
    the end (:func:`_assemble`); topics imulog does not use are ignored."""

    def __init__(self, report: LossReport) -> None:
        self.report = report
        self.fixed: dict[str, _Fixed] = {t: _Fixed() for t in _FIXED_TOPICS}
        self.other: dict[str, list[tuple[int, bytes]]] = {}  # topic -> (log_ns, data)
        self.channels_by_topic: dict[str, Channel] = {}

    def messages(self, channel: Channel, buf: np.ndarray, offsets: np.ndarray) -> None:
        if channel.topic in _FIXED_TOPICS:
            self._decode_fixed(channel, buf, offsets)
            return
        if channel.topic not in _READ_TOPICS:
            return  # a topic imulog does not use (a third party's camera, say)
        view = buf.data
        for off in offsets.tolist():
            _op, length, _cid, _seq, log = struct.unpack_from("<BQHIQ", view, off)
            self.message(channel, log, buf[off + MSG_PREFIX : off + 9 + length].tobytes())

    def message(self, channel: Channel, log_ns: int, data: bytes) -> None:
        if log_ns > INT64_MAX:
            self.report.dropped[f"{channel.topic} messages with a log time beyond int64"] += 1
            return
        if channel.topic in _FIXED_TOPICS:  # a record that does not fit the fixed layout
            self._decode_reference(channel, log_ns, data)
            return
        if channel.topic not in _READ_TOPICS:
            return  # a topic imulog does not use (a third party's camera, say)
        self.other.setdefault(channel.topic, []).append((log_ns, data))
        self.channels_by_topic.setdefault(channel.topic, channel)

    def enough(self) -> bool:
        """True once some IMU frames are decoded (for ``head_only``)."""
        return any(len(a) for a in self.fixed[topics.IMU].stamp)

    def _decode_fixed(self, channel: Channel, buf: np.ndarray, offsets: np.ndarray) -> None:
        """Decode all records of a fixed-layout topic at ``offsets`` of ``buf`` at once.

        Every record is gathered as if it had the layout of :func:`_record_dtype` and then
        checked (record length, ``frame_id`` length, little-endian CDR, a log time that fits
        int64). Records that fail the check take the reference path.
        """
        topic = channel.topic
        common, dtype = _record_dtype(buf, offsets, _FIXED_TOPICS[topic])
        inside = offsets + dtype.itemsize <= len(buf)
        rows = rows_at(buf, offsets[inside], dtype)
        encap = rows["encapsulation"]
        fits = (
            (rows["length"] == dtype.itemsize - 9)
            & (rows["frame_id_length"] == common)
            & (encap[:, 0] == 0)
            & (encap[:, 1] == 1)
            & (rows["log_time"] <= INT64_MAX)
        )
        if not fits.all():
            rows = rows[fits]
        fixed = self.fixed[topic]
        fixed.stamp.append(cdr.stamp_from_rows(rows))
        fixed.log.append(rows["log_time"].astype(np.int64))
        # Copies: a field of ``rows`` is a view that would keep every gathered row alive.
        if topic == topics.IMU:
            fixed.a.append(rows["linear_acceleration"].copy())
            fixed.b.append(rows["angular_velocity"].copy())
        else:
            fixed.a.append(rows["magnetic_field"].copy())
        slow = np.concatenate([offsets[~inside], offsets[inside][~fits]])
        view = buf.data
        for off in slow.tolist():
            _op, length, _cid, _seq, log = struct.unpack_from("<BQHIQ", view, off)
            self._decode_reference(channel, log, buf[off + MSG_PREFIX : off + 9 + length].tobytes())

    def _decode_reference(self, channel: Channel, log_ns: int, data: bytes) -> None:
        if log_ns > INT64_MAX:
            self.report.dropped[f"{channel.topic} messages with a log time beyond int64"] += 1
            return
        try:
            msg = _reference(channel, data)
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            a = _vec(msg.magnetic_field if channel.topic == topics.MAG else msg.linear_acceleration)
            b = _vec(msg.angular_velocity) if channel.topic == topics.IMU else None
            if not -(1 << 63) <= stamp <= INT64_MAX:
                raise OverflowError("stamp beyond int64")
        except Exception:  # noqa: BLE001 - whatever a third-party decoder raises on bad bytes
            self.report.dropped[f"{channel.topic} messages that do not decode"] += 1
            return
        fixed = self.fixed[channel.topic]
        fixed.stamp.append(np.array([stamp], dtype=np.int64))
        fixed.log.append(np.array([log_ns], dtype=np.int64))
        fixed.a.append(a)
        if b is not None:
            fixed.b.append(b)


def _record_dtype(
    buf: np.ndarray, offsets: np.ndarray, layout: Callable[[bytes], np.dtype]
) -> tuple[int, np.dtype]:
    """``(frame_id length, dtype)`` of the message records of a fixed-layout topic at ``offsets``
    of ``buf``: the layout is set by the first record's ``frame_id`` length when its record
    length agrees (else by the first of the next 63 that does; 0: none does, and every record
    will take the reference path)."""
    record_length = int(u64_at(buf, offsets[:1] + 1)[0])
    fid = u32_at(buf, np.minimum(offsets[:64] + MSG_PREFIX + 12, len(buf) - 4))
    common = 0
    for candidate in dict.fromkeys(fid.tolist()):
        if 1 <= candidate <= 256 and (
            MSG_PREFIX - 9 + layout(b"x" * (candidate - 1)).itemsize == record_length
        ):
            common = candidate
            break
    return common, np.dtype(MSG_PREFIX_DTYPE + layout(b"x" * max(common - 1, 0)).descr)


# ---- the session ---------------------------------------------------------------------------------
def _assemble(walk: McapWalk, decoded: _Decoded, raw_bytes: bool, require_imu: bool) -> Session:
    """The session of a walk and what it decoded: the fixed-layout frames sorted by stamp and
    rid of duplicates, the low-rate topics decoded now.

    Raises:
        SessionFileError: with ``require_imu``, no IMU channel or no IMU message; a low-rate
            topic with another schema than imulog's.
    """
    path, report = walk.path, walk.report
    imu_channels = [
        c for c in (*walk.channels.values(), *walk.spare.values()) if c.topic == topics.IMU
    ]
    if not imu_channels and require_imu:
        extra = "" if walk.chunks else " and no complete chunk"
        loss = report.loss(walk.chunks, walk.size)
        lost = f" ({loss.describe()})" if loss is not None and loss.lost_bytes else ""
        raise SessionFileError(path, f"no {topics.IMU} topic{extra} (not an imulog session?){lost}")
    imu = _imu_frames(decoded.fixed[topics.IMU], report)
    if len(imu) == 0 and require_imu:
        loss = report.loss(walk.chunks, walk.size)
        raise SessionFileError(
            path, f"no {topics.IMU} messages" + (f" ({loss.describe()})" if loss else "")
        )
    session = Session(
        metadata=SessionMetadata.from_record(walk.metadata or {}),
        imu=imu,
        mag=_mag_frames(decoded.fixed[topics.MAG], report),
        path=path,
    )
    for topic, items in decoded.other.items():
        if topic == topics.RAW_BYTES and not raw_bytes:
            continue
        channel = decoded.channels_by_topic[topic]
        expected = topics.TOPIC_TYPES[topic]
        if channel.schema_name.replace("/msg/", "/") != expected.replace("/msg/", "/"):
            raise SessionFileError(
                path, f"{topic} has schema {channel.schema_name!r}, expected {expected}"
            )
        _add_low_rate(session, topic, channel, items, report)
    session.loss = report.loss(walk.chunks, walk.size)
    return session


def _imu_frames(fixed: _Fixed, report: LossReport) -> ImuFrames:
    stamp, log, sf, gyro = _dedupe(
        report,
        topics.IMU,
        *_sorted(
            _concat(fixed.stamp, (0,), np.int64),
            _concat(fixed.log, (0,), np.int64),
            _concat(fixed.a, (0, 3), np.float64),
            _concat(fixed.b, (0, 3), np.float64),
        ),
    )
    return ImuFrames(stamp, sf, gyro, log)


def _mag_frames(fixed: _Fixed, report: LossReport) -> MagFrames:
    stamp, log, field_ = _dedupe(
        report,
        topics.MAG,
        *_sorted(
            _concat(fixed.stamp, (0,), np.int64),
            _concat(fixed.log, (0,), np.int64),
            _concat(fixed.a, (0, 3), np.float64),
        ),
    )
    return MagFrames(stamp, field_, log)


def _add_low_rate(
    session: Session,
    topic: str,
    channel: Channel,
    items: list[tuple[int, bytes]],
    report: LossReport,
) -> None:
    """The messages of a low-rate topic, decoded, into ``session`` (duplicates dropped)."""
    unique = list(dict.fromkeys(items))
    if len(unique) < len(items):
        report.dropped[f"duplicate {topic} messages"] += len(items) - len(unique)
    columns = _columns(channel, unique, report)
    if columns is None:
        return
    stamp, log, *values = columns
    if topic == topics.RAW_BYTES:
        port, data = values
        session.raw_bytes = RawByteBlocks(stamp, port, list(data), log)
        return
    a, b, c = values  # value, resolution, source; an event's kind, label, text
    if topic in topics.SPEED_TOPICS:
        session.speed[topic] = SpeedReadings(stamp, a, b, c, log)
    elif topic in topics.DISTANCE_TOPICS:
        session.distance[topic] = DistanceReadings(stamp, a, b, c, log)
    else:
        session.events = Events(stamp, a, b, c, log)


def _columns(
    channel: Channel, items: list[tuple[int, bytes]], report: LossReport
) -> list[np.ndarray] | None:
    """``[stamp_ns, log_ns, *fields]`` of a low-rate topic's messages, sorted by stamp; messages
    that do not decode are dropped and counted (None when none is left)."""
    rows = []
    for log_ns, data in items:
        try:
            decoded = _fields(channel, data)
            if not -(1 << 63) <= decoded[0] <= INT64_MAX:
                raise OverflowError("stamp beyond int64")
        except Exception:  # noqa: BLE001 - whatever a decoder raises on bad bytes
            report.dropped[f"{channel.topic} messages that do not decode"] += 1
            continue
        rows.append((*decoded, log_ns))
    if not rows:
        return None
    order = np.argsort(np.array([r[0] for r in rows], dtype=np.int64), kind="stable")
    columns = [np.array([r[i] for r in rows], dtype=object)[order] for i in range(len(rows[0]))]
    stamp, *fields, log = columns
    return [stamp.astype(np.int64), log.astype(np.int64), *fields]


def _sorted(stamp: np.ndarray, *columns: np.ndarray) -> tuple[np.ndarray, ...]:
    if len(stamp) > 1 and np.any(np.diff(stamp) < 0):
        order = np.argsort(stamp, kind="stable")
        return (stamp[order], *(c[order] for c in columns))
    return (stamp, *columns)


def _dedupe(
    report: LossReport, topic: str, stamp: np.ndarray, *columns: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Drop rows equal to the row before them in every column (a message read twice), sorted by
    stamp; count them."""
    if len(stamp) < 2:
        return (stamp, *columns)
    same = stamp[1:] == stamp[:-1]
    if not same.any():
        return (stamp, *columns)
    for c in columns:
        same &= (c[1:] == c[:-1]).reshape(len(same), -1).all(axis=1)
    if not same.any():
        return (stamp, *columns)
    keep = np.r_[True, ~same]
    report.dropped[f"duplicate {topic} messages"] += int(same.sum())
    return (stamp[keep], *(c[keep] for c in columns))


def _concat(parts: list[np.ndarray], shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(shape, dtype=dtype)
