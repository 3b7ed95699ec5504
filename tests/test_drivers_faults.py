"""One fault suite over the serial drivers: 1 % of the bytes of a long stream get a random bit
flipped, the stream arrives in random chunks, and the parser's output is held against the clean
values.

What an 8-bit checksum can promise, and what is asserted:

- no accepted value differs from the clean value, except where the corrupted frame still passes
  its checksum (two flips that cancel in the XOR/sum: the test finds those frames itself, by
  recomputing the checksum of the corrupted bytes) - at most that many wrong values;
- no sample mixes values of two different device samples;
- back in sync within one frame: every frame whose bytes arrived intact is accepted (for WitMotion,
  whose resync looks one byte ahead, also the next frame's first byte must be intact).
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass

import pytest

from imulog.recorder.drivers import (
    ImuCsvParser,
    VectornavParser,
    WitmotionParser,
    encode_imucsv,
    encode_vectornav_ymr,
    encode_witmotion,
)
from imulog.recorder.drivers.base import Parser
from imulog.recorder.drivers.checksums import split_checked, sum8

N = 4000


@dataclass
class Frame:
    start: int
    end: int  # exclusive; for lines: up to and including CR
    sample: int  # index of the device sample
    field: str | None  # which ImuSample field it carries ("acc", "gyro", "mag", "all"), or None
    lookahead: bool = False  # acceptance also needs the next byte intact


def _rand_vec(rng: random.Random, scale: float) -> tuple[float, float, float]:
    return (rng.uniform(-scale, scale), rng.uniform(-scale, scale), rng.uniform(-scale, scale))


def build_witmotion(rng: random.Random) -> tuple[bytes, list[Frame]]:
    out, frames = bytearray(), []
    for k in range(N):
        run = encode_witmotion(
            _rand_vec(rng, 30.0),
            _rand_vec(rng, 5.0),
            _rand_vec(rng, 3e-3),
            angle_deg=_rand_vec(rng, 170.0),
            temperature_c=rng.uniform(20, 30),
        )
        for f, field in enumerate(("acc", "gyro", None, "mag")):
            s = len(out) + 11 * f
            frames.append(Frame(s, s + 11, k, field, lookahead=True))
        out += run
    return bytes(out), frames


def build_vectornav(rng: random.Random) -> tuple[bytes, list[Frame]]:
    out, frames = bytearray(), []
    for k in range(N):
        line = encode_vectornav_ymr(
            _rand_vec(rng, 179.0),
            _rand_vec(rng, 5e-5),
            _rand_vec(rng, 30.0),
            _rand_vec(rng, 5.0),
            checksum="xor" if k % 2 else "crc",
        )
        frames.append(Frame(len(out), len(out) + len(line) - 1, k, "all"))
        out += line
    return bytes(out), frames


def build_imucsv(rng: random.Random, checksum: str = "xor") -> tuple[bytes, list[Frame]]:
    out, frames = bytearray(b"imulog sketch ready\r\n"), []
    for k in range(N):
        line = encode_imucsv(
            k,
            10_000 * k,
            _rand_vec(rng, 30.0),
            _rand_vec(rng, 5.0),
            _rand_vec(rng, 5e-5),
            checksum=checksum,
        )
        frames.append(Frame(len(out), len(out) + len(line) - 1, k, "all"))
        out += line
    return bytes(out), frames


def wit_passes(b: bytes) -> bool:
    return b[0] == 0x55 and 0x50 <= b[1] <= 0x5F and sum8(b[:10]) == b[10]


def line_passes(b: bytes) -> bool:
    return split_checked(b.rstrip(b"\r"), allow_crc16=True)[1] == "ok"


CASES: dict[
    str,
    tuple[
        Callable[[random.Random], tuple[bytes, list[Frame]]],
        Callable[[], Parser],
        Callable[[bytes], bool],
    ],
] = {
    "witmotion": (build_witmotion, WitmotionParser, wit_passes),
    "vectornav": (build_vectornav, VectornavParser, line_passes),
    "imucsv": (build_imucsv, ImuCsvParser, line_passes),
    "imucsv_crc": (lambda rng: build_imucsv(rng, "crc"), ImuCsvParser, line_passes),
}


def corrupt(stream: bytes, rng: random.Random, rate: float = 0.01) -> tuple[bytes, set[int]]:
    data = bytearray(stream)
    where = set(rng.sample(range(len(data)), int(rate * len(data))))
    for i in where:
        data[i] ^= 1 << rng.randrange(8)
    return bytes(data), where


def feed_chunks(parser: Parser, data: bytes, rng: random.Random) -> list:
    out, i = [], 0
    while i < len(data):
        n = rng.randint(1, 200)
        out += parser.feed(data[i : i + n], i)
        i += n
    return out


def fields_of(s) -> dict[str, tuple]:
    d = {"acc": s.specific_force, "gyro": s.angular_rate, "mag": s.magnetic_field}
    return {k: v for k, v in d.items() if v is not None}


@pytest.mark.parametrize("protocol", list(CASES))
@pytest.mark.parametrize("seed", [1, 2])
def test_one_percent_bit_flips(protocol: str, seed: int) -> None:
    build, make, passes = CASES[protocol]
    rng = random.Random(seed)
    clean, frames = build(rng)
    reference = make().feed(clean, 0)
    assert len(reference) == N
    index = {(k, v): i for i, s in enumerate(reference) for k, v in fields_of(s).items()}

    bad, where = corrupt(clean, rng)
    parser = make()
    out = feed_chunks(parser, bad, rng)

    # frames whose corruption their checksum cannot see
    undetectable = 0
    hit_frames = [f for f in frames if any(i in where for i in range(f.start, f.end))]
    for f in hit_frames:
        if passes(bad[f.start : f.end]):
            undetectable += 1

    accepted: set[tuple[int, str]] = set()
    wrong = 0
    for s in out:
        ks = set()
        for name, v in fields_of(s).items():
            k = index.get((name, v))
            if k is None:
                wrong += 1
            else:
                ks.add(k)
                accepted.add((k, name))
        assert len(ks) <= 1, f"a sample mixes device samples {ks}"
    assert wrong <= undetectable * 3, (wrong, undetectable)

    intact = [
        f
        for f in frames
        if f.field is not None
        and not any(i in where for i in range(f.start, f.end + (1 if f.lookahead else 0)))
    ]
    missing = [
        f
        for f in intact
        if not all(
            (f.sample, n) in accepted
            for n in (("acc", "gyro", "mag") if f.field == "all" else (f.field,))
        )
    ]
    assert missing == []
    seqs = [s.seq for s in out if s.seq is not None]
    assert seqs == sorted(set(seqs))  # unwrapped seq stays strictly increasing
    assert parser.stats.checksum_errors > 0
    print(
        f"{protocol} seed {seed}: {len(hit_frames)} frames hit, {undetectable} undetectable, "
        f"{wrong} wrong values accepted, {len(out)} samples"
    )


@pytest.mark.parametrize("protocol", list(CASES))
def test_single_byte_corruption_never_accepted(protocol: str) -> None:
    """One flipped bit in a frame is always caught (XOR, sum and CRC all see it)."""
    build, make, _ = CASES[protocol]
    rng = random.Random(7)
    clean, frames = build(rng)
    reference = make().feed(clean, 0)
    values = {v for s in reference for v in fields_of(s).values()}
    data = bytearray(clean)
    for f in frames[::3]:  # one flip in every third frame
        i = rng.randrange(f.start, f.end)
        data[i] ^= 1 << rng.randrange(8)
    out = feed_chunks(make(), bytes(data), rng)
    assert all(v in values for s in out for v in fields_of(s).values())
    assert len(out) >= N // 2
