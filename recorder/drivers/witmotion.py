"""WitMotion binary protocol (WT901, JY901, HWT905): parser, frame decoders and encoder.

A frame is 11 bytes, ``55 TYPE D0L D0H D1L D1H D2L D2H D3L D3H SUM``: four little-endian int16
values and SUM, the low byte of the sum of bytes 0-9 (shared/protocols/README.md). The frame types
are rows of :data:`FRAME_TYPES` (id, name, decoder, scale, unit).

Runs: the device sends one sample as a run of frames in type order (0x50 time, 0x51 acceleration,
0x52 angular rate, 0x53 angle, 0x54 magnetic field, ...). :class:`WitmotionParser` emits one
:class:`ImuSample` per run. A run ends

- before a 0x50 frame;
- before a frame whose type is not above every type the run holds (types come in increasing
  order, so a lower or repeated type belongs to the next sample; a run never mixes two samples);
- before a frame preceded by lost bytes, unless exactly the frames of the types in between were lost
  (bit flips keep the byte count; a lost run boundary cannot then merge two samples);
- right after a frame of the highest type of the largest intact run seen so far (so, once a
  complete run has been seen, a sample is emitted as soon as its last frame arrives).

A run missing a frame (rejected on the line) is still emitted, with ``None`` for the quantity it
lacks. Angle frames (0x53) and other types (0x55-0x5F) are checked and counted but carry nothing an
``ImuSample`` holds. A 0x50 time frame gives ``device_time_ns``: the module's clock read as UTC.

Magnetic field: 0x54 carries raw counts; the parser multiplies them by ``mag_scale_t`` tesla per
count. The default, :data:`DEFAULT_MAG_SCALE_T` = 1e-7 T (1 milligauss per count), is an assumption
that gives Earth-field magnitudes for the README's test vector (394 counts = 39 uT); the scale
depends on the module's magnetometer chip and firmware, so set it from your module's datasheet.

Resynchronisation (README): find 0x55, then require TYPE 0x50-0x5F and a valid SUM; while locking on
(after start-up or any failure) also require the next frame's 0x55 right after; on any failure drop
one byte. The parser keeps at most one partial frame plus the lookahead between calls.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime

from imulog.schemas.units import STANDARD_GRAVITY

from .base import ImuSample, Limits, ParserStats, Plausibility, Vec3
from .checksums import sum8

HEADER = 0x55
FRAME_LEN = 11
TYPE_MIN, TYPE_MAX = 0x50, 0x5F
TIME, ACC, GYRO, ANGLE, MAG = 0x50, 0x51, 0x52, 0x53, 0x54

#: Tesla per magnetometer count (assumption: 1 milligauss per count; see the module docstring).
DEFAULT_MAG_SCALE_T = 1e-7

ACC_SCALE = 16.0 * STANDARD_GRAVITY / 32768.0  # m/s^2 per count (+-16 g full scale)
GYRO_SCALE = math.radians(2000.0) / 32768.0  # rad/s per count (+-2000 deg/s full scale)
ANGLE_SCALE = 180.0 / 32768.0  # deg per count
TEMP_SCALE = 0.01  # degC per count

#: What a WitMotion can report (the frame table's full scale: an int16 cannot exceed it) and the
#: largest change between two samples (half the full scale: 8 g, 1000 deg/s); the magnetometer
#: has no step limit. The module's operating temperature is -40 .. +85 degC.
ACC_LIMITS = Limits(16.0 * STANDARD_GRAVITY, 8.0 * STANDARD_GRAVITY)
GYRO_LIMITS = Limits(math.radians(2000.0), math.radians(1000.0))
TEMPERATURE_RANGE_C = (-40.0, 85.0)


@dataclass(frozen=True)
class WitFrame:
    """A decoded frame: ``values`` in the row's unit; ``extra`` is D3 (temperature or version)."""

    type_id: int
    values: tuple[float, ...]
    extra: float | None = None
    time_ns: int | None = None


def ints(data: bytes) -> tuple[int, int, int, int]:
    """The four little-endian int16 values D0-D3 of the 8 data bytes."""
    return struct.unpack("<4h", data)


def decode_vector_temp(data: bytes, scale: float) -> WitFrame:
    """D0-D2 x ``scale`` (the row's unit), D3 / 100 = temperature (degC)."""
    d = ints(data)
    return WitFrame(0, (d[0] * scale, d[1] * scale, d[2] * scale), d[3] * TEMP_SCALE)


def decode_angle(data: bytes, scale: float) -> WitFrame:
    """Roll, pitch, yaw = D0-D2 x ``scale`` (deg, +-180); D3 is a version or temperature count."""
    d = ints(data)
    return WitFrame(0, (d[0] * scale, d[1] * scale, d[2] * scale), float(d[3]))


def decode_time(data: bytes, scale: float) -> WitFrame:
    """Bytes YY MM DD hh mm ss, then ms as uint16 -> ns since the Unix epoch (read as UTC).

    Raises:
        ValueError: a field is out of range (month 13, ms 1000, ...).
    """
    yy, mo, dd, hh, mi, ss, ms = struct.unpack("<6BH", data)
    if ms >= 1000:
        raise ValueError(f"milliseconds out of range: {ms}")
    t = datetime(2000 + yy, mo, dd, hh, mi, ss, tzinfo=UTC)
    ns = (int(t.timestamp()) * 1000 + ms) * 1_000_000
    return WitFrame(0, (), None, ns)


def decode_other(data: bytes, scale: float) -> WitFrame:
    """Types 0x55-0x5F (port status, pressure, GPS, quaternion, ...): raw int16 values."""
    return WitFrame(0, tuple(float(v) for v in ints(data)))


@dataclass(frozen=True)
class FrameType:
    """One row of the frame table."""

    type_id: int
    name: str
    decoder: Callable[[bytes, float], WitFrame]
    scale: float
    unit: str


FRAME_TYPES: dict[int, FrameType] = {
    row.type_id: row
    for row in (
        FrameType(TIME, "time", decode_time, 1.0, "ns since epoch"),
        FrameType(ACC, "acceleration", decode_vector_temp, ACC_SCALE, "m/s^2"),
        FrameType(GYRO, "angular_rate", decode_vector_temp, GYRO_SCALE, "rad/s"),
        FrameType(ANGLE, "angle", decode_angle, ANGLE_SCALE, "deg"),
        FrameType(MAG, "magnetic_field", decode_vector_temp, DEFAULT_MAG_SCALE_T, "T"),
    )
}


def decode_frame(frame: bytes, mag_scale_t: float = DEFAULT_MAG_SCALE_T) -> WitFrame:
    """Check and decode one 11-byte frame.

    Raises:
        ValueError: wrong length, header, type or SUM, or a field out of range.
    """
    if len(frame) != FRAME_LEN:
        raise ValueError(f"frame is {len(frame)} bytes, not {FRAME_LEN}")
    if frame[0] != HEADER or not TYPE_MIN <= frame[1] <= TYPE_MAX:
        raise ValueError(f"bad header {frame[:2].hex(' ')}")
    if sum8(frame[:10]) != frame[10]:
        raise ValueError(f"bad SUM {frame[10]:02x}, expected {sum8(frame[:10]):02x}")
    row = FRAME_TYPES.get(frame[1])
    if row is None:
        decoded = decode_other(frame[2:10], 1.0)
    else:
        scale = mag_scale_t if row.type_id == MAG else row.scale
        decoded = row.decoder(frame[2:10], scale)
    return WitFrame(frame[1], decoded.values, decoded.extra, decoded.time_ns)


class WitmotionParser:
    """Parser for the WitMotion binary stream (see the module docstring for runs and resync)."""

    name = "witmotion"

    def __init__(self, mag_scale_t: float = DEFAULT_MAG_SCALE_T) -> None:
        if not mag_scale_t > 0:
            raise ValueError(f"mag_scale_t must be positive, got {mag_scale_t}")
        self.mag_scale_t = float(mag_scale_t)
        self.stats = ParserStats()
        self.reset()

    def reset(self) -> None:
        """Start a new stream: no bytes, no run, no lock, no cycle or plausibility reference yet;
        ``stats`` kept."""
        self.buf = bytearray()
        self.locked = False
        self.run: dict[int, WitFrame] = {}
        self.run_host_ns = 0
        self.cycle_types: frozenset[int] = frozenset()
        self.gap = 0  # bytes skipped since the last accepted frame
        self.run_clean = True  # no bytes skipped inside the current run
        self.plausible = {
            ACC: Plausibility(ACC_LIMITS),
            GYRO: Plausibility(GYRO_LIMITS),
            MAG: Plausibility(Limits(32768 * self.mag_scale_t)),
        }

    def feed(self, data: bytes, host_ns: int) -> list[ImuSample]:
        """Consume ``data`` received at ``host_ns``; return the samples whose runs it completed."""
        out: list[ImuSample] = []
        buf = self.buf
        buf += data
        stats = self.stats
        pos = 0
        n = len(buf)
        skipped0 = stats.skipped_bytes
        while n - pos >= FRAME_LEN:
            if buf[pos] != HEADER:
                j = buf.find(HEADER, pos + 1)
                skip = (j if j >= 0 else n) - pos
                stats.skipped_bytes += skip
                pos += skip
                self.locked = False
                continue
            if not TYPE_MIN <= buf[pos + 1] <= TYPE_MAX:
                stats.skipped_bytes += 1
                pos += 1
                self.locked = False
                continue
            if sum8(buf[pos : pos + 10]) != buf[pos + 10]:
                stats.checksum_errors += 1
                stats.skipped_bytes += 1
                pos += 1
                self.locked = False
                continue
            if not self.locked:
                if n - pos < FRAME_LEN + 1:
                    break  # wait for the lookahead byte
                if buf[pos + FRAME_LEN] != HEADER:
                    stats.skipped_bytes += 1
                    pos += 1
                    continue
            frame = bytes(buf[pos : pos + FRAME_LEN])
            pos += FRAME_LEN
            self.locked = True
            self.gap += stats.skipped_bytes - skipped0
            skipped0 = stats.skipped_bytes
            try:
                decoded = decode_frame(frame, self.mag_scale_t)
            except ValueError:
                stats.rejected_frames += 1
                continue
            if not self._plausible(decoded):
                stats.rejected_frames += 1
                stats.implausible += 1
                continue
            stats.frames += 1
            out.extend(self._add(decoded, host_ns))
        self.gap += stats.skipped_bytes - skipped0
        del buf[:pos]
        return out

    def _plausible(self, frame: WitFrame) -> bool:
        """A frame that passed its SUM but holds what the module cannot send (a temperature out
        of its operating range, a jump no sensor makes: see :data:`ACC_LIMITS`) is damage."""
        check = self.plausible.get(frame.type_id)
        if check is None:
            return True
        low, high = TEMPERATURE_RANGE_C
        if frame.extra is not None and not low <= frame.extra <= high:
            return False
        return check.accept(_vec(frame))

    def _add(self, frame: WitFrame, host_ns: int) -> list[ImuSample]:
        """Add a decoded frame to the current run; return the samples of the runs it ended."""
        t = frame.type_id
        if t not in (TIME, ACC, GYRO, ANGLE, MAG):
            return []
        out: list[ImuSample] = []
        run = self.run
        gap, self.gap = self.gap, 0
        if run and gap:
            # Bytes were lost since the last frame: the frame still belongs to this run only if the
            # loss is exactly the frames of the types between (with a known cycle).
            between = [c for c in self.cycle_types if max(run) < c < t]
            if not self.cycle_types or gap != FRAME_LEN * len(between):
                out.extend(self._emit())
                run = self.run
            else:
                self.run_clean = False
        if run and (t == TIME or t <= max(run)):
            if self.run_clean and len(run) > len(self.cycle_types):
                self.cycle_types = frozenset(run)
            out.extend(self._emit())
        self.run[t] = frame
        self.run_host_ns = host_ns
        if self.cycle_types and t >= max(self.cycle_types):
            out.extend(self._emit())  # the cycle's last type: nothing more can join this run
        return out

    def _emit(self) -> list[ImuSample]:
        run, self.run = self.run, {}
        self.run_clean = True
        acc, gyro, mag = run.get(ACC), run.get(GYRO), run.get(MAG)
        if acc is None and gyro is None and mag is None:
            return []
        temp = next((f.extra for f in (acc, gyro, mag) if f is not None), None)
        time = run.get(TIME)
        self.stats.samples += 1
        sample = ImuSample(
            host_ns=self.run_host_ns,
            specific_force=_vec(acc),
            angular_rate=_vec(gyro),
            magnetic_field=_vec(mag),
            device_time_ns=time.time_ns if time is not None else None,
            temperature_c=temp,
        )
        return [sample]


def _vec(frame: WitFrame | None) -> Vec3 | None:
    if frame is None:
        return None
    return (frame.values[0], frame.values[1], frame.values[2])


# --- encoder (for the device emulator) ------------------------------------------------------


def encode_frame(type_id: int, d: Sequence[int]) -> bytes:
    """One 11-byte frame from four int16 values (clipped to the int16 range)."""
    vals = [max(-32768, min(32767, int(v))) for v in d]
    body = bytes([HEADER, type_id]) + struct.pack("<4h", *vals)
    return body + bytes([sum8(body)])


def _counts(v: Sequence[float], scale: float) -> list[int]:
    return [round(x / scale) for x in v]


def encode_witmotion(
    specific_force: Sequence[float],
    angular_rate: Sequence[float],
    magnetic_field: Sequence[float],
    *,
    angle_deg: Sequence[float] = (0.0, 0.0, 0.0),
    temperature_c: float = 25.0,
    mag_scale_t: float = DEFAULT_MAG_SCALE_T,
    time_ns: int | None = None,
    version: int = 0,
) -> bytes:
    """One run of frames 0x51-0x54 (44 bytes), preceded by a 0x50 time frame if ``time_ns``.

    Args:
        specific_force: m/s^2 (clipped at +-16 g).
        angular_rate: rad/s (clipped at +-2000 deg/s).
        magnetic_field: tesla, encoded as counts of ``mag_scale_t`` tesla.
        angle_deg: roll, pitch, yaw (deg).
        temperature_c: degC, sent in D3 of 0x51, 0x52, 0x54 (0.01 degC resolution).
        time_ns: ns since the Unix epoch (UTC), sent at 1 ms resolution in a 0x50 frame.
        version: D3 of the angle frame.
    """
    temp = round(temperature_c / TEMP_SCALE)
    out = bytearray()
    if time_ns is not None:
        t = datetime.fromtimestamp(time_ns // 1_000_000_000, tz=UTC)
        ms = (time_ns // 1_000_000) % 1000
        raw = struct.pack("<6BH", t.year - 2000, t.month, t.day, t.hour, t.minute, t.second, ms)
        out += encode_frame(TIME, struct.unpack("<4h", raw))
    out += encode_frame(ACC, [*_counts(specific_force, ACC_SCALE), temp])
    out += encode_frame(GYRO, [*_counts(angular_rate, GYRO_SCALE), temp])
    out += encode_frame(ANGLE, [*_counts(angle_deg, ANGLE_SCALE), version])
    out += encode_frame(MAG, [*_counts(magnetic_field, mag_scale_t), temp])
    return bytes(out)
