"""Walking an MCAP file record by record, safely from damaged files.

No summary is needed, so a file cut short by a crash reads up to its last complete chunk. Chunks
are taken in groups of about 2 MB decompressed: each chunk is decompressed once and checked
against its CRC (on a second thread with ``threads``, overlapping with the walk), the message index
records after the chunks locate every message of a channel (all the group's indexes checked at
once, :mod:`imulog.schemas.mcap_index`), and each channel's message records of the group go to a
:class:`MessageSink` together, in file order (the decode layer, :mod:`imulog.schemas.reader`).

Damage. What a chunk holds is protected by its CRC; nothing else in an MCAP file is (message
indexes, record lengths, the records outside chunks). So:

- a chunk that does not decompress or match its size or CRC costs that chunk only: the walk goes
  on after it, or, when a record's length is damaged, from the next place where a plausible record
  starts (a forward scan over the bytes, vectorised); every region skipped is reported;
- a chunk whose message indexes fail a check is read by walking its own records: the chunk wins;
- message records outside chunks (no CRC) are used only in a file without chunks; a duplicated
  chunk is dropped;
- when the summary is intact (its CRC matches), its channels stand in for a channel whose record
  was in a chunk that is lost, and its statistics say how many messages each channel had: what
  could not be read is reported per topic.

Everything skipped, dropped or repaired is counted in a :class:`LossReport` (it becomes
:class:`~imulog.schemas.session.ReadLoss`). Only regular files are read: a FIFO or a device is
refused before it is opened for reading, so a read never blocks.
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
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from imulog.schemas import topics
from imulog.schemas.errors import SessionFileError
from imulog.schemas.mcap_index import IndexCheck, check_indexes
from imulog.schemas.mcap_records import (
    KNOWN,
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_SCHEMA,
    PAD,
    RECORD_HEADER,
    ChunkHead,
    CorruptChunkError,
    MalformedRecordError,
    MissingDecompressorError,
    body_fits,
    channel_counts,
    channel_record,
    chunk_head,
    fits_at,
    metadata_record,
    read_string,
    resync,
    schema_record,
    summary_records,
    unpack_chunk,
)
from imulog.schemas.session import ReadLoss

#: Decompressed bytes of a group of chunks, decoded together (bounds memory on long files; 2 MB
#: keeps a group in cache while it is decoded: 6 % faster than 8 MB without the thread).
_GROUP_BYTES = 2 * 1024 * 1024
#: At most this many chunks in a group (a group is one task for the unpacking thread).
_GROUP_CHUNKS = 64
#: Bytes of the mapped file walked before their pages are given back.
_RELEASE_BYTES = 16 * 1024 * 1024


@dataclass
class Channel:
    """A channel record, with the name and text of its schema ("" when the schema is unknown)."""

    id: int
    topic: str
    schema_name: str
    schema_data: bytes
    encoding: str

    def same(self, other: Channel) -> bool:
        """Whether ``other`` describes the same channel (a repeated record, whatever its id)."""
        return (self.topic, self.schema_name, self.schema_data, self.encoding) == (
            other.topic,
            other.schema_name,
            other.schema_data,
            other.encoding,
        )


class MessageSink(Protocol):
    """Where a walk hands the messages over (the decode layer)."""

    def messages(self, channel: Channel, buf: np.ndarray, offsets: np.ndarray) -> None:
        """The message records of ``channel`` at ``offsets`` of ``buf`` (a group of chunks laid
        back to back, zero-padded), in file order."""

    def message(self, channel: Channel, log_ns: int, data: bytes) -> None:
        """One message outside chunks: its log time (ns) and data."""

    def enough(self) -> bool:
        """Whether a ``head_only`` walk may stop (asked after each group of chunks)."""


class LossReport:
    """What the read skipped, dropped and repaired (becomes :class:`ReadLoss`)."""

    def __init__(self) -> None:
        self.regions: list[tuple[int, int, str]] = []
        self.dropped: collections.Counter[str] = collections.Counter()
        self.missing: dict[str, int] = {}
        self.notes: collections.Counter[str] = collections.Counter()

    def region(self, start: int, stop: int, reason: str) -> None:
        """Bytes ``[start, stop)`` of the file not used, and why (joined to the region before
        when it ends there for the same reason)."""
        if (
            self.regions
            and self.regions[-1][0] + self.regions[-1][1] == start
            and self.regions[-1][2] == reason
        ):
            offset, n, _ = self.regions.pop()
            start = offset
        self.regions.append((start, stop - start, reason))

    def loss(self, chunks: int, size: int) -> ReadLoss | None:
        """The :class:`ReadLoss` of a read of ``chunks`` complete chunks from a file of ``size``
        bytes; None when nothing was lost, dropped or repaired."""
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


@dataclass
class Group:
    """Chunk records walked together, with the message index records that follow each."""

    heads: list[ChunkHead] = field(default_factory=list)
    ends: list[int] = field(default_factory=list)  # file offset just past each chunk record
    data: list[bytes] = field(default_factory=list)  # each chunk's compressed records
    index_bodies: list[bytes] = field(default_factory=list)  # message index record bodies
    index_chunk: list[int] = field(default_factory=list)  # the chunk each index belongs to
    unindexed: set[int] = field(default_factory=set)  # chunks whose indexes were cut off
    usize: int = 0  # decompressed bytes of the chunks

    def __len__(self) -> int:
        return len(self.heads)

    def add_chunk(self, head: ChunkHead, end: int, data: bytes) -> None:
        self.heads.append(head)
        self.ends.append(end)
        self.data.append(data)
        self.usize += min(head.usize, _GROUP_BYTES)

    def add_index(self, body: bytes) -> None:
        self.index_bodies.append(body)
        self.index_chunk.append(len(self.heads) - 1)


def unpack_group(group: Group) -> list[bytes | str]:
    """Decompressed and CRC-checked records of each chunk, or why it is corrupt (runs on the
    unpacking thread).

    Raises:
        MissingDecompressorError: a chunk's compression needs a package that is not installed.
    """
    out: list[bytes | str] = []
    for head, data in zip(group.heads, group.data, strict=True):
        try:
            out.append(unpack_chunk(head, data))
        except CorruptChunkError as err:
            out.append(str(err))
        except MemoryError:
            out.append("corrupt chunk (too large to decompress)")
    return out


class _InPlace(contextlib.AbstractContextManager):
    """An executor that runs each call at once, in this thread."""

    def submit(self, fn: Any, *args: Any) -> cf.Future:
        done: cf.Future = cf.Future()
        done.set_result(fn(*args))
        return done

    def __exit__(self, *exc: object) -> None:
        return None


def _release(mm: mmap.mmap, pos: int, released: int) -> int:
    """Give the mapped pages before ``pos`` back to the OS once :data:`_RELEASE_BYTES` have been
    walked since ``released`` (so a long file does not stay resident); where they now end."""
    if pos - released < _RELEASE_BYTES:
        return released
    stop = pos - pos % mmap.PAGESIZE
    mm.madvise(mmap.MADV_DONTNEED, released, stop - released)
    return stop


def _not_a_record(opcode: int, past_end: bool) -> str:
    """Why the bytes at a record boundary that is not a chunk are skipped."""
    if opcode not in KNOWN:
        return f"not an MCAP record (opcode 0x{opcode:02x})"
    if past_end:
        return "incomplete record (the chunk in progress when it stopped)"
    return "malformed chunk record"


class McapWalk:
    """One walk over an MCAP file: its schemas, channels and ``imulog.session`` metadata, each
    channel's messages handed to ``sink``, and what was lost in ``report``.

    ``expected_types``: topic -> the schema names its channel may have (another raises
    :class:`SessionFileError`). ``head_only``: stop once ``sink`` has enough, after the first
    chunks. ``threads``: unpack the chunks on a second thread (not with ``head_only``).
    """

    def __init__(
        self,
        path: Path,
        sink: MessageSink,
        report: LossReport,
        *,
        expected_types: Mapping[str, tuple[str, ...]] | None = None,
        head_only: bool = False,
        threads: bool = True,
    ) -> None:
        self.path = path
        self.sink = sink
        self.report = report
        self.expected_types = expected_types or {}
        self.head_only = head_only
        self.threads = threads and not head_only
        self.group_chunks = 1 if head_only else _GROUP_CHUNKS
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.channels: dict[int, Channel] = {}
        self.spare: dict[int, Channel] = {}  # channels defined in the summary
        self.metadata: dict[str, str] | None = None
        self.metadata_length = -1  # bytes of the imulog.session record read (opcode and length too)
        self.loose: list[tuple[int, int, bytes]] = []  # messages outside chunks: (cid, log, data)
        self.counts: collections.Counter[int] = collections.Counter()  # messages per channel
        self.chunks = 0
        self.chunks_seen = 0
        self.seen_chunks: set[tuple] = set()
        self.size = 0
        self.data_end: int | None = None  # offset just past the DataEnd record
        self._group = Group()  # the group being walked
        self._in_index = False  # the last records read were a chunk and its message indexes
        self._queued: deque[tuple[Group, cf.Future]] = deque()
        self._worker: Any = None

    # -- top level --------------------------------------------------------------------------
    def read(self, fd: int, size: int) -> None:
        """Walk the file open at ``fd`` (``size`` bytes). Mapped, not read: no copy of each
        record; pages already walked are handed back to the OS as the walk goes on."""
        self.size = size
        with mmap.mmap(fd, size, access=mmap.ACCESS_READ) as mm:
            start = self._check_magic(mm, size)
            if not self.head_only:
                self.spare = self._summary_channels(mm, size)
            self._walk_file(mm, size, start)
            if self.data_end is not None:
                self._check_summary(mm, size, self.data_end)

    def channel(self, cid: int) -> Channel | None:
        """The channel ``cid``: as the data defines it, else as the summary does."""
        channel = self.channels.get(cid)
        if channel is None and cid in self.spare:
            channel = self.channels[cid] = self.spare[cid]
            self.report.notes["a channel whose record was lost was taken from the summary"] += 1
        return channel

    def _summary_channels(self, mm: mmap.mmap, size: int) -> dict[int, Channel]:
        """The channels the file's summary defines, when its footer is intact and its CRC
        matches: they stand in for a channel whose record was in a chunk that is lost."""
        footer = size - len(MAGIC) - 9 - 20
        if footer < len(MAGIC) or mm[size - len(MAGIC) : size] != MAGIC or mm[footer] != OP_FOOTER:
            return {}
        start, _offsets, crc = struct.unpack_from("<QQI", mm, footer + 9)
        if (
            not crc
            or not len(MAGIC) <= start < footer
            or zlib.crc32(mm[start : footer + 9 + 16]) != crc
        ):
            return {}
        scratch = McapWalk(self.path, self.sink, LossReport(), expected_types=self.expected_types)
        pos = start
        while pos + 9 <= footer:
            opcode, length = RECORD_HEADER.unpack_from(mm, pos)
            end = pos + 9 + length
            if end > footer:
                break
            if opcode in (OP_SCHEMA, OP_CHANNEL):
                with contextlib.suppress(MalformedRecordError, struct.error):
                    scratch._record(opcode, mm, pos + 9, end, in_chunk=True)
            pos = end
        return scratch.channels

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
        if close and fits_at(mm, 8, size) and mm[8] == OP_HEADER:
            (length,) = struct.unpack_from("<Q", mm, 9)
            if body_fits(OP_HEADER, mm, 17, 17 + length):
                self.report.region(0, len(MAGIC), "damaged magic bytes")
                return len(MAGIC)
        raise SessionFileError(self.path, "not an MCAP file (bad magic bytes)")

    # -- the data section -------------------------------------------------------------------
    def _walk_file(self, mm: mmap.mmap, size: int, pos: int) -> None:
        """Walk the records; chunks are decompressed and checked in groups on a worker thread
        (zstd and CRC32 release the GIL) while this thread walks on, then handed over in file
        order."""
        with cf.ThreadPoolExecutor(max_workers=1) if self.threads else _InPlace() as worker:
            self._worker = worker
            if not self._walk_records(mm, size, pos):
                return  # head_only, and the sink has enough
            self._indexes_cut()
            if len(self._group):
                self._queued.append((self._group, worker.submit(unpack_group, self._group)))
            while self._queued:
                self._take(*self._queued.popleft())
        self._take_loose()

    def _walk_records(self, mm: mmap.mmap, size: int, pos: int) -> bool:
        """Walk from ``pos`` to the data end, the end of the file, or damage after which no
        record starts; False when it stopped because the sink had enough (``head_only``)."""
        released = 0
        while True:
            if pos >= size:
                self.report.region(size, size, "no footer: the recording did not finish")
                return True
            if pos + 9 > size:
                self._skip(mm, pos, size, "incomplete record header", resync_after=False)
                return True
            opcode, length = RECORD_HEADER.unpack_from(mm, pos)
            end = pos + 9 + length
            head = None
            if opcode == OP_CHUNK or opcode not in KNOWN or end > size:
                head, end = self._chunk_at(mm, pos, end, size)
                if head is None:
                    nxt = self._skip(mm, pos, size, _not_a_record(opcode, end > size))
                    self._indexes_cut()
                    if nxt is None:
                        return True
                    pos = nxt
                    continue
            if head is None and opcode == OP_MESSAGE_INDEX:
                if self._in_index:
                    self._group.add_index(mm[pos + 9 : end])
                pos = end
                continue
            self._in_index = False
            if len(self._group) >= self.group_chunks or self._group.usize >= _GROUP_BYTES:
                self._submit()
                if self.head_only and self.sink.enough():
                    return False
            if head is not None:
                self._add_chunk(head, end, mm)
            elif opcode in (OP_DATA_END, OP_FOOTER):
                self.data_end = end if opcode == OP_DATA_END else pos
                return True
            else:
                self._top_level(opcode, mm, pos + 9, end)
            pos = end
            released = _release(mm, pos, released)

    def _indexes_cut(self) -> None:
        """The walk left the message indexes after the last chunk at damage or at the end of
        the file: they may be cut, so that chunk is walked instead."""
        if self._in_index and len(self._group):
            self._group.unindexed.add(len(self._group) - 1)
        self._in_index = False

    def _add_chunk(self, head: ChunkHead, end: int, mm: mmap.mmap) -> None:
        """A chunk record to the group being walked (a duplicated one is skipped)."""
        self.chunks_seen += 1
        if head.key in self.seen_chunks:
            self.report.notes["a duplicated chunk was skipped"] += 1
        else:
            self.seen_chunks.add(head.key)
            self._group.add_chunk(head, end, mm[head.data_start : head.data_end])
            self._in_index = True

    def _submit(self) -> None:
        """Queue the group walked for unpacking and start the next; take the group queued
        before it (one group unpacks while the next is walked)."""
        self._queued.append((self._group, self._worker.submit(unpack_group, self._group)))
        self._group = Group()
        if len(self._queued) > 1:
            self._take(*self._queued.popleft())

    def _chunk_at(
        self, mm: mmap.mmap, pos: int, end: int, size: int
    ) -> tuple[ChunkHead | None, int]:
        """The chunk record at ``pos`` (the record's length says it ends at ``end``) and where it
        really ends. A chunk's own fields say where its data ends: when that and the record length
        disagree, the one followed by a plausible record wins (a damaged length is repaired). A
        record with a damaged opcode whose body is a chunk is read as one. Not a chunk: None."""
        head = chunk_head(mm, pos, size)
        if head is None:
            return None, end
        own = head.data_end
        outer_ok = end <= size and mm[pos] == OP_CHUNK and fits_at(mm, end, size)
        if own == end and (mm[pos] == OP_CHUNK or fits_at(mm, end, size)):
            if mm[pos] != OP_CHUNK:
                self.report.notes["a chunk record with a damaged opcode was read"] += 1
            return head, end
        if outer_ok and end > head.data_start:
            self.report.notes["a chunk's compressed size was repaired from its record length"] += 1
            return head._replace(data_end=end), end
        if fits_at(mm, own, size):
            self.report.notes["a chunk record's length was repaired from its own fields"] += 1
            return head, own
        return None, end

    def _skip(
        self, mm: mmap.mmap, pos: int, size: int, reason: str, resync_after: bool = True
    ) -> int | None:
        """Report the bytes from ``pos`` to the next plausible record (or to the end) as lost;
        return where the walk goes on (None: nowhere)."""
        nxt = resync(mm, pos + 1, size) if resync_after else None
        self.report.region(pos, size if nxt is None else nxt, reason)
        return nxt

    def _top_level(self, opcode: int, mm: Any, body: int, end: int) -> None:
        """Schema, channel, metadata and (unchunked) message records outside chunks."""
        try:
            self._record(opcode, mm, body, end, in_chunk=False)
        except (MalformedRecordError, struct.error):
            names = {
                OP_SCHEMA: "schema",
                OP_CHANNEL: "channel",
                OP_METADATA: "metadata",
                OP_MESSAGE: "message",
            }
            if opcode in names:
                self.report.region(body - 9, end, f"malformed {names[opcode]} record")

    def _record(self, opcode: int, buf: Any, body: int, end: int, in_chunk: bool) -> None:
        """A schema, channel, metadata or message record of ``buf[body:end]``.

        Raises:
            MalformedRecordError, struct.error: its fields do not fit its length.
            SessionFileError: a channel of ``expected_types`` with another type's schema.
        """
        if opcode == OP_SCHEMA:
            sid, schema = schema_record(buf, body, end)
            if self.schemas.setdefault(sid, schema) != schema:
                self.report.notes["a second, different schema record for one id was ignored"] += 1
        elif opcode == OP_CHANNEL:
            self._add_channel(*channel_record(buf, body, end))
        elif opcode == OP_METADATA:
            name, record = metadata_record(buf, body, end)
            self._add_metadata(name, record, end - body + 9)  # as a metadata index counts it
        elif opcode == OP_MESSAGE and not in_chunk:
            if end - body < 22:
                raise MalformedRecordError("message record")
            cid, _seq, log = struct.unpack_from("<HIQ", buf, body)
            self.loose.append((cid, log, bytes(buf[body + 22 : end])))

    def _add_channel(self, cid: int, sid: int, topic: str, encoding: str) -> None:
        name, _enc, data = self.schemas.get(sid, ("", "", b""))
        channel = Channel(cid, topic, name, data, encoding)
        known = self.channels.get(cid)
        if known is not None:
            if not known.same(channel):
                self.report.notes["a second, different channel record for one id was ignored"] += 1
            return
        expected = self.expected_types.get(topic)
        if expected and name not in expected:
            raise SessionFileError(
                self.path, f"{topic} has schema {name!r}, expected {expected[0]}"
            )
        self.channels[cid] = channel

    def _add_metadata(self, name: str, record: dict[str, str], length: int) -> None:
        if name != topics.METADATA_NAME:
            return
        if self.metadata is not None and self.metadata != record:
            self.report.notes["a second, different imulog.session record was ignored"] += 1
        elif self.metadata is None:
            self.metadata = record
            self.metadata_length = length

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
            channel = self.channel(cid)
            if channel is None:
                self.report.dropped["messages on a channel with no channel record"] += 1
                continue
            self.counts[cid] += 1
            self.sink.message(channel, log, data)

    # -- chunks -----------------------------------------------------------------------------
    def _take(self, group: Group, done: cf.Future) -> None:
        """Hand over the messages of the unpacked chunks of ``group``, in file order; a corrupt
        chunk is reported and costs that chunk only."""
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
            buf, by_channel = self._message_offsets(group, records, np.array(usable))
            for cid, offsets in by_channel.items():
                channel = self.channel(cid)
                if channel is None:
                    self.report.dropped["messages on a channel with no channel record"] += len(
                        offsets
                    )
                    continue
                self.sink.messages(channel, buf, offsets)

    def _message_offsets(
        self, group: Group, records: list[bytes], usable: np.ndarray
    ) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        """The chunks laid back to back (``b"".join(records)``, zero-padded), and channel ->
        offsets of its message records there, in file order: where the group's message indexes
        pass their checks (:mod:`imulog.schemas.mcap_index`), from them and the gaps between the
        records they list; elsewhere by walking the chunk."""
        lens = np.array([len(r) for r in records], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(lens)])
        buf = np.frombuffer(b"".join([*records, PAD]), dtype=np.uint8)
        check = None
        if group.index_chunk:
            check = check_indexes(
                group.index_bodies, group.index_chunk, group.unindexed, buf, lens, starts, usable
            )
        walk = usable.copy() if check is None else check.walk  # chunks to walk whole
        todo = [] if check is None else list(check.gaps)
        todo += [(int(starts[kk]), int(starts[kk + 1]), kk) for kk in np.flatnonzero(walk).tolist()]
        todo.sort()
        extra, whole = self._walk_ranges(buf, starts, walk, todo)
        found: dict[int, list[np.ndarray]] = {}  # channel -> offsets, in file order
        if check is not None:
            self._listed(check, walk, extra, found)
        kept = [got for kk, got in extra.items() if not walk[kk]]
        for got in [*kept, *whole.values()]:
            for cid, off in got:
                found.setdefault(cid, []).append(np.array([off], dtype=np.int64))
        return buf, self._by_channel(found)

    def _walk_ranges(
        self,
        buf: np.ndarray,
        starts: np.ndarray,
        walk: np.ndarray,
        todo: list[tuple[int, int, int]],
    ) -> tuple[dict[int, list[tuple[int, int]]], dict[int, list[tuple[int, int]]]]:
        """Walk the ``(start, stop, chunk)`` ranges of ``todo`` in file order: ``(extra, whole)``,
        chunk -> ``(channel, offset)`` of the messages found in the gaps between the records its
        indexes list, and in the chunks walked whole. A gap that is not whole records has its
        chunk walked whole instead (and set in ``walk``)."""
        extra: dict[int, list[tuple[int, int]]] = {}
        whole: dict[int, list[tuple[int, int]]] = {}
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
        return extra, whole

    def _listed(
        self,
        check: IndexCheck,
        walk: np.ndarray,
        extra: dict[int, list[tuple[int, int]]],
        found: dict[int, list[np.ndarray]],
    ) -> None:
        """Add to ``found`` the records the indexes list in the chunks not walked whole, and
        note what the indexes got wrong."""
        keep = ~walk[check.chunk] & check.lands
        for cid in check.channels:
            mine = keep & (check.channel == cid)
            if mine.any():
                found.setdefault(cid, []).append(check.offsets[mine])
        if any(not walk[kk] for kk in extra):
            self.report.notes["a message index left out messages its chunk holds"] += 1
        if check.bad.any():
            self.report.notes[
                "a message index disagreed with its chunk (the chunk's own records were read)"
            ] += int(check.bad.sum())

    def _by_channel(self, found: dict[int, list[np.ndarray]]) -> dict[int, np.ndarray]:
        """Channel -> the sorted offsets of its messages; counted per channel."""
        by_channel = {}
        for cid, parts in found.items():
            offsets = parts[0]
            if len(parts) > 1:
                offsets = np.sort(np.concatenate(parts))
            if len(offsets):
                by_channel[cid] = offsets.astype(np.int64)
                self.counts[cid] += len(offsets)
        return by_channel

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
            if opcode == OP_MESSAGE:
                if length < 22:
                    break
                (cid,) = struct.unpack_from("<H", view, pos + 9)
                found.append((cid, pos))
            elif opcode in (OP_SCHEMA, OP_CHANNEL):
                try:
                    self._record(opcode, view, pos + 9, end, in_chunk=True)
                except (MalformedRecordError, struct.error):
                    break
            elif opcode not in KNOWN:
                break
            pos = end
        else:
            return found
        if not partial:
            return None
        self.report.region(pos, stop, "malformed records inside a chunk")
        return found

    # -- the summary ------------------------------------------------------------------------
    def _check_summary(self, mm: mmap.mmap, size: int, start: int) -> None:
        """After the data: the summary records up to the footer, and the magic. Reports bytes
        after the file's end; when the summary's CRC matches, compares its message counts with
        what was read (what is missing is reported per topic)."""
        footer, stats, indexes, cut = summary_records(mm, size, start)
        if footer is None or footer + 9 + 20 + len(MAGIC) > size:
            if cut:
                self.report.region(size, size, "summary or footer cut off; data complete")
            else:
                self.report.notes["summary damaged; data complete"] += 1
            return
        end = footer + 9 + 20 + len(MAGIC)
        if mm[end - len(MAGIC) : end] != MAGIC:
            self.report.notes["footer damaged; data complete"] += 1
            return
        if end < size:
            self.report.region(end, size, "bytes after the end of the MCAP file")
        (crc,) = struct.unpack_from("<I", mm, footer + 9 + 16)
        if stats is None or not crc or zlib.crc32(mm[start : footer + 9 + 16]) != crc:
            return
        self._check_metadata_indexes(mm, indexes)
        self._check_counts(mm, stats)

    def _check_metadata_indexes(self, mm: mmap.mmap, indexes: list[tuple[int, int]]) -> None:
        """A metadata record the summary lists but the data lacks is reported dropped."""
        for body, stop in indexes:
            with contextlib.suppress(MalformedRecordError, struct.error):
                (length,) = struct.unpack_from("<Q", mm, body + 8)
                name, _ = read_string(mm, body + 16, stop)
                if name == topics.METADATA_NAME and (
                    self.metadata is None or self.metadata_length != length
                ):
                    self.report.dropped["imulog.session metadata record (lost or damaged)"] += 1

    def _check_counts(self, mm: mmap.mmap, stats: tuple[int, int]) -> None:
        """The messages the summary's statistics count that were not read, per topic."""
        try:
            counts = channel_counts(mm, *stats)
        except (MalformedRecordError, struct.error):
            return
        missing: collections.Counter[str] = collections.Counter()
        for cid, n in counts.items():
            short = n - self.counts.get(cid, 0)
            channel = self.channels.get(cid)
            if short > 0 and channel is not None:
                missing[channel.topic] += short
        if missing:
            self.report.missing = dict(missing)


def open_regular(path: Path) -> tuple[int, int]:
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
            raise SessionFileError(path, f"is {_kind(st.st_mode)}, not a regular session file")
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd, st.st_size


def _kind(mode: int) -> str:
    """What a file that is not a regular file is, for a message."""
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "a socket" if stat.S_ISSOCK(mode) else "not a file"


def walk_file(
    path: Path,
    sink: MessageSink,
    report: LossReport,
    *,
    expected_types: Mapping[str, tuple[str, ...]] | None = None,
    head_only: bool = False,
    threads: bool = True,
) -> McapWalk:
    """Walk the MCAP file at ``path`` (see the module docstring and :class:`McapWalk`), handing
    every message to ``sink`` and what was lost to ``report``.

    Raises:
        SessionFileError: the file is missing, empty, not a regular file or not MCAP; it has
            chunks whose compression needs a package that is not installed; a channel of
            ``expected_types`` has another schema; or the sink fails on its bytes.
    """
    fd, size = open_regular(path)
    try:
        if size == 0:
            raise SessionFileError(path, "empty file")
        walk = McapWalk(
            path, sink, report, expected_types=expected_types, head_only=head_only, threads=threads
        )
        try:
            walk.read(fd, size)
        except MissingDecompressorError as err:
            raise SessionFileError(path, str(err)) from err
        except (struct.error, UnicodeDecodeError, ValueError, IndexError, OverflowError) as err:
            raise SessionFileError(path, f"malformed MCAP record ({err})") from err
        except MemoryError as err:
            raise SessionFileError(path, "malformed MCAP record (needs too much memory)") from err
        except OSError as err:
            raise SessionFileError(path, f"cannot read: {err.strerror or err}") from err
    finally:
        os.close(fd)
    return walk
