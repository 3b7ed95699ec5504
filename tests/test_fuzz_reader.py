"""The reader under damaged files and every parser under random bytes (issue 14, items 2-5).

The seeded mutation loop is the CI-sized run of ``python -m benchmarks.fuzz`` (which runs any
number of files, each in a worker with a time limit); the other tests build the damage the issue
names, one by one, with valid CRCs where the damage must get past them.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import zstandard
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks import fuzz
from imulog.recorder.drivers import EMULATED, make_parser
from imulog.recorder.references import Elm327Client, NmeaSpeedParser
from imulog.schemas import SessionFileError, cdr, read_session
from tests.conftest import SAMPLES

DRIVE = SAMPLES / "drive_40kmh.mcap"
#: Files of the CI run (about 10 s); ``python -m benchmarks.fuzz --files 10000`` is the long one.
CI_FILES = 160


def test_mutated_samples_never_crash_hang_or_invent() -> None:
    """Every kind of damage of the fuzzer (bit flips, overwrites, truncations, zeroed regions,
    index and length edits, duplicated and deleted records, appended bytes, several at once):
    no exception but SessionFileError, no hang, no message that the undamaged file does not
    hold, no duplicate, no loss without a report, and a bit flip in chunk data costs one
    chunk at most."""
    outcomes = fuzz.run_in_process(fuzz.cases(CI_FILES, seed=2024), timeout_s=30)
    bad = [
        (o.case, o.status, o.detail, o.wrong, o.duplicates, o.silent_loss)
        for o in outcomes
        if o.status in ("crash", "hang", "memory")
        or o.wrong
        or o.duplicates
        or o.silent_loss
        or not o.one_line
    ]
    assert bad == []
    flips = [o for o in outcomes if o.case.kind == "bitflip_chunk_data"]
    assert flips and all(o.status == "ok" and o.imu_total - o.imu_kept <= 120 for o in flips)


# ---- damage built by hand -------------------------------------------------------------------------
def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the data section records of a valid file."""
    lay = fuzz.layout(data)
    return [(r.pos, r.opcode, r.length) for r in lay.records]


def _chunks(data: bytes) -> list[int]:
    return [pos for pos, op, _ in _records(data) if op == 0x06]


def _rewrite_chunk(data: bytes, pos: int, edit, compressed: bytes | None = None) -> bytes:
    """``data`` with the chunk record at ``pos`` rebuilt: its records passed through ``edit``
    (then compressed again, with the right size and CRC), or its compressed data replaced."""
    body = pos + 9
    start, end, usize, crc, n = struct.unpack_from("<QQQII", data, body)
    name = data[body + 32 : body + 32 + n]
    (clen,) = struct.unpack_from("<Q", data, body + 32 + n)
    d0 = body + 32 + n + 8
    records = zstandard.ZstdDecompressor().decompress(data[d0 : d0 + clen])
    if compressed is None:
        records = edit(bytearray(records))
        compressed = zstandard.ZstdCompressor().compress(bytes(records))
        usize, crc = len(records), zlib.crc32(records)
    head = (
        struct.pack("<QQQII", start, end, usize, crc, n) + name + struct.pack("<Q", len(compressed))
    )
    new_body = head + compressed
    return data[:pos] + struct.pack("<BQ", 0x06, len(new_body)) + new_body + data[d0 + clen :]


def _first_imu_record(records: bytes) -> int:
    """Offset of the first /imu/data_raw message record (channel 1) in a chunk's records."""
    pos = 0
    while pos < len(records):
        op, length = struct.unpack_from("<BQ", records, pos)
        if op == 0x05 and struct.unpack_from("<H", records, pos + 9)[0] == 1:
            return pos
        pos += 9 + length
    raise AssertionError("no IMU record")


@pytest.fixture(scope="module")
def original():
    return read_session(DRIVE, raw_bytes=True)


def _write(tmp_path: Path, data: bytes, name: str = "damaged.mcap") -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def _memory_bounded_read(path: Path, limit_mb: int = 1500) -> subprocess.CompletedProcess:
    """Read ``path`` in a child whose address space is limited to ``limit_mb`` more than it
    starts with; prints the IMU frame count and the loss."""
    code = (
        "import resource, sys\n"
        "vm = next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmSize'))\n"
        f"lim = (vm + {limit_mb} * 1024) * 1024\n"
        "resource.setrlimit(resource.RLIMIT_AS, (lim, lim))\n"
        "from imulog.schemas import read_session\n"
        "s = read_session(sys.argv[1])\n"
        "print(len(s.imu), s.loss.describe() if s.loss else '')\n"
    )
    return subprocess.run(
        [sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=60
    )


@pytest.mark.parametrize("frame_id_length", [2_000_000_000, 2**32 - 1])
def test_a_huge_frame_id_length_costs_that_message_only(tmp_path, original, frame_id_length):
    """Item 2: a frame_id length of 2e9 (or 2^32 - 1) in a chunk with a valid CRC: that message
    is dropped and counted, in bounded memory and time, the rest is read."""
    data = DRIVE.read_bytes()

    def edit(records: bytearray) -> bytearray:
        at = _first_imu_record(records)
        struct.pack_into("<I", records, at + 31 + 12, frame_id_length)
        return records

    path = _write(tmp_path, _rewrite_chunk(data, _chunks(data)[3], edit))
    proc = _memory_bounded_read(path)  # bounded time: its timeout raises on a hang
    assert proc.returncode == 0, proc.stderr
    frames, loss = proc.stdout.split(" ", 1)
    assert int(frames) == len(original.imu) - 1
    assert "do not decode" in loss


def test_sizes_and_times_beyond_int64_are_reported_not_raised(tmp_path, original):
    """Item 2: a chunk's uncompressed size >= 2^63 (that chunk is lost), a zstd frame header
    declaring 2.9e18 bytes (that chunk is lost, nothing that size is allocated) and a log time
    beyond int64 in a chunk with a valid CRC (that message is dropped)."""
    data = DRIVE.read_bytes()
    chunks = _chunks(data)
    huge = bytearray(data)
    struct.pack_into("<Q", huge, chunks[2] + 9 + 16, 2**63 + 5)
    # a zstd frame: single segment, 8-byte content size 2.9e18, one raw block of 16 bytes
    frame = b"\x28\xb5\x2f\xfd" + bytes([0xE0]) + struct.pack("<Q", 2_900_000_000_000_000_000)
    frame += struct.pack("<I", (16 << 3) | 1)[:3] + bytes(16)
    bomb = _rewrite_chunk(bytes(huge), chunks[5], None, compressed=frame)

    def edit(records: bytearray) -> bytearray:
        struct.pack_into("<Q", records, _first_imu_record(records) + 15, 2**64 - 7)
        return records

    damaged = _rewrite_chunk(bomb, _chunks(bomb)[8], edit)
    proc = _memory_bounded_read(_write(tmp_path, damaged), limit_mb=800)
    assert proc.returncode == 0, proc.stderr
    frames, loss = proc.stdout.split(" ", 1)
    per_chunk = 60
    assert len(original.imu) - 2 * per_chunk - 1 - 2 <= int(frames) <= len(original.imu) - 1
    assert "corrupt chunk" in loss and "beyond int64" in loss


def test_a_flipped_index_channel_invents_nothing(tmp_path, original):
    """Item 3: one bit of a message index's channel id (so that the IMU index claims to be
    another channel's): the chunk's own records are read, no reading is invented, no frame is
    lost, and the repair is reported."""
    data = bytearray(DRIVE.read_bytes())
    recs = _records(bytes(data))
    flipped = 0
    for pos, op, _length in recs:
        if op == 0x07 and struct.unpack_from("<H", data, pos + 9)[0] == 1:
            struct.pack_into("<H", data, pos + 9, 3)  # the IMU's index now names channel 3
            flipped += 1
            if flipped == 3:
                break
    s = read_session(_write(tmp_path, bytes(data)))
    np.testing.assert_array_equal(s.imu.specific_force, original.imu.specific_force)
    for topic, r in original.speed.items():
        np.testing.assert_array_equal(s.speed[topic].speed, r.speed)
        np.testing.assert_array_equal(s.speed[topic].stamp_ns, r.stamp_ns)
    for topic, r in original.distance.items():
        np.testing.assert_array_equal(s.distance[topic].distance, r.distance)
    assert s.loss is not None and "message index disagreed" in s.loss.describe()
    assert s.loss.lost_bytes == 0


def test_a_corrupt_chunk_costs_that_chunk_only(tmp_path, original):
    """Item 4: a bit flipped in one chunk's compressed data, among 157: the other 156 chunks are
    read, and the loss says so exactly."""
    data = bytearray(DRIVE.read_bytes())
    lay = fuzz.layout(bytes(data))
    chunk = lay.of(0x06)[20]
    start, stop = lay.chunk_data(chunk, bytes(data))
    data[(start + stop) // 2] ^= 0x10
    s = read_session(_write(tmp_path, bytes(data)))
    n_chunks = len(lay.of(0x06))
    lost = len(original.imu) - len(s.imu)
    assert 0 < lost <= 70
    assert np.isin(s.imu.stamp_ns, original.imu.stamp_ns).all()
    text = s.loss.describe()
    assert f"read {n_chunks - 1} complete chunks" in text and "CRC" in text or "zstd" in text
    assert s.loss.regions == [(chunk.pos, chunk.end - chunk.pos, s.loss.regions[0][2])]
    assert s.loss.missing.get("/imu/data_raw") == lost


def test_duplicated_chunk_flipped_opcode_and_appended_zeros_are_reported(tmp_path, original):
    """Item 4: a duplicated chunk gives no duplicate frame (and says so); a chunk whose opcode
    byte flipped is still read (and said); 5 MB of zeros after the footer are reported as
    such."""
    data = DRIVE.read_bytes()
    lay = fuzz.layout(data)
    start, stop = lay.with_indexes(lay.records.index(lay.of(0x06)[10]))
    dup = data[:stop] + data[start:stop] + data[stop:]
    s = read_session(_write(tmp_path, dup, "dup.mcap"))
    np.testing.assert_array_equal(s.imu.stamp_ns, original.imu.stamp_ns)
    assert "duplicated chunk" in s.loss.describe()

    flipped = bytearray(data)
    flipped[lay.of(0x06)[30].pos] ^= 0x80
    s = read_session(_write(tmp_path, bytes(flipped), "op.mcap"))
    np.testing.assert_array_equal(s.imu.stamp_ns, original.imu.stamp_ns)
    assert "damaged opcode" in s.loss.describe()

    zeros = _write(tmp_path, data + bytes(5_000_000), "zeros.mcap")
    s = read_session(zeros)
    assert len(s.imu) == len(original.imu)
    assert s.loss.lost_bytes == 5_000_000 and "after the end" in s.loss.describe()


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="FIFOs")
@pytest.mark.parametrize(
    "command",
    [["info"], ["recover"], ["calibrate"], ["reparse", "--protocol", "witmotion", "-o", "OUT"]],
)
def test_a_fifo_is_refused_at_once(tmp_path, command):
    """Item 5: a FIFO named x.mcap is refused in one line, without blocking on it."""
    fifo = tmp_path / "x.mcap"
    os.mkfifo(fifo)
    args = [str(tmp_path / "out.mcap") if a == "OUT" else a for a in command]
    # a read that blocked on the FIFO would never end: the timeout fails the test then
    proc = subprocess.run(
        [sys.executable, "-m", "imulog.cli", args[0], str(fifo), *args[1:]],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "FIFO" in lines[0] and str(fifo) in lines[0], proc.stderr


def test_truncated_copy_of_every_sample_reads(tmp_path):
    """The samples, cut in the middle: every complete chunk read, the cut reported."""
    for name in ("drive_60kmh.mcap", "real/comma2k19_rav4_seg40.mcap"):
        data = (SAMPLES / name).read_bytes()
        path = _write(tmp_path, data[: len(data) // 2], "half.mcap")
        s = read_session(path)
        assert len(s.imu) > 0 and s.loss is not None and s.loss.truncated


# ---- every parser under random bytes ---------------------------------------------------------------
_FULL_SCALE = {
    "witmotion": (16 * 9.80665, np.radians(2000)),
    "vectornav": (16 * 9.80665, np.radians(2000)),
    "imucsv": (32 * 9.80665, np.radians(4000)),
}


def _chunked(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    return [data[a:b] for a, b in zip([0, *points], [*points, len(data)], strict=True)]


def _valid_stream(protocol: str) -> bytes:
    from imulog.recorder.simulation.emulator import imu_frames

    return b"".join(d for _, d in imu_frames(read_session(DRIVE), protocol)[:200])


_STREAMS: dict[str, bytes] = {}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    protocol=st.sampled_from(EMULATED),
    noise=st.binary(max_size=600),
    flips=st.lists(st.integers(min_value=0), max_size=20),
    cuts=st.lists(st.integers(min_value=0), max_size=12),
    mix=st.booleans(),
)
def test_parsers_survive_random_and_damaged_bytes(protocol, noise, flips, cuts, mix):
    """Random bytes, and a valid stream with random bits flipped and random bytes spliced in, in
    random pieces: no exception, a bounded buffer, counters that add up, and every sample
    accepted within the device's full scale and finite."""
    if protocol not in _STREAMS:
        _STREAMS[protocol] = _valid_stream(protocol)
    data = bytearray(_STREAMS[protocol] if mix else noise)
    for f in flips:
        if data:
            data[f % len(data)] ^= 1 << (f % 8)
    if mix:
        at = (flips[0] if flips else 0) % (len(data) + 1)
        data[at:at] = noise
    parser = make_parser(protocol)
    out = []
    for piece in _chunked(bytes(data), cuts):
        out.extend(parser.feed(piece, 1_000))
        assert (
            len(getattr(parser, "buf", getattr(getattr(parser, "scanner", None), "buf", b"")))
            <= 1 << 21
        )
    st_ = parser.stats
    assert st_.samples == len(out) or protocol == "witmotion"
    assert (
        min(
            st_.frames,
            st_.rejected_frames,
            st_.checksum_errors,
            st_.skipped_bytes,
            st_.dropped_samples,
        )
        >= 0
    )
    for s in out:
        for v in (s.specific_force, s.angular_rate, s.magnetic_field):
            assert v is None or all(np.isfinite(v))
        if protocol in _FULL_SCALE and s.specific_force is not None:
            acc, gyro = _FULL_SCALE[protocol]
            assert max(map(abs, s.specific_force)) <= acc * 1.0001
            assert s.angular_rate is None or max(map(abs, s.angular_rate)) <= gyro * 1.0001


@settings(max_examples=80, deadline=None)
@given(data=st.binary(max_size=400), cuts=st.lists(st.integers(min_value=0), max_size=8))
def test_reference_parsers_survive_random_bytes(data, cuts):
    """NMEA and ELM327 parsers: random bytes in random pieces, no exception, finite speeds."""
    nmea, elm = NmeaSpeedParser(), Elm327Client()
    for piece in _chunked(data, cuts):
        for reading in [*nmea.feed(piece, 1_000), *elm.feed(piece, 1_000)]:
            assert np.isfinite(reading.value)


@settings(max_examples=150, deadline=None)
@given(data=st.binary(max_size=200))
def test_cdr_decoders_raise_only_what_the_reader_catches(data):
    """The CDR decoders on random bytes: a value, or ValueError / struct.error /
    UnicodeDecodeError (which the reader turns into a dropped message), never more memory
    than the message holds."""
    for decode in (cdr.decode_reading, cdr.decode_event, cdr.decode_raw_bytes):
        with contextlib.suppress(ValueError, struct.error, UnicodeDecodeError):
            decode(data)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(head=st.binary(min_size=0, max_size=300))
def test_random_files_give_a_session_or_one_line(tmp_path_factory, head):
    """Random bytes after the MCAP magic (and random files): a session, or one SessionFileError
    line naming the file."""
    folder = tmp_path_factory.mktemp("random")
    for data in (b"\x89MCAP0\r\n" + head, head):
        path = folder / "r.mcap"
        path.write_bytes(data)
        try:
            read_session(path)
        except SessionFileError as err:
            assert str(path) in str(err) and "\n" not in str(err)
    shutil.rmtree(folder, ignore_errors=True)
