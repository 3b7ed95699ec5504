"""VectorNav ASCII output (VN-100, VN-200): ``$VNYMR`` and ``$VNIMU`` parser and encoders.

A sentence is ``$VN<HDR>,f1,...*CC\\r\\n``; ``CC`` is 2 hex digits of the XOR of the bytes between
``$`` and ``*``, or 4 hex digits of CRC-16/XMODEM of the same bytes. The literal ``*XX`` ("don't
check") is accepted only with ``accept_unchecked=True``. The sentence kinds are rows of
:data:`SENTENCES` (header, field count, decoder). Magnetic fields arrive in gauss and leave in
tesla (1 G = 1e-4 T); acceleration is m/s^2 and angular rate rad/s already.

Plausibility: a sentence whose checksum passed but whose values the sensor cannot report (beyond
:data:`ACC_LIMITS` and the other full scales, or a jump between two samples no sensor makes) is
rejected and counted in ``implausible`` (and ``rejected_frames``).

Faults: bytes outside ``$...`` are skipped (``skipped_bytes``); a sentence with a wrong or missing
checksum counts in ``checksum_errors``; one with a valid checksum but an unknown header, a wrong
field count or a field that is not a number counts in ``rejected_frames``; a sentence longer than
``max_len`` (no line end) is dropped, so the buffer stays bounded. A lost line end is tolerated: the
next ``$`` ends the sentence, and the checksum decides.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from imulog.schemas.units import STANDARD_GRAVITY

from .base import (
    ImuSample,
    Limits,
    ParserStats,
    Plausibility,
    SentenceScanner,
    Vec3,
    parse_number,
)
from .checksums import crc16_xmodem, nmea_xor, split_checked

GAUSS_T = 1e-4  # tesla per gauss

#: The VN-100/VN-200 full scales (datasheet: +-16 g, +-2000 deg/s, +-2.5 G) and the largest change
#: between two samples (half the full scale); the magnetometer has no step limit. Temperature
#: -40 .. +85 degC (operating range), pressure 10 .. 120 kPa (the barometer's range).
ACC_LIMITS = Limits(16.0 * STANDARD_GRAVITY, 8.0 * STANDARD_GRAVITY)
GYRO_LIMITS = Limits(math.radians(2000.0), math.radians(1000.0))
MAG_LIMITS = Limits(2.5 * GAUSS_T)
TEMPERATURE_RANGE_C = (-40.0, 85.0)
PRESSURE_RANGE_KPA = (10.0, 120.0)


@dataclass(frozen=True)
class VnReading:
    """A decoded sentence in SI units (``None`` where the sentence lacks the quantity)."""

    specific_force: Vec3
    angular_rate: Vec3
    magnetic_field: Vec3
    ypr_deg: Vec3 | None = None
    temperature_c: float | None = None
    pressure_kpa: float | None = None


def _v(vals: Sequence[float], i: int, scale: float = 1.0) -> Vec3:
    return (vals[i] * scale, vals[i + 1] * scale, vals[i + 2] * scale)


def decode_ymr(vals: Sequence[float]) -> VnReading:
    """YMR: yaw, pitch, roll (deg); mag x,y,z (gauss); accel x,y,z (m/s^2); gyro x,y,z (rad/s)."""
    return VnReading(_v(vals, 6), _v(vals, 9), _v(vals, 3, GAUSS_T), ypr_deg=_v(vals, 0))


def decode_imu(vals: Sequence[float]) -> VnReading:
    """IMU: mag (gauss), accel (m/s^2), gyro (rad/s), temperature (degC), pressure (kPa)."""
    return VnReading(
        _v(vals, 3),
        _v(vals, 6),
        _v(vals, 0, GAUSS_T),
        temperature_c=vals[9],
        pressure_kpa=vals[10],
    )


@dataclass(frozen=True)
class Sentence:
    """One row of the sentence table."""

    header: bytes
    n_fields: int
    decoder: Callable[[Sequence[float]], VnReading]


SENTENCES: dict[bytes, Sentence] = {
    s.header: s for s in (Sentence(b"VNYMR", 12, decode_ymr), Sentence(b"VNIMU", 11, decode_imu))
}


def decode_sentence(body: bytes) -> VnReading:
    """Decode a checked sentence body (between ``$`` and ``*``).

    Raises:
        ValueError: unknown header, wrong field count or a field that is not a number.
    """
    fields = body.split(b",")
    row = SENTENCES.get(fields[0])
    if row is None:
        raise ValueError(f"unknown sentence {fields[0]!r}")
    if len(fields) - 1 != row.n_fields:
        raise ValueError(f"{fields[0]!r} has {len(fields) - 1} fields, not {row.n_fields}")
    return row.decoder([parse_number(f) for f in fields[1:]])


class VectornavParser:
    """Parser for VectorNav ASCII ``$VNYMR``/``$VNIMU`` sentences (see the module docstring)."""

    name = "vectornav"

    def __init__(self, accept_unchecked: bool = False, max_len: int = 256) -> None:
        self.accept_unchecked = accept_unchecked
        self.stats = ParserStats()
        self.scanner = SentenceScanner(self.stats, max_len=max_len)
        self.reset()

    def reset(self) -> None:
        """Start a new stream: no partial sentence, no plausibility reference; ``stats`` kept."""
        self.scanner.reset()
        self.checks = (
            Plausibility(ACC_LIMITS),
            Plausibility(GYRO_LIMITS),
            Plausibility(MAG_LIMITS),
        )

    def _plausible(self, r: VnReading) -> bool:
        """A sentence that passed its checksum but holds what the sensor cannot report (beyond
        its full scale, a jump no sensor makes, a temperature or pressure out of range)."""
        for value, (low, high) in (
            (r.temperature_c, TEMPERATURE_RANGE_C),
            (r.pressure_kpa, PRESSURE_RANGE_KPA),
        ):
            if value is not None and not low <= value <= high:
                return False
        results = [
            c.accept(v)
            for c, v in zip(
                self.checks, (r.specific_force, r.angular_rate, r.magnetic_field), strict=True
            )
        ]
        return all(results)

    def feed(self, data: bytes, host_ns: int) -> list[ImuSample]:
        """Consume ``data`` received at ``host_ns``; return one sample per valid sentence."""
        out: list[ImuSample] = []
        for sentence in self.scanner.feed(data):
            body, status = split_checked(
                sentence, allow_crc16=True, accept_unchecked=self.accept_unchecked
            )
            if status not in ("ok", "unchecked"):
                self.stats.checksum_errors += 1
                continue
            try:
                r = decode_sentence(body)
            except ValueError:
                self.stats.rejected_frames += 1
                continue
            if not self._plausible(r):
                self.stats.rejected_frames += 1
                self.stats.implausible += 1
                continue
            self.stats.frames += 1
            self.stats.samples += 1
            out.append(
                ImuSample(
                    host_ns=host_ns,
                    specific_force=r.specific_force,
                    angular_rate=r.angular_rate,
                    magnetic_field=r.magnetic_field,
                    temperature_c=r.temperature_c,
                )
            )
        return out


# --- encoders (for the device emulator) -----------------------------------------------------


def _frame(body: str, checksum: str) -> bytes:
    raw = body.encode("ascii")
    if checksum == "xor":
        cc = f"{nmea_xor(raw):02X}"
    elif checksum == "crc":
        cc = f"{crc16_xmodem(raw):04X}"
    elif checksum == "none":
        cc = "XX"
    else:
        raise ValueError(f"checksum must be 'xor', 'crc' or 'none', got {checksum!r}")
    return b"$" + raw + b"*" + cc.encode("ascii") + b"\r\n"


def encode_vectornav_ymr(
    ypr_deg: Sequence[float],
    magnetic_field: Sequence[float],
    specific_force: Sequence[float],
    angular_rate: Sequence[float],
    *,
    checksum: str = "xor",
) -> bytes:
    """A ``$VNYMR`` sentence in the VN-100's fixed-width format.

    Args:
        ypr_deg: yaw, pitch, roll (deg, 0.001 resolution).
        magnetic_field: tesla (sent in gauss, 0.0001 G = 10 nT resolution).
        specific_force: m/s^2 (0.001 resolution).
        angular_rate: rad/s (1e-6 resolution).
        checksum: ``"xor"`` (2 hex digits), ``"crc"`` (CRC-16, 4 digits) or ``"none"`` (``*XX``).
    """
    parts = [f"{v:+08.3f}" for v in ypr_deg]
    parts += [f"{v / GAUSS_T:+08.4f}" for v in magnetic_field]
    parts += [f"{v:+07.3f}" for v in specific_force]
    parts += [f"{v:+010.6f}" for v in angular_rate]
    return _frame("VNYMR," + ",".join(parts), checksum)


def encode_vectornav_imu(
    magnetic_field: Sequence[float],
    specific_force: Sequence[float],
    angular_rate: Sequence[float],
    temperature_c: float = 25.0,
    pressure_kpa: float = 101.325,
    *,
    checksum: str = "xor",
) -> bytes:
    """A ``$VNIMU`` sentence (tesla, m/s^2, rad/s, degC, kPa in; gauss on the wire)."""
    parts = [f"{v / GAUSS_T:+08.4f}" for v in magnetic_field]
    parts += [f"{v:+07.3f}" for v in specific_force]
    parts += [f"{v:+010.6f}" for v in angular_rate]
    parts += [f"{temperature_c:+05.1f}", f"{pressure_kpa:+08.3f}"]
    return _frame("VNIMU," + ",".join(parts), checksum)
