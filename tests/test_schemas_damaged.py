"""Truncated files read up to their last complete chunk; bad files give one-line errors."""

from __future__ import annotations

import struct
import subprocess
import sys

import numpy as np
import pytest
from conftest import make_session

from imulog.schemas import SessionFileError, read_session, write_session

OP_CHUNK = 0x06


def chunk_ends(data: bytes) -> list[int]:
    """File offsets just past each chunk record, with its message indexes."""
    pos, ends, last_chunk_end = 8, [], None
    while pos + 9 <= len(data):
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if opcode == 0x0F:  # data end
            break
        if opcode != 0x07 and last_chunk_end is not None:
            ends.append(last_chunk_end)
            last_chunk_end = None
        pos += 9 + length
        if opcode in (OP_CHUNK, 0x07):
            last_chunk_end = pos
    if last_chunk_end is not None:
        ends.append(last_chunk_end)
    return ends


def test_truncated_at_random_offsets_loads_every_complete_chunk(tmp_path):
    session = make_session(n=3000)
    full = tmp_path / "full.mcap"
    write_session(full, session, chunk_seconds=1.0)
    data = full.read_bytes()
    ends = chunk_ends(data)
    assert len(ends) >= 40
    rng = np.random.default_rng(20)
    cut_path = tmp_path / "cut.mcap"
    for cut in rng.integers(ends[0], len(data) - 1, 20).tolist():
        cut_path.write_bytes(data[:cut])
        back = read_session(cut_path)
        complete = [e for e in ends if e <= cut]
        # Every frame in a chunk that ended before the cut is there, in order and exact.
        expected = sum(1 for _ in complete) * 60  # 1 s chunks of 60 Hz IMU frames
        n = len(back.imu)
        assert n >= min(expected, len(session.imu)) - 60
        np.testing.assert_array_equal(back.imu.specific_force, session.imu.specific_force[:n])
        np.testing.assert_array_equal(back.imu.stamp_ns, session.imu.stamp_ns[:n])
        assert back.loss is not None and back.loss.lost_bytes == cut - back.loss.offset
        assert back.loss.complete_chunks >= len(complete) - 1
        assert "truncated" in back.loss.describe()


def test_truncated_exactly_after_a_chunk_keeps_all_its_frames(tmp_path):
    session = make_session(n=1200)
    full = tmp_path / "full.mcap"
    write_session(full, session, chunk_seconds=1.0)
    data = full.read_bytes()
    end = chunk_ends(data)[4]
    for cut in (
        end,
        end - 3,
        end + 9,
    ):  # after its indexes, inside its indexes, after the next header
        (tmp_path / "cut.mcap").write_bytes(data[:cut])
        back = read_session(tmp_path / "cut.mcap")
        assert len(back.imu) >= 4 * 60
        np.testing.assert_array_equal(
            back.imu.angular_rate, session.imu.angular_rate[: len(back.imu)]
        )


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "empty file"),
        (b"time,ax,ay,az\n0,1,2,3\n", "not an MCAP file"),
        (b"\x89MCAP0\r\n", "no /imu/data_raw topic"),
    ],
)
def test_bad_files_give_one_line_errors(tmp_path, content, message):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(SessionFileError, match=message) as info:
        read_session(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_wrong_schema_on_the_imu_topic(tmp_path):
    path = tmp_path / "wrong.mcap"
    wrong_schema_file(path)
    with pytest.raises(SessionFileError, match="expected sensor_msgs/msg/Imu"):
        read_session(path)


def wrong_schema_file(path):
    from mcap_ros2.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("std_msgs/msg/String", "string data\n")
        w.write_message("/imu/data_raw", schema, {"data": "hello"}, log_time=1)
        w.finish()


@pytest.mark.parametrize(
    "content", [b"", b"not mcap at all", b"\x89MCAP0\r\n\x01\x05", "wrong schema"]
)
def test_cli_reports_bad_files_without_traceback(tmp_path, content):
    bad = tmp_path / "bad.mcap"
    if content == "wrong schema":
        wrong_schema_file(bad)
    else:
        bad.write_bytes(content)
    good = tmp_path / "good.mcap"
    write_session(good, make_session(n=120))
    result = subprocess.run(
        [sys.executable, "-m", "imulog.cli", "info", str(bad), str(good)],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"imulog: error: {bad}: ")
    assert str(good) in result.stdout  # the good file is still shown


def test_foreign_topics_are_ignored_and_a_wrong_reference_type_is_named(tmp_path):
    from mcap_ros2.writer import Writer

    from imulog.schemas import topics
    from imulog.schemas.definitions import schema_text

    def write(path, odometer_type):
        with open(path, "wb") as f:
            w = Writer(f)
            imu = w.register_msgdef(topics.IMU_TYPE, schema_text(topics.IMU_TYPE))
            text = w.register_msgdef("std_msgs/msg/String", "string data\n")
            other = w.register_msgdef(odometer_type, schema_text(odometer_type))
            header = {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": "imu_link"}
            w.write_message(
                topics.IMU,
                imu,
                {"header": header, "linear_acceleration": {"x": 1.0, "y": 2.0, "z": 3.0}},
                log_time=1,
            )  # noqa: E501
            w.write_message("/camera/caption", text, {"data": "a foreign topic"}, log_time=2)
            plain = {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": ""}
            msg = {"header": plain, "kind": "note", "label": "", "text": "x"}
            if odometer_type == topics.DISTANCE_TYPE:
                msg = {"header": plain, "distance": 5.0, "resolution": 100.0, "source": "s"}
            w.write_message(topics.ODOMETER, other, msg, log_time=3)
            w.finish()

    good = tmp_path / "good.mcap"
    write(good, topics.DISTANCE_TYPE)
    s = read_session(good)
    assert s.distance[topics.ODOMETER].distance.tolist() == [5.0]
    bad = tmp_path / "bad.mcap"
    write(bad, topics.EVENT_TYPE)  # an Event on the odometer topic
    with pytest.raises(SessionFileError, match="/vehicle/odometer has schema"):
        read_session(bad)


def test_a_message_index_that_lists_no_message_is_ignored(tmp_path):
    """Index records with no entries (legal MCAP; mcap's own writer writes none such) after
    every chunk, for every channel id and one that does not exist: the same session as without."""
    session = make_session(n=1200)
    path = tmp_path / "plain.mcap"
    write_session(path, session, chunk_seconds=1.0)
    data = path.read_bytes()
    # a message index record: opcode, length, then u16 channel id and u32 entries length 0
    empty = b"".join(struct.pack("<BQHI", 0x07, 6, cid, 0) for cid in (*range(8), 999))
    padded = bytearray()
    last = 0
    for end in chunk_ends(data):
        padded += data[last:end] + empty
        last = end
    padded += data[last:]
    other = tmp_path / "with_empty_indexes.mcap"
    other.write_bytes(bytes(padded))
    a, b = read_session(path), read_session(other)
    assert len(chunk_ends(data)) > 3 and len(b.imu) == len(a.imu) == 1200
    for name in ("stamp_ns", "specific_force", "angular_rate", "log_ns"):
        np.testing.assert_array_equal(getattr(b.imu, name), getattr(a.imu, name))
    np.testing.assert_array_equal(b.mag.magnetic_field, a.mag.magnetic_field)


def test_a_first_chunk_whose_index_entries_all_point_outside_it_reads_head_only(tmp_path):
    """Every message-index entry of the first chunk spoiled (offsets past the chunk): the
    entries are refused and the chunk is walked, in a whole read and in the head-only read that
    ``imulog process`` inspects a file with (which failed with "boolean index did not match")."""
    session = make_session(n=1200)
    path = tmp_path / "bad_index.mcap"
    write_session(path, session, chunk_seconds=1.0)
    data = bytearray(path.read_bytes())
    pos = 8
    while data[pos] != OP_CHUNK:  # records before the first chunk
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    spoiled = 0
    while data[pos] == 0x07:  # its message indexes: u16 channel, u32 byte length, (time, offset)s
        (entries,) = struct.unpack_from("<I", data, pos + 11)
        for e in range(entries // 16):
            struct.pack_into("<Q", data, pos + 15 + 16 * e + 8, 2**40)
            spoiled += 1
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    path.write_bytes(bytes(data))
    whole, head = read_session(path), read_session(path, head_only=True)
    assert spoiled > 0 and len(whole.imu) == 1200 and 0 < len(head.imu) < 1200
    np.testing.assert_array_equal(whole.imu.stamp_ns, session.imu.stamp_ns)
    np.testing.assert_array_equal(head.imu.stamp_ns, session.imu.stamp_ns[: len(head.imu)])
    np.testing.assert_array_equal(
        head.imu.specific_force, session.imu.specific_force[: len(head.imu)]
    )
