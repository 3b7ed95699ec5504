"""Reading sessions: MCAP -> per-topic numpy arrays, fast, and safely from damaged files.

The file is walked record by record (no summary needed, so a file cut short by a crash reads up to
its last complete chunk). Chunks are taken in groups of about 2 MB decompressed: each chunk is
decompressed once and checked against its CRC, the message index records after the chunks locate
every message of a channel (all the group's indexes decoded at once), and the fixed-size IMU and
magnetometer records of the group are decoded with one numpy structured view. Records that do not
fit the fixed layout (a different ``frame_id`` length, big-endian CDR, ...) fall back to
``mcap_ros2``'s decoder, which is also the reference the fast path is tested against.

Damage. What a chunk holds is protected by its CRC; nothing else in an MCAP file is (message
indexes, record lengths, the records outside chunks). So:

- a chunk that does not decompress or match its size or CRC costs that chunk only: the walk goes
  on after it, or, when a record's length is damaged, from the next place where a plausible record
  starts (a forward scan over the bytes, vectorised); every region skipped is reported;
- a message index is a claim, checked in bulk against the chunk it indexes: each entry must land on
  a message record of the index's channel with the index's log time, inside its chunk, and the
  records the index lists must tile the chunk with the records it does not list (schemas,
  channels). A chunk whose indexes fail any check is read by walking its own records: the chunk
  wins, so a damaged index can lose nothing and invent nothing;
- message records outside chunks (no CRC) are used only in a file without chunks; a duplicated
  chunk, and duplicated messages, are dropped; a message that does not decode is dropped;
- when the summary is intact (its CRC matches), its statistics say how many messages each channel
  had: what could not be read is reported per topic.

Everything dropped is counted in :class:`~imulog.schemas.session.ReadLoss`. Memory: no buffer is
sized from a length the file declares unless the file can hold it (a zstd frame is decompressed in
pieces when it declares more than a plain ratio of its compressed size). Only regular files are
read: a FIFO or a device is refused before it is opened for reading, so a read never blocks.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import mmap
import os
import stat
import struct
import zlib
from collections import deque
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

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
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = (
    0x01,
    0x02,
    0x03,
    0x04,
    0x05,
    0x06,
)
_OP_MESSAGE_INDEX, _OP_METADATA, _OP_DATA_END = 0x07, 0x0C, 0x0F
_OP_STATISTICS, _OP_METADATA_INDEX = 0x0B, 0x0D
#: Opcodes of the MCAP records (1-15); anything else at a record boundary is damage.
_KNOWN = frozenset(range(0x01, 0x10))
_KNOWN_TABLE = np.zeros(256, dtype=bool)
_KNOWN_TABLE[list(_KNOWN)] = True
#: Bytes of a message record before its data: opcode, length, channel, sequence, log, publish time.
_MSG_PREFIX = 1 + 8 + 2 + 4 + 8 + 8
_MSG_PREFIX_DTYPE = [
    ("opcode", "u1"),
    ("length", "<u8"),
    ("channel", "<u2"),
    ("sequence", "<u4"),
    ("log_time", "<u8"),
    ("publish_time", "<u8"),
]
_PREFIX = np.dtype(_MSG_PREFIX_DTYPE)
_INT64_MAX = (1 << 63) - 1
#: Zeros after the chunks of a group, so that fixed-size reads near the end stay inside.
_PAD = bytes(64)
#: Decompressed bytes of a group of chunks, decoded together (bounds memory on long files; 2 MB
#: keeps a group in cache while it is decoded: 6 % faster than 8 MB without the thread).
_GROUP_BYTES = 2 * 1024 * 1024
#: At most this many chunks in a group (a group is one task for the unpacking thread).
_GROUP_CHUNKS = 64
#: Bytes of the mapped file walked before their pages are given back.
_RELEASE_BYTES = 16 * 1024 * 1024
#: zstd cannot expand a byte to more than this many (an RLE block: 4 bytes for 128 KiB): a chunk
#: that declares more is damaged.
_ZSTD_MAX_RATIO = 32768
#: A chunk declaring up to this ratio (plus 1 MiB) is decompressed in one call (the output buffer
#: is sized from the declared size); above it, in 1 MiB pieces, so memory follows what the data
#: really holds.
_ONE_SHOT_RATIO = 64
_PIECE = 1 << 20
#: Bytes scanned at a time when looking for the next record after damage.
_SCAN_WINDOW = 1 << 20
_FIXED_TOPICS = {topics.IMU: cdr.imu_dtype, topics.MAG: cdr.mag_dtype}
_EXPECTED_TYPES = {
    t: (topics.TOPIC_TYPES[t], topics.TOPIC_TYPES[t].replace("/msg/", "/")) for t in _FIXED_TOPICS
}
_COMPRESSIONS = ("zstd", "lz4", "")
_ZSTD_FRAME_MAGIC = b"\x28\xb5\x2f\xfd"


class _MalformedError(Exception):
    """A record whose fields do not fit its length (internal; the caller says where)."""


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

    def same(self, other: _Channel) -> bool:
        return (self.topic, self.schema_name, self.schema_data, self.encoding) == (
            other.topic,
            other.schema_name,
            other.schema_data,
            other.encoding,
        )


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
        return stamp, float(msg.speed), float(msg.resolution), str(msg.source)
    if name == "imulog_msgs/DistanceReading":
        return stamp, float(msg.distance), float(msg.resolution), str(msg.source)
    if name == "imulog_msgs/Event":
        return stamp, str(msg.kind), str(msg.label), str(msg.text)
    if name == "imulog_msgs/RawBytes":
        return stamp, str(msg.port), bytes(msg.data)
    raise ValueError(f"unexpected schema {schema_name!r}")


# ---- record fields -----------------------------------------------------------------------------
def _string(buf: Any, pos: int, end: int) -> tuple[str, int]:
    """A length-prefixed UTF-8 string at ``pos`` that must end by ``end``.

    Raises:
        _MalformedError: it runs past ``end`` or is not UTF-8.
    """
    if pos + 4 > end:
        raise _MalformedError("string length past the record")
    (n,) = struct.unpack_from("<I", buf, pos)
    if n > end - pos - 4:
        raise _MalformedError("string past the record")
    try:
        return bytes(buf[pos + 4 : pos + 4 + n]).decode(), pos + 4 + n
    except UnicodeDecodeError as err:
        raise _MalformedError("string is not UTF-8") from err


def _string_map(buf: Any, pos: int, end: int) -> tuple[dict[str, str], int]:
    if pos + 4 > end:
        raise _MalformedError("map length past the record")
    (n,) = struct.unpack_from("<I", buf, pos)
    stop = pos + 4 + n
    if stop > end:
        raise _MalformedError("map past the record")
    pos, out = pos + 4, {}
    while pos < stop:
        key, pos = _string(buf, pos, stop)
        out[key], pos = _string(buf, pos, stop)
    return out, stop


class _ChunkHead(NamedTuple):
    """The fields of a chunk record before its compressed records (file offsets)."""

    pos: int
    start_time: int
    end_time: int
    usize: int
    crc: int
    compression: str
    data_start: int
    data_end: int

    @property
    def key(self) -> tuple:
        """What identifies a chunk's content (a duplicated chunk has the same)."""
        return self[1:6] + (self.data_end - self.data_start,)


_CHUNK_FIXED = struct.Struct("<QQQII")
_ZSTD_CHUNK = struct.Struct("<QQQII4sQ")  # the same, then "zstd" and the compressed size


def _chunk_head(mm: Any, pos: int, end: int) -> _ChunkHead | None:
    """The chunk record at ``pos`` as its own fields describe it (its compressed records must end
    by ``end``), or None when they do not describe one."""
    body = pos + 9
    if body + _ZSTD_CHUNK.size <= end:  # the usual case, in one unpack
        start_time, end_time, usize, crc, n, name, clen = _ZSTD_CHUNK.unpack_from(mm, body)
        data_start = body + _ZSTD_CHUNK.size
        if n == 4 and name == b"zstd" and clen <= end - data_start:
            return _ChunkHead(
                pos, start_time, end_time, usize, crc, "zstd", data_start, data_start + clen
            )
    if body + _CHUNK_FIXED.size > end:
        return None
    start_time, end_time, usize, crc, n = _CHUNK_FIXED.unpack_from(mm, body)
    p = body + _CHUNK_FIXED.size
    if n > 16 or p + n + 8 > end:
        return None
    name = bytes(mm[p : p + n])
    if not name.isascii() or not (name.isalnum() or not name):
        return None
    (clen,) = struct.unpack_from("<Q", mm, p + n)
    data_start = p + n + 8
    if clen > end - data_start:
        return None
    return _ChunkHead(
        pos, start_time, end_time, usize, crc, name.decode(), data_start, data_start + clen
    )


def _body_fits(opcode: int, mm: Any, body: int, end: int) -> bool:
    """Whether the body ``[body, end)`` of a record is what its opcode says (for the records a
    data section holds; others only need a plausible length)."""
    try:
        if opcode == _OP_HEADER:
            _, p = _string(mm, body, end)
            _, p = _string(mm, p, end)
        elif opcode == _OP_SCHEMA:
            _, p = _string(mm, body + 2, end)
            _, p = _string(mm, p, end)
            if p + 4 > end:
                return False
            p += 4 + struct.unpack_from("<I", mm, p)[0]
        elif opcode == _OP_CHANNEL:
            _, p = _string(mm, body + 4, end)
            _, p = _string(mm, p, end)
            _, p = _string_map(mm, p, end)
        elif opcode == _OP_METADATA:
            _, p = _string(mm, body, end)
            _, p = _string_map(mm, p, end)
        elif opcode == _OP_MESSAGE_INDEX:
            if end - body < 6:
                return False
            p = body + 6 + struct.unpack_from("<I", mm, body + 2)[0]
            return p == end and (end - body - 6) % 16 == 0
        elif opcode == _OP_MESSAGE:
            return end - body >= 22
        elif opcode == _OP_DATA_END:
            return end - body == 4
        elif opcode == _OP_FOOTER:
            return end - body == 20
        else:
            return True
    except (_MalformedError, struct.error):
        return False
    return p == end


def _fits_at(mm: Any, pos: int, size: int) -> bool:
    """Whether a record could start at ``pos``: the end of the file, or a known opcode whose
    length fits in the file."""
    if pos == size:
        return True
    if pos + 9 > size or mm[pos] not in _KNOWN:
        return False
    return struct.unpack_from("<Q", mm, pos + 1)[0] <= size - pos - 9


class _InPlace(contextlib.AbstractContextManager):
    """An executor that runs each call at once, in this thread."""

    def submit(self, fn: Any, *args: Any) -> cf.Future:
        done: cf.Future = cf.Future()
        done.set_result(fn(*args))
        return done

    def __exit__(self, *exc: object) -> None:
        return None


class _CorruptChunkError(Exception):
    """A chunk that cannot be used; its message is the reason."""


def unpack_chunk(head: _ChunkHead, data: bytes, dctx: zstandard.ZstdDecompressor) -> bytes:
    """The records of a chunk, decompressed and checked against its size and CRC. The declared
    size sizes a buffer only when the compressed data could hold it; a zstd frame whose own header
    disagrees with the chunk's size is believed only if the CRC then matches.

    Raises:
        _CorruptChunkError: the data does not decompress, or does not match its size or CRC.
    """
    usize, clen = head.usize, len(data)
    compression = head.compression
    if compression not in _COMPRESSIONS and data[:4] == _ZSTD_FRAME_MAGIC:
        compression = "zstd"  # a damaged name on zstd data: the CRC decides
    if compression == "zstd":
        try:
            declared = zstandard.frame_content_size(data)
        except zstandard.ZstdError as err:
            raise _CorruptChunkError("corrupt chunk (zstd frame header)") from err
        if declared >= 0 and declared != usize:
            usize = declared  # one of the two sizes is damaged: the CRC will tell
        if usize > _ZSTD_MAX_RATIO * clen + 1024:
            raise _CorruptChunkError(
                f"corrupt chunk (declares {usize} bytes, more than {clen} compressed bytes hold)"
            )
        try:
            if declared >= 0 and usize <= _ONE_SHOT_RATIO * clen + _PIECE:
                records = dctx.decompress(data)
            else:
                records = _decompress_in_pieces(dctx, data, usize)
        except zstandard.ZstdError as err:
            raise _CorruptChunkError("corrupt chunk (zstd)") from err
    elif compression == "":
        records = bytes(data)
    elif compression == "lz4":
        records = _lz4(data, usize)
    else:
        raise _CorruptChunkError(f"unsupported chunk compression {compression!r}")
    if len(records) != usize or (head.crc and zlib.crc32(records) != head.crc):
        raise _CorruptChunkError("corrupt chunk (CRC mismatch)")
    if usize != head.usize and not head.crc:
        raise _CorruptChunkError("corrupt chunk (size mismatch, no CRC)")
    return records


def _decompress_in_pieces(dctx: zstandard.ZstdDecompressor, data: bytes, usize: int) -> bytes:
    """One zstd frame, decompressed 1 MiB at a time, stopping past ``usize`` bytes."""
    out = bytearray()
    with dctx.stream_reader(data) as reader:
        while len(out) <= usize:
            piece = reader.read(_PIECE)
            if not piece:
                break
            out += piece
    return bytes(out)


def _lz4(data: bytes, usize: int) -> bytes:
    try:
        import lz4.frame
    except ImportError as err:
        raise _CorruptChunkError("lz4 chunk, and the lz4 package is not installed") from err
    try:
        d = lz4.frame.LZ4FrameDecompressor()
        out = d.decompress(bytes(data), max_length=usize + 1)
    except RuntimeError as err:
        raise _CorruptChunkError("corrupt chunk (lz4)") from err
    return out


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

    heads: list[_ChunkHead] = field(default_factory=list)
    ends: list[int] = field(default_factory=list)  # file offset just past each chunk record
    data: list[bytes] = field(default_factory=list)  # each chunk's compressed records
    index_bodies: list[bytes] = field(default_factory=list)  # message index record bodies
    index_chunk: list[int] = field(default_factory=list)  # the chunk each index belongs to
    unindexed: set[int] = field(default_factory=set)  # chunks whose indexes were cut off
    usize: int = 0  # decompressed bytes of the chunks

    def __len__(self) -> int:
        return len(self.heads)

    def add_chunk(self, head: _ChunkHead, end: int, data: bytes) -> None:
        self.heads.append(head)
        self.ends.append(end)
        self.data.append(data)
        self.usize += min(head.usize, _GROUP_BYTES)

    def add_index(self, body: bytes) -> None:
        self.index_bodies.append(body)
        self.index_chunk.append(len(self.heads) - 1)


class _Report:
    """What the read skipped, dropped and repaired (becomes :class:`ReadLoss`)."""

    def __init__(self) -> None:
        self.regions: list[tuple[int, int, str]] = []
        self.dropped: collections.Counter[str] = collections.Counter()
        self.missing: dict[str, int] = {}
        self.notes: collections.Counter[str] = collections.Counter()

    def region(self, start: int, stop: int, reason: str) -> None:
        if (
            self.regions
            and self.regions[-1][0] + self.regions[-1][1] == start
            and self.regions[-1][2] == reason
        ):
            offset, n, _ = self.regions.pop()
            start = offset
        self.regions.append((start, stop - start, reason))

    def loss(self, chunks: int, size: int) -> ReadLoss | None:
        if not (self.regions or self.dropped or self.missing or self.notes):
            return None
        regions = sorted(self.regions)
        first = regions[0] if regions else (size, 0, "")
        return ReadLoss(
            offset=first[0],
            lost_bytes=sum(n for _, n, _ in regions),
            complete_chunks=chunks,
            reason=first[2],
            regions=regions,
            dropped=dict(self.dropped),
            missing=self.missing,
            notes=[f"{n} x {text}" if n > 1 else text for text, n in self.notes.items()],
        )


class _SessionReader:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, _Channel] = {}
        self.channels_by_topic: dict[str, _Channel] = {}
        self.metadata: dict[str, str] | None = None
        self.fixed: dict[str, _Fixed] = {t: _Fixed() for t in _FIXED_TOPICS}
        self.other: dict[str, list[tuple[int, bytes]]] = {}  # topic -> (log_ns, data)
        self.loose: list[tuple[int, int, bytes]] = []  # messages outside chunks: (cid, log, data)
        self.counts: collections.Counter[int] = collections.Counter()  # messages per channel
        self.chunks = 0
        self.chunks_seen = 0
        self.seen_chunks: set[tuple] = set()
        self.report = _Report()
        self.decompressor = zstandard.ZstdDecompressor()
        self.head_only = False  # stop after the first chunk with IMU frames
        self.threads = True  # unpack chunks on a worker thread
        self.group_chunks = _GROUP_CHUNKS
        self.size = 0
        self.data_end: int | None = None  # offset just past the DataEnd record
        self.spare: dict[int, _Channel] = {}  # channels defined in the summary
        self.metadata_length = -1  # bytes of the imulog.session record read (opcode and length too)

    # -- top level --------------------------------------------------------------------------
    def read(self, fd: int, size: int) -> None:
        # Mapped, not read: no copy of each record; pages already decoded are handed back to
        # the OS as the walk goes on, so a long file does not stay resident.
        with mmap.mmap(fd, size, access=mmap.ACCESS_READ) as mm:
            start = self._check_magic(mm, size)
            if not self.head_only:
                self.spare = self._summary_channels(mm, size)
            self._walk_file(mm, size, start)
            if self.data_end is not None:
                self._check_summary(mm, size, self.data_end)

    def _summary_channels(self, mm: mmap.mmap, size: int) -> dict[int, _Channel]:
        """The channels the file's summary defines, when its footer is intact and its CRC
        matches: they stand in for a channel whose record was in a chunk that is lost."""
        footer = size - len(MAGIC) - 9 - 20
        if footer < len(MAGIC) or mm[size - len(MAGIC) : size] != MAGIC or mm[footer] != _OP_FOOTER:
            return {}
        start, _offsets, crc = struct.unpack_from("<QQI", mm, footer + 9)
        if (
            not crc
            or not len(MAGIC) <= start < footer
            or zlib.crc32(mm[start : footer + 9 + 16]) != crc
        ):
            return {}
        scratch = _SessionReader(self.path)
        pos = start
        while pos + 9 <= footer:
            opcode, length = struct.unpack_from("<BQ", mm, pos)
            end = pos + 9 + length
            if end > footer:
                break
            if opcode in (_OP_SCHEMA, _OP_CHANNEL):
                with contextlib.suppress(_MalformedError, struct.error):
                    scratch._record(opcode, mm, pos + 9, end, in_chunk=True)
            pos = end
        return scratch.channels

    def _channel(self, cid: int) -> _Channel | None:
        """The channel ``cid``: as the data defines it, else as the summary does."""
        channel = self.channels.get(cid)
        if channel is None and cid in self.spare:
            channel = self.channels[cid] = self.spare[cid]
            self.report.notes["a channel whose record was lost was taken from the summary"] += 1
        return channel

    def _check_magic(self, mm: mmap.mmap, size: int) -> int:
        """Where the records start; a damaged magic is reported when a header record follows.

        Raises:
            SessionFileError: the file does not start like an MCAP file.
        """
        head = mm[: len(MAGIC)]
        if head == MAGIC:
            return len(MAGIC)
        close = (
            len(head) == len(MAGIC) and sum(a != b for a, b in zip(head, MAGIC, strict=True)) <= 2
        )
        if close and _fits_at(mm, 8, size) and mm[8] == _OP_HEADER:
            (length,) = struct.unpack_from("<Q", mm, 9)
            if _body_fits(_OP_HEADER, mm, 17, 17 + length):
                self.report.region(0, len(MAGIC), "damaged magic bytes")
                return len(MAGIC)
        raise SessionFileError(self.path, "not an MCAP file (bad magic bytes)")

    def _walk_file(self, mm: mmap.mmap, size: int, pos: int) -> None:
        """Walk the records; chunks are decompressed and checked in groups on a worker thread
        (zstd and CRC32 release the GIL) while this thread walks on, then decoded in file order."""
        released = 0
        group = _Group()
        in_index = False  # the last records read were a chunk and its message indexes
        header = struct.Struct("<BQ")
        threaded = self.threads and not self.head_only
        with cf.ThreadPoolExecutor(max_workers=1) if threaded else _InPlace() as worker:
            queued: deque[tuple[_Group, cf.Future]] = deque()
            while True:
                if pos >= size:
                    self.report.region(size, size, "no footer: the recording did not finish")
                    break
                if pos + 9 > size:
                    self._skip(mm, pos, size, "incomplete record header", resync=False)
                    break
                opcode, length = header.unpack_from(mm, pos)
                end = pos + 9 + length
                head = None
                if opcode == _OP_CHUNK or opcode not in _KNOWN or end > size:
                    head, end = self._chunk_at(mm, pos, end, size)
                    if head is None:
                        reason = (
                            f"not an MCAP record (opcode 0x{opcode:02x})"
                            if opcode not in _KNOWN
                            else "incomplete record (the chunk in progress when it stopped)"
                            if end > size
                            else "malformed chunk record"
                        )
                        nxt = self._skip(mm, pos, size, reason)
                        if in_index and len(group):  # its indexes may be cut: walk it instead
                            group.unindexed.add(len(group) - 1)
                        in_index = False
                        if nxt is None:
                            break
                        pos = nxt
                        continue
                if head is None and opcode == _OP_MESSAGE_INDEX:
                    if in_index:
                        group.add_index(mm[pos + 9 : end])
                    pos = end
                    continue
                in_index = False
                if len(group) >= self.group_chunks or group.usize >= _GROUP_BYTES:
                    queued.append((group, worker.submit(self._unpack_group, group)))
                    group = _Group()
                    if len(queued) > 1:
                        self._take(*queued.popleft())
                    if self.head_only and self._has_imu():
                        return
                if head is not None:
                    self.chunks_seen += 1
                    if head.key in self.seen_chunks:
                        self.report.notes["a duplicated chunk was skipped"] += 1
                    else:
                        self.seen_chunks.add(head.key)
                        group.add_chunk(head, end, mm[head.data_start : head.data_end])
                        in_index = True
                elif opcode in (_OP_DATA_END, _OP_FOOTER):
                    self.data_end = end if opcode == _OP_DATA_END else pos
                    break
                else:
                    self._top_level(opcode, mm, pos + 9, end)
                pos = end
                if pos - released >= _RELEASE_BYTES:
                    stop = pos - pos % mmap.PAGESIZE
                    mm.madvise(mmap.MADV_DONTNEED, released, stop - released)
                    released = stop
            if in_index and len(group):  # cut inside the last chunk's indexes: walk it instead
                group.unindexed.add(len(group) - 1)
            if len(group):
                queued.append((group, worker.submit(self._unpack_group, group)))
            while queued:
                self._take(*queued.popleft())
        self._take_loose()

    def _chunk_at(
        self, mm: mmap.mmap, pos: int, end: int, size: int
    ) -> tuple[_ChunkHead | None, int]:
        """The chunk record at ``pos`` (the record's length says it ends at ``end``) and where it
        really ends. A chunk's own fields say where its data ends: when that and the record length
        disagree, the one followed by a plausible record wins (a damaged length is repaired). A
        record with a damaged opcode whose body is a chunk is read as one. Not a chunk: None."""
        head = _chunk_head(mm, pos, size)
        if head is None:
            return None, end
        own = head.data_end
        outer_ok = end <= size and mm[pos] == _OP_CHUNK and _fits_at(mm, end, size)
        if own == end and (mm[pos] == _OP_CHUNK or _fits_at(mm, end, size)):
            if mm[pos] != _OP_CHUNK:
                self.report.notes["a chunk record with a damaged opcode was read"] += 1
            return head, end
        if outer_ok and end > head.data_start:
            self.report.notes["a chunk's compressed size was repaired from its record length"] += 1
            return head._replace(data_end=end), end
        if _fits_at(mm, own, size):
            self.report.notes["a chunk record's length was repaired from its own fields"] += 1
            return head, own
        return None, end

    def _skip(
        self, mm: mmap.mmap, pos: int, size: int, reason: str, resync: bool = True
    ) -> int | None:
        """Report the bytes from ``pos`` to the next plausible record (or to the end) as lost;
        return where the walk goes on (None: nowhere)."""
        nxt = self._resync(mm, pos + 1, size) if resync else None
        self.report.region(pos, size if nxt is None else nxt, reason)
        return nxt

    def _resync(self, mm: mmap.mmap, start: int, size: int) -> int | None:
        """The first offset at or after ``start`` where a record plausibly starts: a known opcode
        with a length that fits, its body what the opcode says (a chunk: its own fields agree
        with the length), followed by the end of the file or another such header. Candidates are
        found a window at a time with numpy; only those are looked at one by one."""
        p = start
        while p + 9 <= size:
            stop = min(p + _SCAN_WINDOW, size - 8)
            window = np.frombuffer(mm[p : stop + 8], dtype=np.uint8)
            cand = np.flatnonzero(_KNOWN_TABLE[window[: stop - p]])
            if len(cand):
                lengths = _u64_at(window, cand + 1)
                room = (size - p - 9 - cand).astype(np.uint64)
                cand = cand[lengths <= room]
                for c in cand.tolist():
                    q = p + c
                    opcode = mm[q]
                    (length,) = struct.unpack_from("<Q", mm, q + 1)
                    end = q + 9 + length
                    if not _fits_at(mm, end, size):
                        continue
                    if opcode == _OP_CHUNK:
                        head = _chunk_head(mm, q, size)
                        if head is not None and head.data_end == end:
                            return q
                    elif _body_fits(opcode, mm, q + 9, end):
                        return q
            p = stop
        return None

    def _unpack_group(self, group: _Group) -> list[bytes | str]:
        """Decompressed and CRC-checked records of each chunk, or why it is corrupt (runs on the
        worker thread)."""
        out: list[bytes | str] = []
        for head, data in zip(group.heads, group.data, strict=True):
            try:
                out.append(unpack_chunk(head, data, self.decompressor))
            except _CorruptChunkError as err:
                out.append(str(err))
            except MemoryError:
                out.append("corrupt chunk (too large to decompress)")
        return out

    def _take(self, group: _Group, done: cf.Future) -> None:
        """Decode the unpacked chunks of ``group``, in file order; a corrupt chunk is reported and
        costs that chunk only."""
        records: list[bytes] = []
        usable: list[bool] = []
        for head, end, unpacked in zip(group.heads, group.ends, done.result(), strict=True):
            if isinstance(unpacked, str):
                self.report.region(head.pos, end, unpacked)
                records.append(b"")
                usable.append(False)
            else:
                records.append(unpacked)
                usable.append(True)
        self.chunks += sum(usable)
        if any(usable):
            buf, offsets = self._message_offsets(group, records, np.array(usable))
            self._decode(buf, offsets)

    def _has_imu(self) -> bool:
        """True once some IMU frames are decoded (for ``head_only``)."""
        return any(len(a) for a in self.fixed[topics.IMU].stamp)

    def _top_level(self, opcode: int, mm: Any, body: int, end: int) -> None:
        """Schema, channel, metadata and (unchunked) message records outside chunks."""
        try:
            self._record(opcode, mm, body, end, in_chunk=False)
        except (_MalformedError, struct.error):
            names = {
                _OP_SCHEMA: "schema",
                _OP_CHANNEL: "channel",
                _OP_METADATA: "metadata",
                _OP_MESSAGE: "message",
            }
            if opcode in names:
                self.report.region(body - 9, end, f"malformed {names[opcode]} record")

    def _record(self, opcode: int, buf: Any, body: int, end: int, in_chunk: bool) -> None:
        """A schema, channel, metadata or message record of ``buf[body:end]``.

        Raises:
            _MalformedError, struct.error: its fields do not fit its length.
            SessionFileError: an IMU or magnetometer channel with another type's schema.
        """
        if opcode == _OP_SCHEMA:
            (sid,) = struct.unpack_from("<H", buf, body)
            name, p = _string(buf, body + 2, end)
            encoding, p = _string(buf, p, end)
            if p + 4 > end:
                raise _MalformedError("schema data length")
            (n,) = struct.unpack_from("<I", buf, p)
            if p + 4 + n != end:
                raise _MalformedError("schema data")
            schema = (name, encoding, bytes(buf[p + 4 : p + 4 + n]))
            if self.schemas.setdefault(sid, schema) != schema:
                self.report.notes["a second, different schema record for one id was ignored"] += 1
        elif opcode == _OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", buf, body)
            topic, p = _string(buf, body + 4, end)
            encoding, p = _string(buf, p, end)
            _, p = _string_map(buf, p, end)
            if p != end:
                raise _MalformedError("channel record length")
            name, _enc, data = self.schemas.get(sid, ("", "", b""))
            channel = _Channel(cid, topic, name, data, encoding)
            known = self.channels.get(cid)
            if known is not None:
                if not known.same(channel):
                    self.report.notes[
                        "a second, different channel record for one id was ignored"
                    ] += 1
                return
            expected = _EXPECTED_TYPES.get(topic)
            if expected and name not in expected:
                raise SessionFileError(
                    self.path, f"{topic} has schema {name!r}, expected {expected[0]}"
                )
            self.channels[cid] = channel
        elif opcode == _OP_METADATA:
            name, p = _string(buf, body, end)
            record, p = _string_map(buf, p, end)
            if p != end:
                raise _MalformedError("metadata record length")
            if name == topics.METADATA_NAME:
                if self.metadata is not None and self.metadata != record:
                    self.report.notes["a second, different imulog.session record was ignored"] += 1
                elif self.metadata is None:
                    self.metadata = record
                    self.metadata_length = end - body + 9  # as a metadata index counts it
        elif opcode == _OP_MESSAGE and not in_chunk:
            if end - body < 22:
                raise _MalformedError("message record")
            cid, _seq, log = struct.unpack_from("<HIQ", buf, body)
            self.loose.append((cid, log, bytes(buf[body + 22 : end])))

    def _take_loose(self) -> None:
        """Messages outside chunks: used in a file without chunks (they have no CRC: in a file
        with chunks they can only be damage, and are dropped)."""
        if not self.loose:
            return
        if self.chunks_seen:
            self.report.dropped["message records outside chunks (no CRC) in a chunked file"] += len(
                self.loose
            )
            return
        for cid, log, data in self.loose:
            channel = self._channel(cid)
            if channel is None:
                self.report.dropped["messages on a channel with no channel record"] += 1
                continue
            self.counts[cid] += 1
            self._other(channel, log, data)

    # -- chunks -----------------------------------------------------------------------------
    def _message_offsets(
        self, group: _Group, records: list[bytes], usable: np.ndarray
    ) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        """The chunks laid back to back (``b"".join(records)``, zero-padded), and channel ->
        offsets of its message records there, in file order. The group's message indexes are decoded and checked at once (see the module
        docstring); a chunk without indexes, or whose indexes fail a check, is walked instead."""
        lens = np.array([len(r) for r in records], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(lens)])
        n_chunks = len(records)
        buf = np.frombuffer(b"".join([*records, _PAD]), dtype=np.uint8)
        walk = usable.copy()  # chunks to walk: start with all, take off those the indexes cover
        found: dict[int, list[np.ndarray]] = {}  # channel -> offsets, in file order
        if group.index_chunk:
            bodies = group.index_bodies
            index_chunk = np.array(group.index_chunk, dtype=np.int64)
            size = np.array([len(b) for b in bodies], dtype=np.int64)
            blob = np.frombuffer(b"".join([*bodies, _PAD]), dtype=np.uint8)
            at = np.cumsum(size) - size
            covered = np.zeros(n_chunks, dtype=bool)
            covered[index_chunk] = True
            covered[list(group.unindexed)] = False
            bad = np.zeros(n_chunks, dtype=bool)
            whole = (size >= 6) & ((size - 6) % 16 == 0) & (_u32_at(blob, at + 2) == size - 6)
            if not whole.all():  # a body that is not (channel, length, entries): its chunk walks
                bad[index_chunk[~whole]] = True
                keep_b = np.flatnonzero(whole)
                bodies = [bodies[i] for i in keep_b.tolist()]
                index_chunk, size = index_chunk[keep_b], size[keep_b]
                blob = np.frombuffer(b"".join([*bodies, _PAD]), dtype=np.uint8)
                at = np.cumsum(size) - size
            # (log time, offset) pairs: every body's bytes after its 6-byte header
            body_channel = blob[at].astype(np.int64) | blob[at + 1].astype(np.int64) << 8
            entry_bytes = np.ones(len(blob) - len(_PAD), dtype=bool)
            entry_bytes[(at[:, None] + np.arange(6)).ravel()] = False
            pairs = blob[: len(entry_bytes)][entry_bytes].view("<u8").reshape(-1, 2)
            count = (size - 6) // 16
            chunk = np.repeat(index_chunk, count)
            channel = np.repeat(body_channel, count)
            log, rel = pairs[:, 0], pairs[:, 1]
            # each entry must land on a message record of its channel, with its log time, that
            # ends inside its chunk
            room = lens[chunk] - _MSG_PREFIX
            inside = (room >= 0) & (rel <= np.maximum(room, 0).astype(np.uint64)) & usable[chunk]
            offsets = np.where(inside, rel, 0).astype(np.int64) + starts[chunk]
            prefix = _rows(buf, offsets, _PREFIX)
            length = prefix["length"]
            lands = (
                inside
                & (prefix["opcode"] == _OP_MESSAGE)
                & (prefix["channel"] == channel)
                & (prefix["log_time"] == log)
                & (length >= 22)
                & (length <= (starts[chunk + 1] - offsets - 9).astype(np.uint64))
            )
            bad[chunk[~lands]] = True
            # ... and the records the indexes list must not overlap
            ends = offsets + 9 + np.where(lands, length, 0).astype(np.int64)
            order = np.argsort(offsets, kind="stable")
            o, e, k = offsets[order], ends[order], chunk[order]
            same = k[1:] == k[:-1]
            bad[k[1:][same & (e[:-1] > o[1:])]] = True
            bad &= covered & usable
            walk = usable & (~covered | bad)
            listed = ~walk[k]
            o, e, k = o[listed], e[listed], k[listed]
            # what lies between the listed records (schemas, channels, messages an index left
            # out) is walked; it must tile the gap exactly, or the chunk is walked whole
            first = np.r_[True, k[1:] != k[:-1]]
            last = np.r_[k[1:] != k[:-1], True]
            empty = usable & covered & ~walk
            empty[k] = False  # chunks whose indexes list nothing: one gap, the whole chunk
            g_start = np.concatenate(
                [np.where(first, starts[k], np.r_[0, e[:-1]]), e[last], starts[:-1][empty]]
            )
            g_stop = np.concatenate([o, starts[k[last] + 1], starts[1:][empty]])
            g_chunk = np.concatenate([k, k[last], np.flatnonzero(empty)])
            # the gaps and the chunks to walk whole, in file order: a schema record must be
            # read before the channel record after it, even across a chunk boundary
            gaps = np.flatnonzero(g_start != g_stop)
            todo = [(int(g_start[g]), int(g_stop[g]), int(g_chunk[g])) for g in gaps.tolist()]
        else:
            todo = []
        todo += [(int(starts[kk]), int(starts[kk + 1]), kk) for kk in np.flatnonzero(walk).tolist()]
        todo.sort()
        extra: dict[int, list[tuple[int, int]]] = {}  # chunk -> (channel, offset) in gaps
        whole: dict[int, list[tuple[int, int]]] = {}  # chunk -> (channel, offset), walked whole
        for start, stop, kk in todo:
            if kk in whole:
                continue
            if not walk[kk]:
                got = self._walk(buf, start, stop)
                if got is not None:
                    if got:
                        extra.setdefault(kk, []).extend(got)
                    continue
                walk[kk] = True  # the gap is not whole records: walk the chunk itself
            whole[kk] = self._walk(buf, int(starts[kk]), int(starts[kk + 1]), partial=True) or []
        if group.index_chunk:
            keep = ~walk[chunk] & lands
            for cid in sorted(set(body_channel.tolist())):
                mine = keep & (channel == cid)
                if mine.any():
                    found.setdefault(cid, []).append(offsets[mine])
            if any(not walk[kk] for kk in extra):
                self.report.notes["a message index left out messages its chunk holds"] += 1
            if bad.any():
                self.report.notes[
                    "a message index disagreed with its chunk (the chunk's own records were read)"
                ] += int(bad.sum())
        kept = [got for kk, got in extra.items() if not walk[kk]]
        for got in [*kept, *whole.values()]:
            for cid, off in got:
                found.setdefault(cid, []).append(np.array([off], dtype=np.int64))
        by_channel = {}
        for cid, parts in found.items():
            offsets = parts[0]
            if len(parts) > 1:
                offsets = np.sort(np.concatenate(parts))
            if len(offsets):
                by_channel[cid] = offsets.astype(np.int64)
                self.counts[cid] += len(offsets)
        return buf, by_channel

    def _walk(
        self, buf: np.ndarray, start: int, stop: int, partial: bool = False
    ) -> list[tuple[int, int]] | None:
        """Read the records of ``buf[start:stop]`` (inside a chunk) one by one: schemas and
        channels are registered; returns ``(channel, offset)`` of the message records. When the
        records do not tile the range: None, or with ``partial`` the messages before the fault
        (the rest is reported lost)."""
        view = buf.data
        found: list[tuple[int, int]] = []
        pos = start
        while pos < stop:
            if pos + 9 > stop:
                break
            opcode = int(buf[pos])
            (length,) = struct.unpack_from("<Q", view, pos + 1)
            end = pos + 9 + length
            if end > stop:
                break
            if opcode == _OP_MESSAGE:
                if length < 22:
                    break
                (cid,) = struct.unpack_from("<H", view, pos + 9)
                found.append((cid, pos))
            elif opcode in (_OP_SCHEMA, _OP_CHANNEL):
                try:
                    self._record(opcode, view, pos + 9, end, in_chunk=True)
                except (_MalformedError, struct.error):
                    break
            elif opcode not in _KNOWN:
                break
            pos = end
        else:
            return found
        if not partial:
            return None
        self.report.region(pos, stop, "malformed records inside a chunk")
        return found

    def _decode(self, buf: np.ndarray, by_channel: dict[int, np.ndarray]) -> None:
        """Decode a group's chunks laid back to back in ``buf``: fixed-layout channels in bulk,
        the rest one by one."""
        for cid, offsets in by_channel.items():
            channel = self._channel(cid)
            if channel is None:
                self.report.dropped["messages on a channel with no channel record"] += len(offsets)
                continue
            if channel.topic in _FIXED_TOPICS:
                self._decode_fixed(channel, buf, offsets)
                continue
            if channel.topic not in _READ_TOPICS:
                continue  # a topic imulog does not use (a third party's camera, say)
            for off in offsets.tolist():
                _op, length, _cid, _seq, log = struct.unpack_from("<BQHIQ", buf, off)
                self._other(channel, log, buf[off + _MSG_PREFIX : off + 9 + length].tobytes())

    def _decode_fixed(self, channel: _Channel, buf: np.ndarray, offsets: np.ndarray) -> None:
        """Decode all records of a fixed-layout topic at ``offsets`` of ``buf`` at once.

        The layout is set by the first record's ``frame_id`` length (when its record length
        agrees); every record is gathered as if it had that layout and then checked (record
        length, ``frame_id`` length, little-endian CDR, a log time that fits int64). Records that
        fail the check take the reference path.
        """
        topic = channel.topic
        layout = _FIXED_TOPICS[topic]
        record_length = int(_u64_at(buf, offsets[:1] + 1)[0])
        fid = _u32_at(buf, np.minimum(offsets[:64] + _MSG_PREFIX + 12, len(buf) - 4))
        common = 0  # no layout fits: every record takes the reference path
        for candidate in dict.fromkeys(fid.tolist()):
            if 1 <= candidate <= 256 and (
                _MSG_PREFIX - 9 + layout(b"x" * (candidate - 1)).itemsize == record_length
            ):
                common = candidate
                break
        dtype = np.dtype(_MSG_PREFIX_DTYPE + layout(b"x" * max(common - 1, 0)).descr)
        inside = offsets + dtype.itemsize <= len(buf)
        rows = _rows(buf, offsets[inside], dtype)
        encap = rows["encapsulation"]
        fits = (
            (rows["length"] == dtype.itemsize - 9)
            & (rows["frame_id_length"] == common)
            & (encap[:, 0] == 0)
            & (encap[:, 1] == 1)
            & (rows["log_time"] <= _INT64_MAX)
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
            _op, length, _cid, _seq, log = struct.unpack_from("<BQHIQ", buf, off)
            self._decode_reference(
                channel, log, buf[off + _MSG_PREFIX : off + 9 + length].tobytes()
            )

    def _other(self, channel: _Channel, log_ns: int, data: bytes) -> None:
        if log_ns > _INT64_MAX:
            self.report.dropped[f"{channel.topic} messages with a log time beyond int64"] += 1
            return
        if channel.topic in _FIXED_TOPICS:  # a record that does not fit the fixed layout
            self._decode_reference(channel, log_ns, data)
            return
        if channel.topic not in _READ_TOPICS:
            return  # a topic imulog does not use (a third party's camera, say)
        self.other.setdefault(channel.topic, []).append((log_ns, data))
        self.channels_by_topic.setdefault(channel.topic, channel)

    def _decode_reference(self, channel: _Channel, log_ns: int, data: bytes) -> None:
        if log_ns > _INT64_MAX:
            self.report.dropped[f"{channel.topic} messages with a log time beyond int64"] += 1
            return
        try:
            msg = channel.decode(data)
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            a = _vec(msg.magnetic_field if channel.topic == topics.MAG else msg.linear_acceleration)
            b = _vec(msg.angular_velocity) if channel.topic == topics.IMU else None
            if not -(1 << 63) <= stamp <= _INT64_MAX:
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

    # -- the summary ------------------------------------------------------------------------
    def _check_summary(self, mm: mmap.mmap, size: int, start: int) -> None:
        """After the data: the summary records up to the footer, and the magic. Reports bytes
        after the file's end; when the summary's CRC matches, compares its message counts with
        what was read (what is missing is reported per topic)."""
        pos, footer, stats = start, None, None
        indexes: list[tuple[int, int]] = []  # metadata index record bodies
        cut = True  # the summary runs past the end of the file (rather than into garbage)
        while pos + 9 <= size:
            opcode, length = struct.unpack_from("<BQ", mm, pos)
            if opcode not in _KNOWN:
                cut = False
                break
            if length > size - pos - 9:
                break
            if opcode == _OP_FOOTER and length == 20:
                footer = pos
                break
            if opcode == _OP_STATISTICS:
                stats = (pos + 9, pos + 9 + length)
            elif opcode == _OP_METADATA_INDEX:
                indexes.append((pos + 9, pos + 9 + length))
            pos += 9 + length
        end = None if footer is None else footer + 9 + 20 + len(MAGIC)
        if end is None or end > size:
            if cut:
                self.report.region(size, size, "summary or footer cut off; data complete")
            else:
                self.report.notes["summary damaged; data complete"] += 1
            return
        if mm[end - len(MAGIC) : end] != MAGIC:
            self.report.notes["footer damaged; data complete"] += 1
            return
        if end < size:
            self.report.region(end, size, "bytes after the end of the MCAP file")
        (crc,) = struct.unpack_from("<I", mm, footer + 9 + 16)
        if stats is None or not crc or zlib.crc32(mm[start : footer + 9 + 16]) != crc:
            return
        for body, stop in indexes:  # a metadata record the summary lists but the data lacks
            with contextlib.suppress(_MalformedError, struct.error):
                (length,) = struct.unpack_from("<Q", mm, body + 8)
                name, _ = _string(mm, body + 16, stop)
                if name == topics.METADATA_NAME and (
                    self.metadata is None or self.metadata_length != length
                ):
                    self.report.dropped["imulog.session metadata record (lost or damaged)"] += 1
        try:
            counts = _channel_counts(mm, *stats)
        except (_MalformedError, struct.error):
            return
        missing: collections.Counter[str] = collections.Counter()
        for cid, n in counts.items():
            short = n - self.counts.get(cid, 0)
            channel = self.channels.get(cid)
            if short > 0 and channel is not None:
                missing[channel.topic] += short
        if missing:
            self.report.missing = dict(missing)


def _channel_counts(mm: Any, body: int, end: int) -> dict[int, int]:
    """Channel id -> message count of a Statistics record's body."""
    p = body + 8 + 2 + 4 + 4 + 4 + 4 + 8 + 8  # message, schema, channel, attachment, metadata,
    if p + 4 > end:  # chunk counts, message start and end times
        raise _MalformedError("statistics")
    (n,) = struct.unpack_from("<I", mm, p)
    if p + 4 + n > end or n % 10:
        raise _MalformedError("statistics counts")
    out = {}
    for q in range(p + 4, p + 4 + n, 10):
        cid, count = struct.unpack_from("<HQ", mm, q)
        out[cid] = count
    return out


def _vec(v: Any) -> np.ndarray:
    return np.array([[float(v.x), float(v.y), float(v.z)]], dtype=np.float64)


def _rows(buf: np.ndarray, offsets: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Structured rows of ``dtype`` at every offset of ``buf`` (each copied whole)."""
    n = len(buf) - dtype.itemsize + 1
    if n <= 0:
        return np.zeros(0, dtype=dtype)
    whole = np.ndarray(shape=(n,), dtype=f"V{dtype.itemsize}", buffer=buf, strides=(1,))
    return whole[offsets.astype(np.intp)].view(dtype)


def _u64_at(buf: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Little-endian uint64 at every offset of ``buf``."""
    return np.ndarray(shape=(len(buf) - 7,), dtype="<u8", buffer=buf, strides=(1,))[
        offsets.astype(np.intp)
    ]


def _u32_at(buf: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Little-endian uint32 at every offset of ``buf``, as int64."""
    view = np.ndarray(shape=(len(buf) - 3,), dtype="<u4", buffer=buf, strides=(1,))
    return view[offsets.astype(np.intp)].astype(np.int64)


def _sorted(stamp: np.ndarray, *columns: np.ndarray) -> tuple[np.ndarray, ...]:
    if len(stamp) > 1 and np.any(np.diff(stamp) < 0):
        order = np.argsort(stamp, kind="stable")
        return (stamp[order], *(c[order] for c in columns))
    return (stamp, *columns)


def _dedupe(
    report: _Report, topic: str, stamp: np.ndarray, *columns: np.ndarray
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


def _open_regular(path: Path) -> tuple[int, int]:
    """``(fd, size)`` of a regular file, opened without blocking (a FIFO or a device is refused
    before anything waits on it).

    Raises:
        SessionFileError: it cannot be opened, or is not a regular file.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as err:
        raise SessionFileError(path, f"cannot open: {err.strerror or err}") from err
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = (
                "a folder"
                if stat.S_ISDIR(st.st_mode)
                else "a FIFO"
                if stat.S_ISFIFO(st.st_mode)
                else "a device"
                if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                else "a socket"
                if stat.S_ISSOCK(st.st_mode)
                else "not a file"
            )
            raise SessionFileError(path, f"is {kind}, not a regular session file")
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd, st.st_size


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
    damaged one as far as its checks allow (see the module docstring), and ``session.loss`` says
    what was lost, dropped or repaired. ``raw_bytes`` also decodes ``/imu/raw_bytes``.
    ``head_only`` reads only up to the first chunk with IMU frames: the metadata and the start,
    cheaply (``loss`` then says nothing about the rest of the file). Without ``require_imu`` a
    file with no ``/imu/data_raw`` frames (a recording made with the wrong ``--protocol`` keeps
    only its raw bytes) reads as a session with no IMU frames. ``threads``: decompress and check
    the chunks on a second thread, overlapping with the walk (15 % faster on a free core); off in
    a process pool with one worker per core, where the thread only competes.

    Raises:
        SessionFileError: the file is missing, empty, not a regular file, not MCAP, or (with
            ``require_imu``) has no ``/imu/data_raw`` frames. Nothing else, whatever the bytes.
    """
    path = Path(path)
    fd, size = _open_regular(path)
    try:
        if size == 0:
            raise SessionFileError(path, "empty file")
        reader = _SessionReader(path)
        reader.head_only = head_only
        reader.threads = threads
        reader.group_chunks = 1 if head_only else reader.group_chunks
        reader.size = size
        try:
            reader.read(fd, size)
        except (struct.error, UnicodeDecodeError, ValueError, IndexError, OverflowError) as err:
            raise SessionFileError(path, f"malformed MCAP record ({err})") from err
        except MemoryError as err:
            raise SessionFileError(path, "malformed MCAP record (needs too much memory)") from err
        except OSError as err:
            raise SessionFileError(path, f"cannot read: {err.strerror or err}") from err
    finally:
        os.close(fd)
    return _assemble(reader, raw_bytes, require_imu)


def _assemble(reader: _SessionReader, raw_bytes: bool, require_imu: bool = True) -> Session:
    path = reader.path
    report = reader.report
    imu_channels = [
        c for c in (*reader.channels.values(), *reader.spare.values()) if c.topic == topics.IMU
    ]
    if not imu_channels and require_imu:
        extra = "" if reader.chunks else " and no complete chunk"
        loss = report.loss(reader.chunks, reader.size)
        lost = f" ({loss.describe()})" if loss is not None and loss.lost_bytes else ""
        raise SessionFileError(path, f"no {topics.IMU} topic{extra} (not an imulog session?){lost}")
    imu_f = reader.fixed[topics.IMU]
    stamp, log, sf, gyro = _dedupe(
        report,
        topics.IMU,
        *_sorted(
            _concat(imu_f.stamp, (0,), np.int64),
            _concat(imu_f.log, (0,), np.int64),
            _concat(imu_f.a, (0, 3), np.float64),
            _concat(imu_f.b, (0, 3), np.float64),
        ),
    )
    if len(stamp) == 0 and require_imu:
        loss = report.loss(reader.chunks, reader.size)
        raise SessionFileError(
            path, f"no {topics.IMU} messages" + (f" ({loss.describe()})" if loss else "")
        )
    mag_f = reader.fixed[topics.MAG]
    mstamp, mlog, field_ = _dedupe(
        report,
        topics.MAG,
        *_sorted(
            _concat(mag_f.stamp, (0,), np.int64),
            _concat(mag_f.log, (0,), np.int64),
            _concat(mag_f.a, (0, 3), np.float64),
        ),
    )
    session = Session(
        metadata=SessionMetadata.from_record(reader.metadata or {}),
        imu=ImuFrames(stamp, sf, gyro, log),
        mag=MagFrames(mstamp, field_, mlog),
        path=path,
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
        unique = list(dict.fromkeys(items))
        if len(unique) < len(items):
            report.dropped[f"duplicate {topic} messages"] += len(items) - len(unique)
        columns = _columns(channel, unique, report)
        if columns is None:
            continue
        stamp, log, *values = columns
        if topic in topics.SPEED_TOPICS:
            session.speed[topic] = SpeedReadings(stamp, *values, log)
        elif topic in topics.DISTANCE_TOPICS:
            session.distance[topic] = DistanceReadings(stamp, *values, log)
        elif topic == topics.EVENTS:
            session.events = Events(stamp, *values, log)
        else:
            session.raw_bytes = RawByteBlocks(stamp, values[0], list(values[1]), log)
    session.loss = report.loss(reader.chunks, reader.size)
    return session


def _columns(
    channel: _Channel, items: list[tuple[int, bytes]], report: _Report
) -> list[np.ndarray] | None:
    """``[stamp_ns, log_ns, *fields]`` of a low-rate topic's messages, sorted by stamp; messages
    that do not decode are dropped and counted (None when none is left)."""
    rows = []
    for log, data in items:
        try:
            decoded = channel.fields(data)
            if not -(1 << 63) <= decoded[0] <= _INT64_MAX:
                raise OverflowError("stamp beyond int64")
        except Exception:  # noqa: BLE001 - whatever a decoder raises on bad bytes
            report.dropped[f"{channel.topic} messages that do not decode"] += 1
            continue
        rows.append((*decoded, log))
    if not rows:
        return None
    order = np.argsort(np.array([r[0] for r in rows], dtype=np.int64), kind="stable")
    columns = [np.array([r[i] for r in rows], dtype=object)[order] for i in range(len(rows[0]))]
    stamp, *fields, log = columns
    return [stamp.astype(np.int64), log.astype(np.int64), *fields]
