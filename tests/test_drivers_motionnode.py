"""MotionNode Sensor stream over TCP: description skipped, units, chunking, bad messages."""

from __future__ import annotations

import math
import struct

import pytest

from imulog.recorder.drivers.motionnode import (
    MotionNodeParser,
    decode_sensor_payload,
    encode_message,
    encode_motionnode,
    encode_motionnode_description,
)


def _element(node: int, vals: list[float]) -> bytes:
    return struct.pack("<I9f", node, *vals)


def test_hand_built_payload_units() -> None:
    # a = (0, 0, 1) g, m = (20, -5, 40) uT, g = (90, 0, -180) deg/s; all exact in float32
    payload = _element(1, [0, 0, 1, 20, -5, 40, 90, 0, -180])
    ((node, acc, mag, gyro),) = decode_sensor_payload(payload)
    assert node == 1
    assert acc == (0.0, 0.0, 9.80665)
    assert mag == pytest.approx((20e-6, -5e-6, 40e-6))
    assert gyro == pytest.approx((math.pi / 2, 0.0, -math.pi))


def test_description_is_skipped_and_chunks_reassembled() -> None:
    stream = encode_motionnode_description("<?xml version='1.0'?><node id='1'/>") + b"".join(
        encode_motionnode([(1, (0.0, 0.0, 9.80665 * k), (0.0, 0.0, 0.1), (1e-5, 0.0, 0.0))])
        for k in range(1, 6)
    )
    p = MotionNodeParser()
    out = [s for i in range(0, len(stream), 7) for s in p.feed(stream[i : i + 7], i)]
    assert [round(s.specific_force[2] / 9.80665, 5) for s in out] == [1, 2, 3, 4, 5]
    assert out[0].angular_rate == pytest.approx((0, 0, 0.1))
    assert out[0].magnetic_field == pytest.approx((1e-5, 0, 0))
    assert p.stats.frames == 5 and p.stats.rejected_frames == 0


def test_other_nodes_counted_not_emitted() -> None:
    msg = encode_motionnode(
        [(1, (0, 0, 9.8), (0, 0, 0), (0, 0, 0)), (2, (1, 0, 0), (0, 0, 0), (0, 0, 0))]
    )
    p = MotionNodeParser()
    out = p.feed(encode_motionnode_description() + msg + msg, 0)
    assert len(out) == 2 and p.other_nodes == 2
    p2 = MotionNodeParser(node_id=2)
    out2 = p2.feed(encode_motionnode_description() + msg, 0)
    assert out2[0].specific_force[0] == pytest.approx(1.0)


def test_bad_payloads_rejected() -> None:
    p = MotionNodeParser()
    nan = struct.pack("<I9f", 1, *([float("nan")] * 9))
    stream = encode_motionnode_description() + encode_message(b"abc") + encode_message(nan)
    assert p.feed(stream, 0) == []
    assert p.stats.rejected_frames == 2


def test_implausible_length_resyncs_and_buffer_bounded() -> None:
    p = MotionNodeParser()
    p.feed(encode_motionnode_description(), 0)
    good = encode_motionnode([(1, (0, 0, 9.8), (0, 0, 0), (0, 0, 0))])
    out = p.feed(b"\xff\xff\xff\xff" + good, 0)
    assert len(out) == 1 and p.stats.skipped_bytes == 4
    for _ in range(100):
        p.feed(b"\xff" * 1000, 0)
        assert len(p.buf) < 4
