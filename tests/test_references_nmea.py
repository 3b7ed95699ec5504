"""NMEA RMC/VTG speed: README vectors, talkers, status/mode rejection, epochs, fix-time stamps,
encoders."""

from __future__ import annotations

import pytest

from imulog.recorder.references.nmea import (
    FIX_TIME_TOLERANCE_NS,
    NmeaSpeedParser,
    decode_rmc,
    encode_rmc,
    encode_vtg,
)
from imulog.schemas import topics

RMC = b"$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\r\n"
VTG = b"$GPVTG,140.88,T,,M,8.04,N,14.89,K,D*05\r\n"
T_RMC = 764_426_119_000_000_000  # 1994-03-23T12:35:19Z


def _with_cc(body: str) -> bytes:
    cc = 0
    for ch in body.encode():
        cc ^= ch
    return f"${body}*{cc:02X}\r\n".encode()


def test_rmc_vector_is_11_52_mps() -> None:
    (s,) = NmeaSpeedParser().feed(RMC, T_RMC + 5)
    assert s.value == pytest.approx(11.52, abs=0.005)
    assert s.resolution == pytest.approx(0.1 * 0.514444, rel=1e-5)
    assert s.stamp_ns == T_RMC and s.host_ns == T_RMC + 5 and s.source == "gps"
    assert s.topic == topics.GPS_SPEED


def test_vtg_vector_alone_uses_kmh() -> None:
    (s,) = NmeaSpeedParser().feed(VTG, 5)
    assert s.value == pytest.approx(14.89 / 3.6)
    assert s.value == pytest.approx(8.04 * 0.514444, abs=0.003)  # the knots field agrees
    assert s.stamp_ns == s.host_ns == 5  # no time in a VTG: stamped when received


def test_vtg_attached_to_rmc_epoch() -> None:
    p = NmeaSpeedParser()
    out = p.feed(RMC + VTG, T_RMC - 500_000_000) + p.feed(RMC + VTG, T_RMC + 500_001_000)
    assert len(out) == 2 and p.attached_vtg == 2
    assert all(s.stamp_ns == T_RMC for s in out)


def test_fix_time_is_the_stamp_only_near_the_receive_time() -> None:
    """A fix time more than FIX_TIME_TOLERANCE_NS from the receive time (an emulator replaying an
    old session, a receiver without a fix) does not move the stamp: the receive time is used."""
    for host_ns, stamp_ns in [
        (T_RMC + FIX_TIME_TOLERANCE_NS, T_RMC),
        (T_RMC - FIX_TIME_TOLERANCE_NS, T_RMC),
        (T_RMC + FIX_TIME_TOLERANCE_NS + 1, T_RMC + FIX_TIME_TOLERANCE_NS + 1),
        (T_RMC - FIX_TIME_TOLERANCE_NS - 1, T_RMC - FIX_TIME_TOLERANCE_NS - 1),
        (1_000, 1_000),
    ]:
        (s,) = NmeaSpeedParser().feed(RMC, host_ns)
        assert (s.stamp_ns, s.host_ns) == (stamp_ns, host_ns)


def test_any_talker_and_extra_fields() -> None:
    p = NmeaSpeedParser()
    gn = _with_cc("GNRMC,123519.00,A,4807.038,N,01131.000,E,10.0,084.4,230394,,,A,V")
    (s,) = p.feed(gn, 0)
    assert s.value == pytest.approx(5.14444)
    assert (
        p.feed(_with_cc("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"), 0) == []
    )


def test_status_v_and_mode_n_rejected() -> None:
    p = NmeaSpeedParser()
    v = _with_cc("GPRMC,123519,V,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W")
    n = _with_cc("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W,N")
    vtg_n = _with_cc("GPVTG,140.88,T,,M,8.04,N,14.89,K,N")
    assert p.feed(v + n + vtg_n, 10_000_000_000) == []
    assert p.stats.no_data == 3


def test_bad_checksum_and_garbage() -> None:
    p = NmeaSpeedParser()
    out = p.feed(b"\x00\xffnoise" + RMC.replace(b"*6A", b"*6B") + RMC[:20] + RMC, 0)
    assert len(out) == 1
    assert p.stats.checksum_errors == 2  # the wrong one, and the cut one (no '*')


def test_empty_speed_is_rejected() -> None:
    with pytest.raises(ValueError):
        decode_rmc(
            [
                "GPRMC",
                "123519",
                "A",
                "4807.038",
                "N",
                "01131.000",
                "E",
                "",
                "084.4",
                "230394",
                "003.1",
                "W",
            ]
        )


def test_encoders_round_trip() -> None:
    t = 1_718_454_645_500_000_000
    p = NmeaSpeedParser()
    (s,) = p.feed(encode_rmc(16.6667, t, talker="GN"), t + 20_000_000)
    assert s.value == pytest.approx(16.6667, abs=0.001 * 0.514444)
    assert s.stamp_ns == t
    (v,) = NmeaSpeedParser().feed(encode_vtg(16.6667), 0)
    assert v.value == pytest.approx(16.6667, abs=0.01 / 3.6)
    assert NmeaSpeedParser().feed(encode_rmc(5.0, t, status="V"), 0) == []
