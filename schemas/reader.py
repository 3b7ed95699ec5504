"""Reading sessions: MCAP -> per-topic numpy arrays, fast.

The file is walked record by record (no summary needed, so a file cut short by a crash reads up to
its last complete chunk). Chunks are taken in groups of about 2 MB decompressed: each chunk is
decompressed once, the message index records after the chunks locate every message of a channel
(all the group's indexes decoded at once), and the fixed-size IMU and magnetometer records of the
group are decoded with one numpy structured view. Records that do not fit the fixed layout (a
different ``frame_id`` length, big-endian CDR, ...) fall back to ``mcap_ros2``'s decoder, which is
also the reference the fast path is tested against.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import mmap
import struct
import zlib
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import zstandard
from mcap_ros2._dynamic import generate_dynamic

from imulog.schemas import cdr, topics
from imulog.schemas.definitions import schema_text
from imulog.schemas.errors import SessionFileError
from imulog.schemas.session import (
    DistanceReadings,
    Events,
    ImuFrames,
    MagFrames,
    RawByteBlocks,
    ReadLoss,
    Session,
    SessionMetadata,
    SpeedReadings,
)

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x03, 0x04, 0x05, 0x06
_OP_MESSAGE_INDEX, _OP_METADATA, _OP_DATA_END = 0x07, 0x0C, 0x0F
#: Bytes of a message record before its data: opcode, length, channel, sequence, log, publish time.
_MSG_PREFIX = 1 + 8 + 2 + 4 + 8 + 8
_MSG_PREFIX_DTYPE = [("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                     ("log_time", "<u8"), ("publish_time", "<u8")]  # fmt: skip
#: Decompressed bytes of a group of chunks, decoded together (bounds memory on long files; 2 MB
#: keeps a group in cache while it is decoded: 6 % faster than 8 MB without the thread).
_GROUP_BYTES = 2 * 1024 * 1024
#: At most this many chunks in a group (a group is one task for the unpacking thread).
_GROUP_CHUNKS = 64
#: Bytes of the mapped file walked before their pages are given back.
_RELEASE_BYTES = 16 * 1024 * 1024
_FIXED_TOPICS = {topics.IMU: cdr.imu_dtype, topics.MAG: cdr.mag_dtype}
_EXPECTED_TYPES = {
    t: (topics.TOPIC_TYPES[t], topics.TOPIC_TYPES[t].replace("/msg/", "/")) for t in _FIXED_TOPICS
}


@dataclass
class _Channel:
    id: int
    topic: str
    schema_name: str
    schema_data: bytes
    encoding: str
    decoder: Any = None

    def decode(self, data: bytes) -> Any:
        """The reference decoder (mcap_ros2) for one message."""
        if self.decoder is None:
            self.decoder = generate_dynamic(self.schema_name, self.schema_data.decode())[
                self.schema_name
            ]
        return self.decoder(data)

    def fields(self, data: bytes) -> tuple:
        """The fields imulog reads of a low-rate message, as :mod:`imulog.schemas.cdr`'s
        decoders return them: through our own codec when the schema is ours, else through
        the reference decoder."""
        fast = _FAST_DECODERS.get(self.schema_name)
        if fast is not None and self.schema_data == _schema_bytes(self.schema_name):
            return fast(data)
        return _fields_of(self.decode(data), self.schema_name)


#: Low-rate topics read one message at a time.
_READ_TOPICS = {*topics.SPEED_TOPICS, *topics.DISTANCE_TOPICS, topics.EVENTS, topics.RAW_BYTES}
_FAST_DECODERS = {
    topics.SPEED_TYPE: cdr.decode_reading,
    topics.DISTANCE_TYPE: cdr.decode_reading,
    topics.EVENT_TYPE: cdr.decode_event,
    topics.RAW_BYTES_TYPE: cdr.decode_raw_bytes,
}


@cache
def _schema_bytes(type_name: str) -> bytes:
    return schema_text(type_name).encode()


def _fields_of(msg: Any, schema_name: str) -> tuple:
    """The fields of a message decoded by mcap_ros2, in the order of the fast decoders."""
    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    name = schema_name.replace("/msg/", "/")
    if name == "imulog_msgs/SpeedReading":
        return stamp, msg.speed, msg.resolution, msg.source
    if name == "imulog_msgs/DistanceReading":
        return stamp, msg.distance, msg.resolution, msg.source
    if name == "imulog_msgs/Event":
        return stamp, msg.kind, msg.label, msg.text
    if name == "imulog_msgs/RawBytes":
        return stamp, msg.port, bytes(msg.data)
    raise ValueError(f"unexpected schema {schema_name!r}")


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    return bytes(buf[pos + 4 : pos + 4 + n]).decode(), pos + 4 + n


def _string_map(buf: memoryview, pos: int) -> tuple[dict[str, str], int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    end, pos, out = pos + 4 + n, pos + 4, {}
    while pos < end:
        key, pos = _string(buf, pos)
        out[key], pos = _string(buf, pos)
    return out, end


#: Unpack chunks on a worker thread (set off by :func:`unpack_on_thread` in processes that
#: already have every core busy, such as the workers of ``imulog process -j N``).
_UNPACK_ON_THREAD = True


def unpack_on_thread(enabled: bool) -> None:
    """Whether :func:`read_session` decompresses and checks chunks on a second thread (default
    yes: it overlaps with the walk, 15 % faster on a free core; in a process pool with one worker
    per core the thread only competes)."""
    global _UNPACK_ON_THREAD
    _UNPACK_ON_THREAD = enabled


class _InPlace(contextlib.AbstractContextManager):
    """An executor that runs each call at once, in this thread."""

    def submit(self, fn: Any, *args: Any) -> cf.Future:
        done: cf.Future = cf.Future()
        done.set_result(fn(*args))
        return done

    def __exit__(self, *exc: object) -> None:
        return None


class _CorruptChunkError(Exception):
    """A chunk that cannot be used; its message is the reason (becomes ``ReadLoss.reason``)."""


@dataclass
class _Fixed:
    """Gathered message records of one fixed-layout channel."""

    stamp: list[np.ndarray] = field(default_factory=list)
    log: list[np.ndarray] = field(default_factory=list)
    a: list[np.ndarray] = field(default_factory=list)
    b: list[np.ndarray] = field(default_factory=list)


@dataclass
class _Group:
    """Chunk records walked together, with the message index records that follow each."""

    pos: list[int] = field(default_factory=list)  # file offset of each chunk record
    bodies: list[bytes] = field(default_factory=list)  # each chunk record's body
    index_bodies: list[bytes] = field(default_factory=list)  # message index record bodies
    index_chunk: list[int] = field(default_factory=list)  # the chunk each index belongs to
    unindexed: set[int] = field(default_factory=set)  # chunks whose indexes were cut off
    usize: int = 0  # decompressed bytes of the chunks

    def __len__(self) -> int:
        return len(self.pos)

    def add_chunk(self, pos: int, body: bytes) -> None:
        self.pos.append(pos)
        self.bodies.append(body)
        self.usize += struct.unpack_from("<Q", body, 16)[0]

    def add_index(self, body: bytes) -> None:
        self.index_bodies.append(body)
        self.index_chunk.append(len(self.pos) - 1)


class _SessionReader:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, _Channel] = {}
        self.metadata: dict[str, str] | None = None
        self.fixed: dict[str, _Fixed] = {t: _Fixed() for t in _FIXED_TOPICS}
        self.other: dict[str, list[tuple[int, bytes]]] = {}  # topic -> (log_ns, data)
        self.chunks = 0
        self.loss: ReadLoss | None = None
        self.decompressor = zstandard.ZstdDecompressor()
        self.head_only = False  # stop after the first chunk with IMU frames
        self.group_chunks = _GROUP_CHUNKS
        self.size = 0
        self.corrupt = False  # a corrupt chunk was met: the rest of the file is not used

    # -- top level --------------------------------------------------------------------------
    def read(self, f: BinaryIO, size: int) -> None:
        if f.read(len(MAGIC)) != MAGIC:
            raise SessionFileError(self.path, "not an MCAP file (bad magic bytes)")
        # Mapped, not read: no copy of each record; pages already decoded are handed back to
        # the OS as the walk goes on, so a long file does not stay resident.
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            self._walk_file(mm, size)

    def _walk_file(self, mm: mmap.mmap, size: int) -> None:
        """Walk the records; chunks are decompressed and checked in groups on a worker thread
        (zstd and CRC32 release the GIL) while this thread walks on, then decoded in file order."""
        pos, released = len(MAGIC), 0
        group = _Group()
        in_index = False  # the last records read were a chunk and its message indexes
        header = struct.Struct("<BQ")
        threaded = _UNPACK_ON_THREAD and not self.head_only
        with cf.ThreadPoolExecutor(max_workers=1) if threaded else _InPlace() as worker:
            queued: deque[tuple[_Group, cf.Future]] = deque()
            while True:
                if pos == size:
                    self._lost(pos, size, "no footer: the recording did not finish")
                    break
                if pos + 9 > size:
                    self._lost(pos, size, "incomplete record header")
                    break
                opcode, length = header.unpack_from(mm, pos)
                if length > size - pos - 9:
                    self._lost(
                        pos, size, "incomplete record (the chunk in progress when it stopped)"
                    )
                    break
                body = mm[pos + 9 : pos + 9 + length]
                if opcode != _OP_MESSAGE_INDEX:
                    in_index = False
                    if len(group) >= self.group_chunks or group.usize >= _GROUP_BYTES:
                        queued.append((group, worker.submit(self._unpack_group, group.bodies)))
                        group = _Group()
                        if len(queued) > 1 and not self._take(*queued.popleft()):
                            break
                        if self.head_only and self._has_imu():
                            return
                if opcode == _OP_CHUNK:
                    group.add_chunk(pos, body)
                    in_index = True
                elif opcode == _OP_MESSAGE_INDEX and in_index:
                    group.add_index(body)
                elif opcode == _OP_DATA_END:
                    in_index = False
                    if mm[size - len(MAGIC) : size] != MAGIC:
                        self.loss = ReadLoss(size, 0, 0, "summary or footer cut off; data complete")
                    break
                elif opcode != _OP_MESSAGE_INDEX:
                    self._top_level(opcode, memoryview(body))
                pos += 9 + length
                if pos - released >= _RELEASE_BYTES:
                    end = pos - pos % mmap.PAGESIZE
                    mm.madvise(mmap.MADV_DONTNEED, released, end - released)
                    released = end
            if in_index and len(group):  # cut inside the last chunk's indexes: walk it instead
                group.unindexed.add(len(group) - 1)
            if len(group):
                queued.append((group, worker.submit(self._unpack_group, group.bodies)))
            while queued:
                self._take(*queued.popleft())
        if self.loss is not None and not self.corrupt:
            self.loss.complete_chunks = self.chunks  # the walk's loss, counted now all are taken

    def _unpack_group(self, bodies: list[bytes]) -> list[bytes | str]:
        """Decompressed and CRC-checked records of each chunk body, or why it is corrupt (runs on
        the worker thread)."""
        out: list[bytes | str] = []
        for body in bodies:
            try:
                out.append(self._unpack_chunk(memoryview(body)))
            except _CorruptChunkError as err:
                out.append(str(err))
        return out

    def _take(self, group: _Group, done: cf.Future) -> bool:
        """Decode the unpacked chunks of ``group``, in file order; at a corrupt chunk record the
        loss there and return False: nothing after it is used."""
        if self.corrupt:
            return False
        records: list[bytes] = []
        for pos, unpacked in zip(group.pos, done.result(), strict=True):
            if isinstance(unpacked, str):
                self.corrupt = True
                self.loss = ReadLoss(pos, self.size - pos, self.chunks, unpacked)
                break
            records.append(unpacked)
        self.chunks += len(records)
        self._decode(records, self._message_offsets(group, records))
        return not self.corrupt

    def _has_imu(self) -> bool:
        """True once some IMU frames are decoded (for ``head_only``)."""
        return any(len(a) for a in self.fixed[topics.IMU].stamp)

    def _lost(self, pos: int, size: int, reason: str) -> None:
        self.loss = ReadLoss(
            offset=pos, lost_bytes=size - pos, complete_chunks=self.chunks, reason=reason
        )

    def _unpack_chunk(self, body: memoryview) -> bytes:
        """The records of a chunk record's body, decompressed and checked against its CRC.

        Raises:
            _CorruptChunkError: the data does not decompress or does not match its size or CRC.
        """
        _start, _end, usize, crc = struct.unpack_from("<QQQI", body, 0)
        compression, p = _string(body, 28)
        (clen,) = struct.unpack_from("<Q", body, p)
        data = body[p + 8 : p + 8 + clen]
        try:
            if compression == "zstd":
                records = self.decompressor.decompress(data, max_output_size=usize)
            elif compression == "":
                records = bytes(data)
            elif compression == "lz4":
                import lz4.frame

                records = lz4.frame.decompress(bytes(data))
            else:
                raise _CorruptChunkError(f"unsupported chunk compression {compression!r}")
        except zstandard.ZstdError as err:
            raise _CorruptChunkError("corrupt chunk (zstd)") from err
        if len(records) != usize or (crc and zlib.crc32(records) != crc):
            raise _CorruptChunkError("corrupt chunk (CRC mismatch)")
        return records

    def _top_level(self, opcode: int, body: memoryview) -> None:
        """Schema, channel, metadata and (unchunked) message records."""
        if opcode == _OP_SCHEMA:
            (sid,) = struct.unpack_from("<H", body, 0)
            name, p = _string(body, 2)
            encoding, p = _string(body, p)
            (n,) = struct.unpack_from("<I", body, p)
            self.schemas[sid] = (name, encoding, bytes(body[p + 4 : p + 4 + n]))
        elif opcode == _OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, p = _string(body, 4)
            encoding, p = _string(body, p)
            name, _enc, data = self.schemas.get(sid, ("", "", b""))
            expected = _EXPECTED_TYPES.get(topic)
            if expected and name not in expected:
                raise SessionFileError(
                    self.path, f"{topic} has schema {name!r}, expected {expected[0]}"
                )
            self.channels[cid] = _Channel(cid, topic, name, data, encoding)
        elif opcode == _OP_METADATA:
            name, p = _string(body, 0)
            if name == topics.METADATA_NAME:
                self.metadata, _ = _string_map(body, p)
        elif opcode == _OP_MESSAGE:
            (cid,) = struct.unpack_from("<H", body, 0)
            channel = self.channels.get(cid)
            if channel is not None:
                (log,) = struct.unpack_from("<Q", body, 6)
                self._other(channel, int(log), bytes(body[22:]))

    # -- chunks -----------------------------------------------------------------------------
    def _message_offsets(self, group: _Group, records: list[bytes]) -> dict[int, np.ndarray]:
        """Channel -> offsets of its message records in ``b"".join(records)`` (the group's
        chunks up to the first corrupt one), chunk by chunk in file order, from all the group's
        message indexes at once; a chunk without indexes (a writer that writes none, or cut off)
        is walked instead."""
        starts = np.cumsum([0] + [len(r) for r in records])  # each chunk's place in the block
        found: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}  # channel -> (chunk, offset)
        with_index = set(group.index_chunk) - group.unindexed
        for k, chunk in enumerate(records):
            if k not in with_index:
                for cid, offsets in self._walk(chunk, 0, len(chunk), messages=True).items():
                    found.setdefault(cid, []).append(
                        (np.full(len(offsets), k), offsets + starts[k])
                    )
        keep = [i for i, k in enumerate(group.index_chunk) if k < len(records) and k in with_index]
        if keep:
            # a message index body: u16 channel id, u32 byte length, then (u64 log time, u64
            # offset) entries
            bodies = [group.index_bodies[i] for i in keep]
            blob = np.frombuffer(b"".join(bodies), dtype=np.uint8)
            size = np.array([len(b) for b in bodies], dtype=np.int64)
            if np.any((size - 6) % 16):
                raise ValueError("message index length is not a whole number of entries")
            at, count = np.cumsum(size) - size, (size - 6) // 16
            index = np.repeat(np.arange(len(bodies)), count)
            entry = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
            chunk = np.array([group.index_chunk[i] for i in keep], dtype=np.int64)[index]
            offsets = _u64_at(blob, at[index] + 14 + 16 * entry).astype(np.int64) + starts[chunk]
            of_index = blob[at].astype(np.int64) | blob[at + 1].astype(np.int64) << 8
            channel = of_index[index]
            for cid in np.unique(of_index).tolist():
                mine = channel == cid
                found.setdefault(cid, []).append((chunk[mine], offsets[mine]))
        by_channel = {}
        for cid, parts in found.items():
            offsets = parts[0][1]
            if len(parts) > 1:
                chunk = np.concatenate([c for c, _ in parts])
                offsets = np.concatenate([o for _, o in parts])[np.argsort(chunk, kind="stable")]
            if len(offsets):  # an index may list no message at all
                by_channel[cid] = offsets
        return by_channel

    def _walk(
        self, records: bytes | memoryview, start: int, stop: int, messages: bool
    ) -> dict[int, np.ndarray]:
        """Read records in ``records[start:stop]`` one by one; returns message offsets by channel."""
        view = memoryview(records)
        found: dict[int, list[int]] = {}
        pos = start
        while pos + 9 <= stop:
            opcode = records[pos]
            (length,) = struct.unpack_from("<Q", view, pos + 1)
            if opcode == _OP_MESSAGE and messages:
                (cid,) = struct.unpack_from("<H", view, pos + 9)
                found.setdefault(cid, []).append(pos)
            elif opcode != _OP_MESSAGE:
                self._top_level(opcode, view[pos + 9 : pos + 9 + length])
            pos += 9 + length
        return {cid: np.array(offs, dtype=np.int64) for cid, offs in found.items()}

    def _decode(self, records: list[bytes], by_channel: dict[int, np.ndarray]) -> None:
        """Decode a group's chunks laid back to back: fixed-layout channels in bulk, the rest one
        by one."""
        if not records:
            return
        buf = np.frombuffer(b"".join(records), dtype=np.uint8)
        self._read_unindexed(buf, by_channel.values())
        for cid, offsets in by_channel.items():
            channel = self.channels.get(cid)
            if channel is None:
                continue
            if channel.topic in _FIXED_TOPICS:
                self._decode_fixed(channel.topic, buf, offsets)
                continue
            for off in offsets.tolist():
                _op, length, _cid, _seq, log = struct.unpack_from("<BQHIQ", buf, off)
                self._other(channel, log, buf[off + _MSG_PREFIX : off + 9 + length].tobytes())

    def _read_unindexed(self, buf: np.ndarray, indexed: Iterable[np.ndarray]) -> None:
        """Read the records between indexed messages (schemas, channels) of the queued chunks.

        The chunks lie back to back in ``buf`` and their records tile it, so every stretch not
        covered by an indexed message record holds whole records of other kinds.
        """
        offsets = np.sort(np.concatenate([np.zeros(0, np.int64), *indexed]))
        ends = offsets + 9 + _u64_at(buf, offsets + 1).astype(np.int64)
        starts = np.concatenate([[0], ends])
        stops = np.concatenate([offsets, [len(buf)]])
        for g in np.flatnonzero(starts != stops).tolist():
            self._walk(buf.data, int(starts[g]), int(stops[g]), messages=False)

    def _decode_fixed(self, topic: str, buf: np.ndarray, offsets: np.ndarray) -> None:
        """Decode all records of a fixed-layout topic at ``offsets`` of ``buf`` at once.

        The layout is set by the first record's ``frame_id`` length; every record is gathered as
        if it had that layout and then checked (record length, ``frame_id`` length, little-endian
        CDR). Records that fail the check take the reference path.
        """
        first = int(offsets[0]) + _MSG_PREFIX + 12
        common = int.from_bytes(buf[first : first + 4].tobytes(), "little")
        dtype = np.dtype(_MSG_PREFIX_DTYPE + _FIXED_TOPICS[topic](b"x" * max(common - 1, 0)).descr)
        inside = offsets + dtype.itemsize <= len(buf)
        rows = _gather(buf, offsets[inside], dtype.itemsize).view(dtype).reshape(-1)
        encap = rows["encapsulation"]
        fits = (
            (rows["length"] == dtype.itemsize - 9)
            & (rows["frame_id_length"] == common)
            & (encap[:, 0] == 0)
            & (encap[:, 1] == 1)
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
        for off in slow.tolist():
            head = buf[off : off + _MSG_PREFIX].tobytes()
            _op, length, cid, _seq, log = struct.unpack_from("<BQHIQ", head)
            data = buf[off + _MSG_PREFIX : off + 9 + length].tobytes()
            self._other(self.channels[cid], log, data)

    def _other(self, channel: _Channel, log_ns: int, data: bytes) -> None:
        if channel.topic in _FIXED_TOPICS:  # a record that does not fit the fixed layout
            self._decode_reference(channel, log_ns, data)
            return
        if channel.topic not in _READ_TOPICS:
            return  # a topic imulog does not use (a third party's camera, say)
        self.other.setdefault(channel.topic, []).append((log_ns, data))
        self.channels_by_topic[channel.topic] = channel

    channels_by_topic: dict[str, _Channel]

    def _decode_reference(self, channel: _Channel, log_ns: int, data: bytes) -> None:
        msg = channel.decode(data)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        fixed = self.fixed[channel.topic]
        fixed.stamp.append(np.array([stamp], dtype=np.int64))
        fixed.log.append(np.array([log_ns], dtype=np.int64))
        if channel.topic == topics.IMU:
            fixed.a.append(_vec(msg.linear_acceleration))
            fixed.b.append(_vec(msg.angular_velocity))
        else:
            fixed.a.append(_vec(msg.magnetic_field))


def _vec(v: Any) -> np.ndarray:
    return np.array([[v.x, v.y, v.z]], dtype=np.float64)


def _gather(buf: np.ndarray, offsets: np.ndarray, size: int) -> np.ndarray:
    """Rows ``buf[o : o + size]`` for every offset, as one contiguous (n, size) uint8 array."""
    if len(buf) < size:
        return np.zeros((0, size), dtype=np.uint8)
    windows = np.lib.stride_tricks.as_strided(
        buf, shape=(len(buf) - size + 1, size), strides=(1, 1)
    )
    return windows[offsets.astype(np.intp)]


def _u64_at(buf: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    return _gather(buf, offsets, 8).copy().view("<u8").reshape(-1)


def _sorted(stamp: np.ndarray, *columns: np.ndarray) -> tuple[np.ndarray, ...]:
    if len(stamp) > 1 and np.any(np.diff(stamp) < 0):
        order = np.argsort(stamp, kind="stable")
        return (stamp[order], *(c[order] for c in columns))
    return (stamp, *columns)


def _concat(parts: list[np.ndarray], shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(shape, dtype=dtype)


def read_session(
    path: str | Path, *, raw_bytes: bool = False, head_only: bool = False, require_imu: bool = True
) -> Session:
    """Read a session file into per-topic arrays (see :mod:`imulog.schemas.session`).

    A truncated file (a recorder killed mid-write) is read up to its last complete chunk and
    ``session.loss`` says what was lost. ``raw_bytes`` also decodes ``/imu/raw_bytes``.
    ``head_only`` reads only up to the first chunk with IMU frames: the metadata and the start,
    cheaply (``loss`` then says nothing about the rest of the file). Without ``require_imu`` a
    file with no ``/imu/data_raw`` frames (a recording made with the wrong ``--protocol`` keeps
    only its raw bytes) reads as a session with no IMU frames.

    Raises:
        SessionFileError: the file is missing, empty, not MCAP, or (with ``require_imu``) has no
            ``/imu/data_raw`` frames.
    """
    path = Path(path)
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as err:
        raise SessionFileError(path, f"cannot open: {err.strerror or err}") from err
    with f:
        size = path.stat().st_size
        if size == 0:
            raise SessionFileError(path, "empty file")
        reader = _SessionReader(path)
        reader.channels_by_topic = {}
        reader.head_only = head_only
        reader.group_chunks = 1 if head_only else reader.group_chunks
        reader.size = size
        try:
            reader.read(f, size)
        except (struct.error, UnicodeDecodeError, ValueError, IndexError) as err:
            raise SessionFileError(path, f"malformed MCAP record ({err})") from err
    return _assemble(reader, raw_bytes, require_imu)


def _assemble(reader: _SessionReader, raw_bytes: bool, require_imu: bool = True) -> Session:
    path = reader.path
    imu_channels = [c for c in reader.channels.values() if c.topic == topics.IMU]
    if not imu_channels and require_imu:
        extra = "" if reader.chunks else " and no complete chunk"
        raise SessionFileError(path, f"no {topics.IMU} topic{extra} (not an imulog session?)")
    imu_f = reader.fixed[topics.IMU]
    stamp, log, sf, gyro = _sorted(
        _concat(imu_f.stamp, (0,), np.int64), _concat(imu_f.log, (0,), np.int64),
        _concat(imu_f.a, (0, 3), np.float64), _concat(imu_f.b, (0, 3), np.float64),
    )  # fmt: skip
    if len(stamp) == 0 and require_imu:
        raise SessionFileError(
            path,
            f"no {topics.IMU} messages" + (f" ({reader.loss.describe()})" if reader.loss else ""),
        )
    mag_f = reader.fixed[topics.MAG]
    mstamp, mlog, field_ = _sorted(
        _concat(mag_f.stamp, (0,), np.int64), _concat(mag_f.log, (0,), np.int64),
        _concat(mag_f.a, (0, 3), np.float64),
    )  # fmt: skip
    session = Session(
        metadata=SessionMetadata.from_record(reader.metadata or {}),
        imu=ImuFrames(stamp, sf, gyro, log),
        mag=MagFrames(mstamp, field_, mlog),
        path=path,
        loss=reader.loss,
    )
    for topic, items in reader.other.items():
        if topic == topics.RAW_BYTES and not raw_bytes:
            continue
        channel = reader.channels_by_topic[topic]
        expected = topics.TOPIC_TYPES[topic]
        if channel.schema_name.replace("/msg/", "/") != expected.replace("/msg/", "/"):
            raise SessionFileError(
                path, f"{topic} has schema {channel.schema_name!r}, expected {expected}"
            )
        stamp, log, *values = _columns(channel, items)
        if topic in topics.SPEED_TOPICS:
            session.speed[topic] = SpeedReadings(stamp, *values, log)
        elif topic in topics.DISTANCE_TOPICS:
            session.distance[topic] = DistanceReadings(stamp, *values, log)
        elif topic == topics.EVENTS:
            session.events = Events(stamp, *values, log)
        else:
            session.raw_bytes = RawByteBlocks(stamp, values[0], list(values[1]), log)
    return session


def _columns(channel: _Channel, items: list[tuple[int, bytes]]) -> list[np.ndarray]:
    """``[stamp_ns, log_ns, *fields]`` of a low-rate topic's messages, sorted by stamp."""
    rows = [(*channel.fields(data), log) for log, data in items]
    order = np.argsort(np.array([r[0] for r in rows], dtype=np.int64), kind="stable")
    columns = [np.array([r[i] for r in rows], dtype=object)[order] for i in range(len(rows[0]))]
    stamp, *fields, log = columns
    return [stamp.astype(np.int64), log.astype(np.int64), *fields]
