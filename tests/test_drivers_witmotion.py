"""WitMotion binary: README test vectors, runs, encoder round trip, resync, bounded buffer."""

from __future__ import annotations

import math

import pytest

from imulog.recorder.drivers.witmotion import (
    DEFAULT_MAG_SCALE_T,
    WitmotionParser,
    decode_frame,
    encode_frame,
    encode_witmotion,
)

G = 9.80665
# shared/protocols/README.md, "WitMotion binary": frame -> stated value.
ACC_1G = bytes.fromhex("55 51 00 00 00 00 00 08 80 0C 3A")
GYRO_10 = bytes.fromhex("55 52 A4 00 5C FF 00 00 80 0C 32")
ANGLE = bytes.fromhex("55 53 1C 07 72 FC 00 40 00 00 79")
MAG = bytes.fromhex("55 54 68 01 69 00 7A 00 80 0C 81")
TIME = bytes.fromhex("55 50 18 06 0F 0C 1E 2D F4 01 1E")
T_2024 = 1_718_454_645_500_000_000  # 2024-06-15T12:30:45.500Z


def test_acc_vector_is_plus_one_g_at_32_c() -> None:
    f = decode_frame(ACC_1G)
    assert f.values == (0.0, 0.0, pytest.approx(G, abs=1e-12))
    assert f.extra == pytest.approx(32.0)


def test_gyro_vector_is_10_01_deg_s() -> None:
    f = decode_frame(GYRO_10)
    deg = [math.degrees(v) for v in f.values]
    assert deg == [pytest.approx(10.01, abs=0.005), pytest.approx(-10.01, abs=0.005), 0.0]
    assert f.extra == pytest.approx(32.0)


def test_angle_vector() -> None:
    f = decode_frame(ANGLE)
    assert f.values == (
        pytest.approx(10.0, abs=0.01),
        pytest.approx(-5.0, abs=0.01),
        pytest.approx(90.0, abs=1e-9),
    )


def test_mag_vector_counts_times_scale() -> None:
    f = decode_frame(MAG)
    assert f.values == tuple(pytest.approx(c * DEFAULT_MAG_SCALE_T) for c in (360, 105, 122))
    f2 = decode_frame(MAG, mag_scale_t=1.5e-7)
    assert f2.values[0] == pytest.approx(360 * 1.5e-7)


def test_time_vector() -> None:
    assert decode_frame(TIME).time_ns == T_2024


@pytest.mark.parametrize("frame", [ACC_1G, GYRO_10, ANGLE, MAG, TIME])
def test_one_bit_flip_anywhere_is_rejected(frame: bytes) -> None:
    for i in range(11):
        for bit in range(8):
            bad = bytearray(frame)
            bad[i] ^= 1 << bit
            with pytest.raises(ValueError):
                decode_frame(bytes(bad))


def test_bad_time_field_is_a_rejected_frame() -> None:
    body = bytes([0x55, 0x50, 24, 13, 1, 0, 0, 0, 0, 0])  # month 13
    frame = body + bytes([sum(body) & 0xFF])
    p = WitmotionParser()
    p.feed(frame + ACC_1G + ACC_1G, 0)
    assert p.stats.rejected_frames == 1


def test_run_of_readme_vectors_is_one_sample() -> None:
    p = WitmotionParser()
    run = TIME + ACC_1G + GYRO_10 + ANGLE + MAG
    samples = p.feed(run + run + run, host_ns=7)
    assert len(samples) == 3  # the third is emitted as soon as its 0x54 arrives
    s = samples[0]
    assert s.specific_force == (0.0, 0.0, pytest.approx(G))
    assert s.angular_rate[0] == pytest.approx(math.radians(10.01), abs=1e-4)
    assert s.magnetic_field == tuple(pytest.approx(c * 1e-7) for c in (360, 105, 122))
    assert s.device_time_ns == T_2024
    assert s.temperature_c == pytest.approx(32.0)
    assert s.host_ns == 7
    assert p.stats.frames == 15 and p.stats.samples == 3
    assert p.stats.skipped_bytes == p.stats.checksum_errors == 0


def test_encoder_round_trip_within_one_count() -> None:
    sf, w, m = (0.31, -2.5, 9.79), (0.1, -0.2, 1.5), (2.1e-5, -4.0e-6, -4.3e-5)
    raw = encode_witmotion(sf, w, m, temperature_c=21.37, time_ns=T_2024)
    assert len(raw) == 55
    assert len(encode_witmotion(sf, w, m)) == 44
    p = WitmotionParser()
    (s,) = p.feed(raw + raw[:11], 0)  # the next 0x50 ends the run
    assert s.specific_force == tuple(pytest.approx(v, abs=16 * G / 32768) for v in sf)
    assert s.angular_rate == tuple(pytest.approx(v, abs=math.radians(2000) / 32768) for v in w)
    assert s.magnetic_field == tuple(pytest.approx(v, abs=1e-7) for v in m)
    assert s.temperature_c == pytest.approx(21.37)
    assert s.device_time_ns == T_2024


def test_encoder_clips_at_full_scale() -> None:
    raw = encode_witmotion((1e3, -1e3, 0), (0, 0, 0), (0, 0, 0))
    assert decode_frame(raw[:11]).values[0] == pytest.approx(32767 * 16 * G / 32768)
    assert decode_frame(raw[:11]).values[1] == pytest.approx(-16 * G)


def test_garbage_and_partial_frames_between_good_runs() -> None:
    run = encode_witmotion((1, 2, 3), (0.1, 0.2, 0.3), (1e-5, 2e-5, 3e-5))
    stream = (
        b"\x00\x55\x51\x13garbage\x55"
        + run
        + run[:17]  # a partial run (acc frame + 6 bytes of gyro)
        + b"\xff\x55\x55\x55"
        + run
        + run
    )
    p = WitmotionParser()
    out = p.feed(stream, 0)
    full = [s for s in out if s.angular_rate is not None and s.magnetic_field is not None]
    assert len(full) == 3
    assert p.stats.skipped_bytes > 0


def test_byte_by_byte_feed_equals_one_feed() -> None:
    run = encode_witmotion((1, 2, 3), (0.1, 0.2, 0.3), (1e-5, 2e-5, 3e-5))
    stream = b"\x01\x02" + run * 5
    whole = WitmotionParser().feed(stream, 0)
    p = WitmotionParser()
    pieces = [s for i in range(len(stream)) for s in p.feed(stream[i : i + 1], 0)]
    assert pieces == whole


def test_buffer_stays_bounded_without_frames() -> None:
    p = WitmotionParser()
    fake = encode_frame(0x51, (1, 2, 3, 4))[:10] + b"\x00"  # right header, wrong SUM
    for _ in range(10_000):
        p.feed(b"\x55\x51" + bytes(range(60)) + fake, 0)
        assert len(p.buf) < 12
    assert p.stats.samples == 0
    assert p.stats.checksum_errors >= 10_000


def test_bad_scale_is_refused() -> None:
    with pytest.raises(ValueError, match="mag_scale_t"):
        WitmotionParser(mag_scale_t=0)
