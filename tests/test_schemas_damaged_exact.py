"""Damaged files, exactly: what the reader keeps and what it reports, message by message.

The expected messages come from the file's own summary, read by mcap's reader (the chunk index:
where each chunk starts and ends, and where its message index records are) and from those
message index records parsed here: which messages, on which channel, with which log times, each
chunk holds. A truncated file keeps exactly the messages of its complete chunks; a chunk that
fails its CRC costs exactly its own messages (issue 14: "a bad chunk costs that chunk only"); a
damaged message index costs nothing and invents nothing ("damaged indexes can only lose data,
never invent it; where indexes disagree with the chunk, the chunk wins"). No slack anywhere.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from conftest import make_session
from mcap.reader import make_reader
from test_schemas_roundtrip import assert_same_messages, session_messages

from imulog.schemas import read_session, topics, write_session

OP_MESSAGE_INDEX = 0x07
OP_DATA_END = 0x0F
#: The chunk record's fields before its uncompressed CRC: opcode, length, message start and end
#: time, uncompressed size.
CRC_AT = 1 + 8 + 8 + 8 + 8
CRC_MISMATCH = "corrupt chunk (CRC mismatch)"
INDEX_NOTE = "a message index disagreed with its chunk (the chunk's own records were read)"


@dataclass
class Chunk:
    start: int  # file offset of the chunk record
    end: int  # just past it (its message index records follow)
    logs: dict[str, set[int]]  # topic -> log times of its messages, from its message indexes
    index_at: dict[str, int]  # topic -> file offset of its message index record


def chunks_of(path: Path) -> list[Chunk]:
    """The chunks of a file with a summary, from its chunk index and message index records."""
    data = path.read_bytes()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    topic = {cid: c.topic for cid, c in summary.channels.items()}
    out = []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        logs, index_at = {}, {}
        for cid, at in ci.message_index_offsets.items():
            opcode, _length, channel, size = struct.unpack_from("<BQHI", data, at)
            assert opcode == OP_MESSAGE_INDEX and channel == cid
            entries = struct.unpack_from(f"<{size // 8}Q", data, at + 15)
            logs[topic[cid]] = set(entries[0::2])
            index_at[topic[cid]] = at
        out.append(
            Chunk(ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, logs, index_at)
        )
    return out


def record_starts(data: bytes) -> list[tuple[int, int]]:
    """``(start, end)`` of every top-level record of an intact file, up to its DataEnd."""
    pos, out = 8, []
    while True:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        out.append((pos, pos + 9 + length))
        if opcode == OP_DATA_END:
            return out
        pos += 9 + length


def without(messages: dict[str, list[tuple]], logs: dict[str, set[int]]) -> dict:
    """``messages`` (topic -> (stamp, log, ...)) less those with the given log times."""
    out = {t: [m for m in rows if m[1] not in logs.get(t, set())] for t, rows in messages.items()}
    return {t: rows for t, rows in out.items() if rows}


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> tuple:
    """A 20 s session of every topic in 1 s chunks, its bytes, and its chunks."""
    session = make_session(n=1200)
    path = tmp_path_factory.mktemp("exact") / "full.mcap"
    write_session(path, session, chunk_seconds=1.0)
    chunks = chunks_of(path)
    assert len(chunks) >= 15
    # the file's index agrees with the session: every message is in exactly one chunk
    all_messages = session_messages(session)
    for topic, rows in all_messages.items():
        logs = [log for c in chunks for log in c.logs.get(topic, ())]
        assert sorted(logs) == sorted(m[1] for m in rows), topic
    return session, path.read_bytes(), chunks, all_messages


def _cuts(data: bytes, chunks: list[Chunk]) -> list[int]:
    """Cuts inside chunks, inside message indexes, exactly at record boundaries, inside a
    record header (fewer than 9 bytes of it), and 20 at random places of the data section."""
    k = len(chunks) // 2
    middle, after = chunks[k], chunks[k + 1]
    index = min(middle.index_at.values())
    rng = np.random.default_rng(18)
    random = rng.integers(chunks[0].end, chunks[-1].end, 20).tolist()
    return [
        middle.start + 100,
        index + 7,
        middle.end,
        after.start,
        after.start + 4,
        chunks[-1].end,
        *random,
    ]


def test_truncation_keeps_exactly_the_complete_chunks(tmp_path, written):
    session, data, chunks, everything = written
    records = record_starts(data)
    cut_path = tmp_path / "cut.mcap"
    for cut in _cuts(data, chunks):
        cut_path.write_bytes(data[:cut])
        back = read_session(cut_path, raw_bytes=True)
        complete = [c for c in chunks if c.end <= cut]
        lost_logs: dict[str, set[int]] = {}
        for c in chunks[len(complete) :]:
            for topic, logs in c.logs.items():
                lost_logs.setdefault(topic, set()).update(logs)
        # every message of every complete chunk, exact, and nothing else
        assert_same_messages(session_messages(back), without(everything, lost_logs))
        assert len(back.imu) == sum(len(c.logs[topics.IMU]) for c in complete)
        # reported: one region, from the first record the cut left incomplete to the cut
        loss = back.loss
        assert loss is not None and loss.truncated and "truncated" in loss.describe()
        assert loss.complete_chunks == len(complete)
        start = next(s for s, e in records if e > cut)
        if start >= cut:  # cut exactly at a record boundary: nothing of the next one
            assert loss.regions == [(cut, 0, "no footer: the recording did not finish")]
        else:
            assert [(o, n) for o, n, _ in loss.regions] == [(start, cut - start)]
            assert loss.reason.startswith("incomplete record")
        assert loss.dropped == {} and loss.missing == {} and loss.notes == []


def _corrupt(data: bytes, at: int) -> bytes:
    damaged = bytearray(data)
    damaged[at] ^= 0x01
    return bytes(damaged)


@pytest.mark.parametrize("where", ["crc-field", "compressed-data"])
def test_a_corrupt_middle_chunk_costs_exactly_that_chunk(tmp_path, written, where):
    session, data, chunks, everything = written
    k = len(chunks) // 2
    bad = chunks[k]
    at = bad.start + CRC_AT if where == "crc-field" else (bad.start + bad.end) // 2
    path = tmp_path / "bad_chunk.mcap"
    path.write_bytes(_corrupt(data, at))
    back = read_session(path, raw_bytes=True)
    assert_same_messages(session_messages(back), without(everything, bad.logs))
    loss = back.loss
    assert loss is not None
    assert [(o, n) for o, n, _ in loss.regions] == [(bad.start, bad.end - bad.start)]
    if where == "crc-field":
        assert loss.reason == CRC_MISMATCH
    else:  # zstd's own check or the CRC: either way that chunk
        assert loss.reason.startswith("corrupt chunk")
    assert loss.complete_chunks == len(chunks) - 1
    # the summary (its own CRC intact) says how many messages of each topic are missing
    assert loss.missing == {t: len(logs) for t, logs in bad.logs.items()}
    assert loss.dropped == {} and loss.notes == []


# byte offsets inside a message index record: opcode 1, length 8, channel id 2, entries length 4,
# then entries of (log time 8, offset 8)
INDEX_BYTES = {
    "channel-id": 9,
    "entries-length": 11,
    "first-log-time": 15,
    "first-offset": 23,
    "later-offset-high-byte": 15 + 16 * 5 + 8 + 3,
}


@pytest.mark.parametrize("field", list(INDEX_BYTES))
def test_a_flipped_message_index_byte_loses_and_invents_nothing(tmp_path, written, field):
    session, data, chunks, everything = written
    k = len(chunks) // 2
    at = chunks[k].index_at[topics.IMU] + INDEX_BYTES[field]
    path = tmp_path / "bad_index.mcap"
    path.write_bytes(_corrupt(data, at))
    back = read_session(path, raw_bytes=True)
    # the chunk's own records were read: every message, exactly as written, and no other
    assert_same_messages(session_messages(back), everything)
    np.testing.assert_array_equal(back.imu.specific_force, session.imu.specific_force)
    loss = back.loss
    assert loss is not None and loss.regions == [] and loss.dropped == {}
    assert loss.missing == {} and loss.notes == [INDEX_NOTE]
    assert loss.complete_chunks == len(chunks)


def test_a_duplicated_chunk_is_read_once_and_reported(tmp_path, written):
    """The middle chunk and its message indexes written twice in a row (a copy tool that
    retried): every message once, and a note saying a duplicate was skipped."""
    session, data, chunks, everything = written
    k = len(chunks) // 2
    span = data[chunks[k].start : chunks[k + 1].start]  # the chunk and its indexes
    path = tmp_path / "duplicated.mcap"
    path.write_bytes(data[: chunks[k + 1].start] + span + data[chunks[k + 1].start :])
    back = read_session(path, raw_bytes=True)
    assert_same_messages(session_messages(back), everything)
    loss = back.loss
    assert loss is not None and loss.regions == [] and loss.dropped == {} and loss.missing == {}
    assert loss.notes == ["a duplicated chunk was skipped"]
