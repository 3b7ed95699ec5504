"""VectorNav ASCII: README test vector in both checksum forms, *XX, encoders, faults."""

from __future__ import annotations

import pytest

from imulog.recorder.drivers.vectornav import (
    VectornavParser,
    decode_sentence,
    encode_vectornav_imu,
    encode_vectornav_ymr,
)

BODY = (
    b"VNYMR,+100.949,-007.330,+000.715,-00.0049,-00.2449,+00.5397,-01.258,-00.100,-09.701,"
    b"-00.000018,+00.001122,-00.000551"
)
XOR = b"$" + BODY + b"*69\r\n"  # shared/protocols/README.md
CRC = b"$" + BODY + b"*C251\r\n"


def _check(s) -> None:
    assert s.specific_force == (-1.258, -0.100, -9.701)
    assert s.angular_rate == (-0.000018, 0.001122, -0.000551)
    assert s.magnetic_field == (
        pytest.approx(-0.0049e-4),
        pytest.approx(-0.2449e-4),
        pytest.approx(0.5397e-4),
    )


@pytest.mark.parametrize("sentence", [XOR, CRC, CRC.lower().replace(b"$vnymr", b"$VNYMR")])
def test_readme_vector(sentence: bytes) -> None:
    p = VectornavParser()
    (s,) = p.feed(sentence, 42)
    _check(s)
    assert s.host_ns == 42
    assert p.stats.frames == 1 and p.stats.skipped_bytes == 0


def test_wrong_checksums_are_counted() -> None:
    p = VectornavParser()
    bad = [b"$" + BODY + cc + b"\r\n" for cc in (b"*68", b"*C252", b"*6", b"*XX", b"*GG", b"")]
    assert p.feed(b"".join(bad), 0) == []
    assert p.stats.checksum_errors == len(bad)


def test_unchecked_xx_only_when_asked() -> None:
    unchecked = b"$" + BODY + b"*XX\r\n"
    assert VectornavParser().feed(unchecked, 0) == []
    (s,) = VectornavParser(accept_unchecked=True).feed(unchecked, 0)
    _check(s)


def test_encoder_reproduces_readme_vector() -> None:
    out = encode_vectornav_ymr(
        (100.949, -7.330, 0.715),
        (-0.0049e-4, -0.2449e-4, 0.5397e-4),
        (-1.258, -0.100, -9.701),
        (-0.000018, 0.001122, -0.000551),
    )
    assert out == XOR
    crc = encode_vectornav_ymr(
        (100.949, -7.330, 0.715),
        (-0.0049e-4, -0.2449e-4, 0.5397e-4),
        (-1.258, -0.100, -9.701),
        (-0.000018, 0.001122, -0.000551),
        checksum="crc",
    )
    assert crc == CRC


def test_vnimu_round_trip() -> None:
    raw = encode_vectornav_imu((1e-5, -2e-5, 4.5e-5), (0.1, -0.2, -9.81), (0.01, 0.0, -0.02), 31.5)
    (s,) = VectornavParser().feed(raw, 0)
    assert s.specific_force == (0.1, -0.2, -9.81)
    assert s.angular_rate == (0.01, 0.0, -0.02)
    assert s.magnetic_field == tuple(pytest.approx(v) for v in (1e-5, -2e-5, 4.5e-5))
    assert s.temperature_c == 31.5


def test_field_count_and_numbers_are_checked() -> None:
    with pytest.raises(ValueError):
        decode_sentence(BODY + b",+1.0")
    with pytest.raises(ValueError):
        decode_sentence(BODY.replace(b"-09.701", b"-09.7x1"))
    with pytest.raises(ValueError):
        decode_sentence(BODY.replace(b"-09.701", b"nan"))
    with pytest.raises(ValueError):
        decode_sentence(b"VNQTN,1,2,3,4")


def test_other_vn_sentences_are_rejected_not_crashing() -> None:
    p = VectornavParser()
    other = encode_vectornav_ymr((0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0)).replace(b"YMR", b"QMR")
    p.feed(other, 0)  # checksum now wrong: counted
    p.feed(b"$VNRRG,01,VN-100*58\r\n", 0)
    assert p.stats.samples == 0
    assert p.stats.checksum_errors + p.stats.rejected_frames == 2


def test_lost_line_end_and_garbage() -> None:
    p = VectornavParser()
    stream = b"\x00\xffjunk" + XOR[:-2] + XOR + b"$VNYMR,+100" + XOR + XOR[:30]
    out = p.feed(stream, 0)
    assert len(out) == 3
    assert p.stats.skipped_bytes == 6


def test_buffer_stays_bounded_without_line_end() -> None:
    p = VectornavParser()
    p.feed(b"$VNYMR,", 0)
    for _ in range(2000):
        p.feed(b"1" * 100, 0)
        assert len(p.scanner.buf) <= p.scanner.max_len + 100
    assert p.stats.samples == 0 and p.stats.rejected_frames > 0
    (s,) = p.feed(b"\r\n" + XOR, 0)
    _check(s)
