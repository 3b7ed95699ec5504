"""MCAP records as bytes: opcodes, the fields of one record, chunk records and their decompression.

Pure functions over a buffer (the mapped file, or the decompressed records of chunks) for
:mod:`imulog.schemas.mcap_walk`: parse one record's fields, tell whether a record could start at
an offset, find the next offset where one plausibly does after damage, and decompress a chunk
through :data:`DECOMPRESSORS`, checked against its size and CRC. Fields that do not fit their
record's length raise :class:`MalformedRecordError`; the caller says where.

Memory: no buffer is sized from a length the file declares unless the file can hold it (a zstd
frame is decompressed in pieces when it declares more than a plain ratio of its compressed size).
"""

from __future__ import annotations

import struct
import threading
import zlib
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
import zstandard

try:
    import lz4.frame as lz4_frame
except ImportError:  # optional: a file with lz4 chunks then fails with a clear message
    lz4_frame = None

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = (
    0x01,
    0x02,
    0x03,
    0x04,
    0x05,
    0x06,
)
OP_MESSAGE_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX = 0x07, 0x0B, 0x0C, 0x0D
OP_DATA_END = 0x0F
#: Opcodes of the MCAP records (1-15); anything else at a record boundary is damage.
KNOWN = frozenset(range(0x01, 0x10))
_KNOWN_TABLE = np.zeros(256, dtype=bool)
_KNOWN_TABLE[list(KNOWN)] = True
#: Every record starts with its opcode and the length of its body.
RECORD_HEADER = struct.Struct("<BQ")
#: Bytes of a message record before its data: opcode, length, channel, sequence, log, publish time.
MSG_PREFIX = 1 + 8 + 2 + 4 + 8 + 8
MSG_PREFIX_DTYPE = [
    ("opcode", "u1"),
    ("length", "<u8"),
    ("channel", "<u2"),
    ("sequence", "<u4"),
    ("log_time", "<u8"),
    ("publish_time", "<u8"),
]
INT64_MAX = (1 << 63) - 1
#: Zeros after the records of a group of chunks, so that fixed-size reads near the end stay inside.
PAD = bytes(64)
#: Bytes scanned at a time when looking for the next record after damage.
_SCAN_WINDOW = 1 << 20
#: zstd cannot expand a byte to more than this many (an RLE block: 4 bytes for 128 KiB): a chunk
#: that declares more is damaged.
_ZSTD_MAX_RATIO = 32768
#: A chunk declaring up to this ratio (plus 1 MiB) is decompressed in one call (the output buffer
#: is sized from the declared size); above it, in 1 MiB pieces, so memory follows what the data
#: really holds.
_ONE_SHOT_RATIO = 64
_PIECE = 1 << 20
_ZSTD_FRAME_MAGIC = b"\x28\xb5\x2f\xfd"


class MalformedRecordError(Exception):
    """A record whose fields do not fit its length (the caller says where)."""


# ---- record fields -----------------------------------------------------------------------------
def read_string(buf: Any, pos: int, end: int) -> tuple[str, int]:
    """A length-prefixed UTF-8 string at ``pos`` that must end by ``end``, and where it ends.

    Raises:
        MalformedRecordError: it runs past ``end`` or is not UTF-8.
    """
    if pos + 4 > end:
        raise MalformedRecordError("string length past the record")
    (n,) = struct.unpack_from("<I", buf, pos)
    if n > end - pos - 4:
        raise MalformedRecordError("string past the record")
    try:
        return bytes(buf[pos + 4 : pos + 4 + n]).decode(), pos + 4 + n
    except UnicodeDecodeError as err:
        raise MalformedRecordError("string is not UTF-8") from err


def read_string_map(buf: Any, pos: int, end: int) -> tuple[dict[str, str], int]:
    """A length-prefixed map of strings at ``pos`` that must end by ``end``, and where it ends.

    Raises:
        MalformedRecordError: it runs past ``end``, or a string in it does not fit.
    """
    if pos + 4 > end:
        raise MalformedRecordError("map length past the record")
    (n,) = struct.unpack_from("<I", buf, pos)
    stop = pos + 4 + n
    if stop > end:
        raise MalformedRecordError("map past the record")
    pos, out = pos + 4, {}
    while pos < stop:
        key, pos = read_string(buf, pos, stop)
        out[key], pos = read_string(buf, pos, stop)
    return out, stop


def schema_record(buf: Any, body: int, end: int) -> tuple[int, tuple[str, str, bytes]]:
    """``(id, (name, encoding, data))`` of the schema record whose body is ``buf[body:end]``.

    Raises:
        MalformedRecordError, struct.error: its fields do not fit its length.
    """
    (sid,) = struct.unpack_from("<H", buf, body)
    name, p = read_string(buf, body + 2, end)
    encoding, p = read_string(buf, p, end)
    if p + 4 > end:
        raise MalformedRecordError("schema data length")
    (n,) = struct.unpack_from("<I", buf, p)
    if p + 4 + n != end:
        raise MalformedRecordError("schema data")
    return sid, (name, encoding, bytes(buf[p + 4 : p + 4 + n]))


def channel_record(buf: Any, body: int, end: int) -> tuple[int, int, str, str]:
    """``(id, schema id, topic, message encoding)`` of the channel record at ``buf[body:end]``.

    Raises:
        MalformedRecordError, struct.error: its fields do not fit its length.
    """
    cid, sid = struct.unpack_from("<HH", buf, body)
    topic, p = read_string(buf, body + 4, end)
    encoding, p = read_string(buf, p, end)
    _, p = read_string_map(buf, p, end)
    if p != end:
        raise MalformedRecordError("channel record length")
    return cid, sid, topic, encoding


def metadata_record(buf: Any, body: int, end: int) -> tuple[str, dict[str, str]]:
    """``(name, record)`` of the metadata record at ``buf[body:end]``.

    Raises:
        MalformedRecordError, struct.error: its fields do not fit its length.
    """
    name, p = read_string(buf, body, end)
    record, p = read_string_map(buf, p, end)
    if p != end:
        raise MalformedRecordError("metadata record length")
    return name, record


def channel_counts(buf: Any, body: int, end: int) -> dict[int, int]:
    """Channel id -> message count of the Statistics record at ``buf[body:end]``.

    Raises:
        MalformedRecordError, struct.error: its fields do not fit its length.
    """
    p = body + 8 + 2 + 4 + 4 + 4 + 4 + 8 + 8  # message, schema, channel, attachment, metadata,
    if p + 4 > end:  # chunk counts, message start and end times
        raise MalformedRecordError("statistics")
    (n,) = struct.unpack_from("<I", buf, p)
    if p + 4 + n > end or n % 10:
        raise MalformedRecordError("statistics counts")
    out = {}
    for q in range(p + 4, p + 4 + n, 10):
        cid, count = struct.unpack_from("<HQ", buf, q)
        out[cid] = count
    return out


class ChunkHead(NamedTuple):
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


def chunk_head(mm: Any, pos: int, end: int) -> ChunkHead | None:
    """The chunk record at ``pos`` as its own fields describe it (its compressed records must end
    by ``end``), or None when they do not describe one."""
    body = pos + 9
    if body + _ZSTD_CHUNK.size <= end:  # the usual case, in one unpack
        start_time, end_time, usize, crc, n, name, clen = _ZSTD_CHUNK.unpack_from(mm, body)
        data_start = body + _ZSTD_CHUNK.size
        if n == 4 and name == b"zstd" and clen <= end - data_start:
            return ChunkHead(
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
    return ChunkHead(
        pos, start_time, end_time, usize, crc, name.decode(), data_start, data_start + clen
    )


# ---- where records start -----------------------------------------------------------------------
#: The records whose every field is checked by parsing them (see :func:`body_fits`).
_PARSED = {OP_SCHEMA: schema_record, OP_CHANNEL: channel_record, OP_METADATA: metadata_record}


def body_fits(opcode: int, mm: Any, body: int, end: int) -> bool:
    """Whether the body ``[body, end)`` of a record is what its opcode says (for the records a
    data section holds; others only need a plausible length)."""
    try:
        if opcode in _PARSED:
            _PARSED[opcode](mm, body, end)
            return True
        if opcode == OP_HEADER:
            _, p = read_string(mm, body, end)
            _, p = read_string(mm, p, end)
            return p == end
        if opcode == OP_MESSAGE_INDEX:
            if end - body < 6:
                return False
            p = body + 6 + struct.unpack_from("<I", mm, body + 2)[0]
            return p == end and (end - body - 6) % 16 == 0
    except (MalformedRecordError, struct.error):
        return False
    sizes = {
        OP_MESSAGE: end - body >= 22,
        OP_DATA_END: end - body == 4,
        OP_FOOTER: end - body == 20,
    }
    return sizes.get(opcode, True)


def fits_at(mm: Any, pos: int, size: int) -> bool:
    """Whether a record could start at ``pos``: the end of the file, or a known opcode whose
    length fits in the file."""
    if pos == size:
        return True
    if pos + 9 > size or mm[pos] not in KNOWN:
        return False
    return struct.unpack_from("<Q", mm, pos + 1)[0] <= size - pos - 9


def resync(mm: Any, start: int, size: int) -> int | None:
    """The first offset at or after ``start`` where a record plausibly starts: a known opcode
    with a length that fits, its body what the opcode says (a chunk: its own fields agree with
    the length), followed by the end of the file or another such header. Candidates are found a
    window at a time with numpy; only those are looked at one by one. None: nowhere."""
    p = start
    while p + 9 <= size:
        stop = min(p + _SCAN_WINDOW, size - 8)
        window = np.frombuffer(mm[p : stop + 8], dtype=np.uint8)
        cand = np.flatnonzero(_KNOWN_TABLE[window[: stop - p]])
        if len(cand):
            lengths = u64_at(window, cand + 1)
            room = (size - p - 9 - cand).astype(np.uint64)
            for c in cand[lengths <= room].tolist():
                if _starts_record(mm, p + c, size):
                    return p + c
        p = stop
    return None


def _starts_record(mm: Any, q: int, size: int) -> bool:
    """Whether the record at ``q`` (its length fits the file) is followed by a plausible record
    and its body is what its opcode says."""
    opcode, length = RECORD_HEADER.unpack_from(mm, q)
    end = q + 9 + length
    if not fits_at(mm, end, size):
        return False
    if opcode == OP_CHUNK:
        head = chunk_head(mm, q, size)
        return head is not None and head.data_end == end
    return body_fits(opcode, mm, q + 9, end)


def summary_records(
    mm: Any, size: int, start: int
) -> tuple[int | None, tuple[int, int] | None, list[tuple[int, int]], bool]:
    """The records after the data end: ``(footer offset, statistics body, metadata index bodies,
    cut)``, the bodies as ``(start, end)``; ``cut``: the summary runs past the end of the file
    rather than into garbage (the footer offset is then None)."""
    pos, stats = start, None
    indexes: list[tuple[int, int]] = []
    while pos + 9 <= size:
        opcode, length = RECORD_HEADER.unpack_from(mm, pos)
        if opcode not in KNOWN:
            return None, stats, indexes, False
        if length > size - pos - 9:
            break
        if opcode == OP_FOOTER and length == 20:
            return pos, stats, indexes, True
        if opcode == OP_STATISTICS:
            stats = (pos + 9, pos + 9 + length)
        elif opcode == OP_METADATA_INDEX:
            indexes.append((pos + 9, pos + 9 + length))
        pos += 9 + length
    return None, stats, indexes, True


# ---- numpy gathers -----------------------------------------------------------------------------
def rows_at(buf: np.ndarray, offsets: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Structured rows of ``dtype`` at every offset of ``buf`` (each copied whole)."""
    n = len(buf) - dtype.itemsize + 1
    if n <= 0:
        return np.zeros(0, dtype=dtype)
    whole = np.ndarray(shape=(n,), dtype=f"V{dtype.itemsize}", buffer=buf, strides=(1,))
    return whole[offsets.astype(np.intp)].view(dtype)


def u64_at(buf: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Little-endian uint64 at every offset of ``buf``."""
    return np.ndarray(shape=(len(buf) - 7,), dtype="<u8", buffer=buf, strides=(1,))[
        offsets.astype(np.intp)
    ]


def u32_at(buf: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Little-endian uint32 at every offset of ``buf``, as int64."""
    view = np.ndarray(shape=(len(buf) - 3,), dtype="<u4", buffer=buf, strides=(1,))
    return view[offsets.astype(np.intp)].astype(np.int64)


# ---- chunk decompression -----------------------------------------------------------------------
class CorruptChunkError(Exception):
    """A chunk that cannot be used; its message is the reason (it costs that chunk only)."""


class MissingDecompressorError(Exception):
    """Chunks compressed with a codec whose optional package is not installed."""

    def __init__(self, compression: str) -> None:
        self.compression = compression
        super().__init__(
            f"has {compression}-compressed chunks, and the {compression} package is not "
            f"installed (pip install {compression})"
        )


#: ``(compressed data, size the chunk declares) -> (records, size they must have)``.
Decompress = Callable[[bytes, int], tuple[bytes, int]]
_LOCAL = threading.local()  # one zstd context per thread, reused from chunk to chunk


def _zstd(data: bytes, usize: int) -> tuple[bytes, int]:
    """A zstd frame's records; when the frame's own header disagrees with the chunk's size, one
    of the two is damaged and the frame's is taken (the CRC will tell)."""
    clen = len(data)
    try:
        declared = zstandard.frame_content_size(data)
    except zstandard.ZstdError as err:
        raise CorruptChunkError("corrupt chunk (zstd frame header)") from err
    if declared >= 0 and declared != usize:
        usize = declared
    if usize > _ZSTD_MAX_RATIO * clen + 1024:
        raise CorruptChunkError(
            f"corrupt chunk (declares {usize} bytes, more than {clen} compressed bytes hold)"
        )
    dctx = getattr(_LOCAL, "zstd", None)
    if dctx is None:
        dctx = _LOCAL.zstd = zstandard.ZstdDecompressor()
    try:
        if declared >= 0 and usize <= _ONE_SHOT_RATIO * clen + _PIECE:
            return dctx.decompress(data), usize
        return _decompress_in_pieces(dctx, data, usize), usize
    except zstandard.ZstdError as err:
        raise CorruptChunkError("corrupt chunk (zstd)") from err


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


def _lz4(data: bytes, usize: int) -> tuple[bytes, int]:
    """An lz4 frame's records (at most one byte more than declared: a longer one is damaged)."""
    try:
        d = lz4_frame.LZ4FrameDecompressor()
        return d.decompress(bytes(data), max_length=usize + 1), usize
    except RuntimeError as err:
        raise CorruptChunkError("corrupt chunk (lz4)") from err


def _stored(data: bytes, usize: int) -> tuple[bytes, int]:
    return bytes(data), usize


#: Chunk compression name -> its decompressor (None: its optional package is not installed).
DECOMPRESSORS: dict[str, Decompress | None] = {
    "": _stored,
    "zstd": _zstd,
    "lz4": _lz4 if lz4_frame is not None else None,
}


def unpack_chunk(head: ChunkHead, data: bytes) -> bytes:
    """The records of a chunk, decompressed and checked against its size and CRC. The declared
    size sizes a buffer only when the compressed data could hold it; a zstd frame whose own header
    disagrees with the chunk's size is believed only if the CRC then matches.

    Raises:
        CorruptChunkError: the data does not decompress, or does not match its size or CRC.
        MissingDecompressorError: the chunk's compression needs a package that is not installed.
    """
    compression = head.compression
    if compression not in DECOMPRESSORS and data[:4] == _ZSTD_FRAME_MAGIC:
        compression = "zstd"  # a damaged name on zstd data: the CRC decides
    if compression not in DECOMPRESSORS:
        raise CorruptChunkError(f"unsupported chunk compression {compression!r}")
    decompress = DECOMPRESSORS[compression]
    if decompress is None:
        raise MissingDecompressorError(compression)
    records, usize = decompress(data, head.usize)
    if len(records) != usize or (head.crc and zlib.crc32(records) != head.crc):
        raise CorruptChunkError("corrupt chunk (CRC mismatch)")
    if usize != head.usize and not head.crc:
        raise CorruptChunkError("corrupt chunk (size mismatch, no CRC)")
    return records
