"""Message indexes checked against their chunks, all of a group of chunks at once.

A message index is a claim (nothing protects it: no CRC), checked in bulk against the chunk it
indexes: each entry must land on a message record of the index's channel with the index's log
time, inside its chunk, and the records the indexes list must not overlap. What lies between the
listed records (schemas, channels, messages an index left out) is walked by the caller, and must
tile the gap exactly. A chunk whose indexes fail any check is walked whole: the chunk wins, so a
damaged index can lose nothing and invent nothing.

The chunks of a group are laid back to back in one buffer (``b"".join(records)`` then
:data:`~imulog.schemas.mcap_records.PAD`); ``lens`` are their sizes and ``starts`` their offsets
there (``starts[k + 1]`` is where chunk ``k`` ends).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imulog.schemas.mcap_records import (
    MSG_PREFIX,
    MSG_PREFIX_DTYPE,
    OP_MESSAGE,
    PAD,
    rows_at,
    u32_at,
)

_PREFIX = np.dtype(MSG_PREFIX_DTYPE)


@dataclass
class IndexCheck:
    """A group's message indexes, checked against its chunks."""

    chunk: np.ndarray  # per entry: the chunk it indexes
    channel: np.ndarray  # per entry: its channel id
    offsets: np.ndarray  # per entry: where its record starts in the buffer
    lands: np.ndarray  # per entry: it lands on a message record of its channel and log time
    bad: np.ndarray  # per chunk: its indexes failed a check
    walk: np.ndarray  # per chunk: to be walked whole (no indexes, or indexes that failed)
    gaps: list[tuple[int, int, int]]  # (start, stop, chunk) around the listed records, to walk
    channels: list[int]  # the channels the indexes are of, sorted


def check_indexes(
    bodies: list[bytes],
    index_chunk: list[int],
    unindexed: set[int],
    buf: np.ndarray,
    lens: np.ndarray,
    starts: np.ndarray,
    usable: np.ndarray,
) -> IndexCheck:
    """Check the message index record ``bodies`` (body ``i`` indexes chunk ``index_chunk[i]``)
    against the chunks in ``buf``; the chunks in ``unindexed`` (their indexes were cut off) and
    those not ``usable`` (corrupt) are not covered by their indexes."""
    covered = np.zeros(len(lens), dtype=bool)
    covered[np.array(index_chunk, dtype=np.int64)] = True
    covered[list(unindexed)] = False
    bad = np.zeros(len(lens), dtype=bool)
    chunk, channel, log, rel, channels = _entries(
        bodies, np.array(index_chunk, dtype=np.int64), bad
    )
    offsets, lands, ends = _landing(buf, lens, starts, usable, chunk, channel, log, rel)
    bad[chunk[~lands]] = True
    # ... and the records the indexes list must not overlap
    order = np.argsort(offsets, kind="stable")
    o, e, k = offsets[order], ends[order], chunk[order]
    same = k[1:] == k[:-1]
    bad[k[1:][same & (e[:-1] > o[1:])]] = True
    bad &= covered & usable
    walk = usable & (~covered | bad)
    listed = ~walk[k]
    gaps = _gaps(o[listed], e[listed], k[listed], starts, usable & covered & ~walk)
    return IndexCheck(chunk, channel, offsets, lands, bad, walk, gaps, channels)


def _entries(
    bodies: list[bytes], index_chunk: np.ndarray, bad: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[int]]:
    """``(chunk, channel, log time, offset in its chunk)`` of every entry of the index bodies,
    and their channels, sorted. A body that is not (channel, length, entries) marks its chunk
    ``bad`` and is left out."""
    size = np.array([len(b) for b in bodies], dtype=np.int64)
    blob = np.frombuffer(b"".join([*bodies, PAD]), dtype=np.uint8)
    at = np.cumsum(size) - size
    whole = (size >= 6) & ((size - 6) % 16 == 0) & (u32_at(blob, at + 2) == size - 6)
    if not whole.all():  # a body that is not (channel, length, entries): its chunk walks
        bad[index_chunk[~whole]] = True
        keep_b = np.flatnonzero(whole)
        bodies = [bodies[i] for i in keep_b.tolist()]
        index_chunk, size = index_chunk[keep_b], size[keep_b]
        blob = np.frombuffer(b"".join([*bodies, PAD]), dtype=np.uint8)
        at = np.cumsum(size) - size
    # (log time, offset) pairs: every body's bytes after its 6-byte header
    body_channel = blob[at].astype(np.int64) | blob[at + 1].astype(np.int64) << 8
    entry_bytes = np.ones(len(blob) - len(PAD), dtype=bool)
    entry_bytes[(at[:, None] + np.arange(6)).ravel()] = False
    pairs = blob[: len(entry_bytes)][entry_bytes].view("<u8").reshape(-1, 2)
    count = (size - 6) // 16
    chunk = np.repeat(index_chunk, count)
    channel = np.repeat(body_channel, count)
    return chunk, channel, pairs[:, 0], pairs[:, 1], sorted(set(body_channel.tolist()))


def _landing(
    buf: np.ndarray,
    lens: np.ndarray,
    starts: np.ndarray,
    usable: np.ndarray,
    chunk: np.ndarray,
    channel: np.ndarray,
    log: np.ndarray,
    rel: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(offset in buf, lands, end in buf)`` of every entry: each must land on a message record
    of its channel, with its log time, that ends inside its chunk (``lands``; the end of one that
    does not is its offset plus 9)."""
    room = lens[chunk] - MSG_PREFIX
    inside = (room >= 0) & (rel <= np.maximum(room, 0).astype(np.uint64)) & usable[chunk]
    offsets = np.where(inside, rel, 0).astype(np.int64) + starts[chunk]
    prefix = rows_at(buf, offsets, _PREFIX)
    length = prefix["length"]
    lands = (
        inside
        & (prefix["opcode"] == OP_MESSAGE)
        & (prefix["channel"] == channel)
        & (prefix["log_time"] == log)
        & (length >= 22)
        & (length <= (starts[chunk + 1] - offsets - 9).astype(np.uint64))
    )
    ends = offsets + 9 + np.where(lands, length, 0).astype(np.int64)
    return offsets, lands, ends


def _gaps(
    o: np.ndarray, e: np.ndarray, k: np.ndarray, starts: np.ndarray, empty: np.ndarray
) -> list[tuple[int, int, int]]:
    """``(start, stop, chunk)`` of what lies between the listed records (offsets ``o``, ends
    ``e``, chunks ``k``, in file order), and of the chunks covered by indexes that list nothing
    (``empty``, the whole chunk), in file order: a schema record must be read before the channel
    record after it, even across a chunk boundary."""
    boundary = k[1:] != k[:-1]
    edge = [True] if len(k) else []  # no listed record at all: no first, no last
    first = np.r_[edge, boundary].astype(bool)
    last = np.r_[boundary, edge].astype(bool)
    empty = empty.copy()
    empty[k] = False  # chunks whose indexes list nothing: one gap, the whole chunk
    g_start = np.concatenate(
        [np.where(first, starts[k], np.r_[0, e[:-1]]), e[last], starts[:-1][empty]]
    )
    g_stop = np.concatenate([o, starts[k[last] + 1], starts[1:][empty]])
    g_chunk = np.concatenate([k, k[last], np.flatnonzero(empty)])
    gaps = np.flatnonzero(g_start != g_stop)
    return [(int(g_start[g]), int(g_stop[g]), int(g_chunk[g])) for g in gaps.tolist()]
