"""$IMU lines and plain CSV: parsing, seq drops and unwrap, t_us wrap, banner, resets."""

from __future__ import annotations

import pytest

from imulog.recorder.drivers import CsvParser, ImuCsvParser, encode_imucsv, make_parser
from imulog.recorder.drivers.imucsv import decode_imu_line, parse_column_map
from imulog.schemas.errors import InputError

A, W, M = (0.12, -0.05, 9.81), (0.001, -0.002, 0.5), (2.1e-05, -3.4e-06, -4.5e-05)


def test_line_by_hand() -> None:
    # The checksum is *49 (XOR of the body), as docs/imucsv.md shows.
    (s,) = ImuCsvParser().feed(b"$IMU,7,1000,0,0,9.81,0,0,0*49\r\n", 5)
    assert s.specific_force == (0.0, 0.0, 9.81)
    assert s.angular_rate == (0.0, 0.0, 0.0)
    assert s.magnetic_field is None
    assert s.seq == 7 and s.device_time_ns == 1_000_000 and s.host_ns == 5


def test_round_trip_with_and_without_mag() -> None:
    p = ImuCsvParser()
    out = p.feed(encode_imucsv(1, 10, A, W) + encode_imucsv(2, 20, A, W, M), 0)
    assert [s.magnetic_field for s in out] == [None, M]
    assert all(s.specific_force == A and s.angular_rate == W for s in out)


def test_banner_and_bad_lines_dropped_and_counted() -> None:
    p = ImuCsvParser()
    good = encode_imucsv(1, 10, A, W)
    stream = (
        b"\xf0\x00imulog sketch v1 ready\r\n"
        + good
        + good.replace(b"*", b"*0")  # malformed checksum
        + b"$IMU,2,20,1,2*00\r\n"  # wrong checksum
        + encode_imucsv(3, 30, A, W).replace(b"$IMU,3,30,", b"$IMU,3,30,")
    )
    bad_fields = b"$IMU,4,40,1,2,3\r\n"
    out = p.feed(stream + bad_fields, 0)
    assert [s.seq for s in out] == [1, 3]
    assert p.stats.skipped_bytes == len(b"\xf0\x00imulog sketch v1 ready")
    assert p.stats.checksum_errors == 3  # malformed, wrong, missing


def test_wrong_field_count_is_rejected() -> None:
    with pytest.raises(ValueError):
        decode_imu_line(b"IMU,1,2,3,4,5,6,7,8,9")
    with pytest.raises(ValueError):
        decode_imu_line(b"IMU,-1,2,3,4,5,6,7,8")
    with pytest.raises(ValueError):
        decode_imu_line(b"IMU,1,2,3,4,5,6,7,inf")


def test_seq_gaps_are_dropped_samples_and_seq_unwraps() -> None:
    p = ImuCsvParser()
    seqs = [2**32 - 3, 2**32 - 2, 2**32 - 1, 0, 3, 4]  # wraps, then 1 and 2 lost
    out = p.feed(b"".join(encode_imucsv(s, 1000 * i, A, W) for i, s in enumerate(seqs)), 0)
    assert [s.seq for s in out] == [2**32 - 3 + k for k in (0, 1, 2, 3, 6, 7)]
    assert p.stats.dropped_samples == 2


def test_t_us_wrap_is_unwrapped() -> None:
    p = ImuCsvParser()
    t = [2**32 - 2000, 2**32 - 1000, 0, 1000]
    out = p.feed(b"".join(encode_imucsv(i, x, A, W) for i, x in enumerate(t)), 0)
    ns = [s.device_time_ns for s in out]
    assert [b - a for a, b in zip(ns, ns[1:], strict=False)] == [1_000_000] * 3


def test_board_reset_keeps_time_monotonic_and_counts_no_drop() -> None:
    p = ImuCsvParser()
    a = p.feed(encode_imucsv(500, 9_000_000, A, W), 1_000_000_000)
    b = p.feed(encode_imucsv(0, 1_200_000, A, W), 3_000_000_000)  # reset 2 s later (host)
    c = p.feed(encode_imucsv(1, 1_210_000, A, W), 3_010_000_000)
    assert p.stats.dropped_samples == 0 and p.resets == 1
    assert b[0].device_time_ns - a[0].device_time_ns == 2_000_000_000
    assert c[0].device_time_ns - b[0].device_time_ns == 10_000_000
    assert a[0].seq < b[0].seq < c[0].seq


def test_buffer_bounded_without_terminator() -> None:
    p = ImuCsvParser()
    for _ in range(1000):
        p.feed(b"$IMU,1,2," + b"3" * 200, 0)
        assert len(p.scanner.buf) < 1024
    (s,) = p.feed(b"\n" + encode_imucsv(9, 9, A, W), 0)
    assert s.seq == 9


# --- plain CSV -----------------------------------------------------------------------------

COLS = "t_us=0,ax=1,ay=2,az=3,gx=4,gy=5,gz=6"


def test_csv_with_header_and_scales() -> None:
    p = CsvParser(
        COLS + ",mx=7,my=8,mz=9,seq=10", acc_scale=9.80665, gyro_scale=0.5, mag_scale=1e-6
    )
    data = b"t_us,ax,ay,az,gx,gy,gz,mx,my,mz,n\r\n100, 0, 0, 1, 2, 4, 6, 10, 20, 30, 5\r\n"
    (s,) = p.feed(data, 3)
    assert p.stats.rejected_frames == 1  # the header
    assert s.specific_force == (0.0, 0.0, 9.80665)
    assert s.angular_rate == (1.0, 2.0, 3.0)
    assert s.magnetic_field == pytest.approx((1e-5, 2e-5, 3e-5))
    assert s.device_time_ns == 100_000 and s.seq == 5


def test_csv_semicolon_and_seconds() -> None:
    p = CsvParser("t_s=6,ax=0,ay=1,az=2,gx=3,gy=4,gz=5", delimiter=";")
    (s,) = p.feed(b"1;2;3;4;5;6;12.5\n", 0)
    assert s.device_time_ns == 12_500_000_000 and s.specific_force == (1.0, 2.0, 3.0)


@pytest.mark.parametrize(
    "spec",
    ["", "ax=1,ay=2,az=3", COLS + ",mx=7", COLS + ",foo=9", "ax=x", COLS + ",t_ms=9", "ax=1,ax=2"],
)
def test_bad_column_maps(spec: str) -> None:
    with pytest.raises(InputError, match="csv column map"):
        parse_column_map(spec)


def test_make_parser_option_string() -> None:
    p = make_parser("csv", f"columns={COLS}; gyro_scale=0.0174533")
    assert isinstance(p, CsvParser) and p.scales["g"] == pytest.approx(0.0174533)
    with pytest.raises(InputError):
        make_parser("csv", "colums=1")
    with pytest.raises(InputError):
        make_parser("nope")


def test_plain_csv_rejects_what_no_sensor_reports() -> None:
    """A plain CSV line has no checksum: a damaged digit that makes 98 m/s^2 into 9800 (beyond
    any MEMS part's 32 g) or a sudden 50 g step from one sample to the next (beyond the 8 g a
    sensor's own bandwidth allows) is rejected and counted, the samples around it are kept."""
    p = CsvParser("ax=0,ay=1,az=2,gx=3,gy=4,gz=5")
    lines = [
        b"0.1,0.2,9.8,0.01,0,0\n",
        b"0.1,0.2,9800,0.01,0,0\n",
        b"0.1,0.2,9.8,0.01,0,0\n",
        b"500,0.2,9.8,0.01,0,0\n",
        b"0.1,0.2,9.8,0.01,0,0\n",
    ]
    out = p.feed(b"".join(lines), 0)
    assert len(out) == 3 and all(s.specific_force[2] == pytest.approx(9.8) for s in out)
    assert p.stats.implausible == 2 and p.stats.rejected_frames == 2
