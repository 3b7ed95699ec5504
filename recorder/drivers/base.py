"""The driver interface: what a parser is fed, what it emits and what it counts.

A driver is a pyserial-``Packetizer``-like parser. The recording loop owns the port (or the TCP
socket); it calls ``parser.feed(data, host_ns)`` with every chunk it reads and writes the returned
samples. A parser never opens a port, never blocks, never raises on bad bytes: it resynchronises,
counts what it rejected in ``parser.stats`` and keeps a bounded buffer. When the port comes back
after a disconnect, a new stream starts: ``parser.reset()`` forgets the bytes and the state of the
old one and keeps the counters.

Units (SI, sensor axes): specific force in m/s^2 (+g on an axis that points up), angular rate in
rad/s, magnetic field in tesla, times in ns. ``host_ns`` is the host receive time (ns since the Unix
epoch, UTC) of the chunk that completed the sample.

Counters (``ParserStats``):

- ``frames``: frames/sentences/messages that passed their checksum and decoded.
- ``samples``: ``ImuSample`` objects emitted.
- ``checksum_errors``: candidate frames whose checksum did not match.
- ``rejected_frames``: candidates with a valid (or absent) checksum that still did not decode (bad
  field count, a number that does not parse, an unknown type, an overlong line, a banner line).
- ``skipped_bytes``: bytes thrown away while hunting for the start of a frame.
- ``dropped_samples``: samples the device numbered but we never received (gaps in ``seq``).
- ``implausible``: of ``rejected_frames``, those that passed the checksum and decoded but hold
  what the device cannot report (:class:`Plausibility`): a value beyond its full scale, a jump
  between two samples no physical sensor makes, a sequence counter or clock that jumps.

An 8-bit checksum (the WitMotion sum, the NMEA XOR) misses about one damaged frame in 256 (two
flipped bits that cancel, a lost byte whose value the sum does not see): that is what the
plausibility checks are for. They cannot catch a wrong value that is plausible (a flipped low bit:
a change within the sensor's noise); a 16-bit CRC (VectorNav and ``$IMU`` ``*hhhh``) misses about
one in 65,536.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Protocol

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ImuSample:
    """One IMU sample as the sensor reported it (no calibration applied)."""

    host_ns: int
    """Host receive time (ns since Unix epoch, UTC) of the bytes that completed the sample."""
    specific_force: Vec3 | None
    """m/s^2, sensor axes (+g on an axis pointing up)."""
    angular_rate: Vec3 | None
    """rad/s, sensor axes."""
    magnetic_field: Vec3 | None
    """tesla, sensor axes."""
    seq: int | None = None
    """Device sequence counter, unwrapped (monotonic), if the protocol has one."""
    device_time_ns: int | None = None
    """Device clock in ns, unwrapped and monotonic, if the protocol has one."""
    temperature_c: float | None = None
    """Sensor temperature (degC), if the protocol reports it."""


@dataclass
class ParserStats:
    """What a parser accepted and rejected so far (see the module docstring)."""

    samples: int = 0
    frames: int = 0
    rejected_frames: int = 0
    checksum_errors: int = 0
    skipped_bytes: int = 0
    dropped_samples: int = 0
    implausible: int = 0


@dataclass(frozen=True)
class Limits:
    """What a sensor can report, per quantity: ``full_scale`` (largest |component|, in the
    quantity's SI unit) and ``step`` (largest change of a component from one sample to the next;
    None: not checked)."""

    full_scale: float
    step: float | None = None


class Plausibility:
    """Rejects values a physical sensor cannot produce: a component that is not finite or beyond
    the full scale, or a jump from the last accepted value (or the one before it: the last one
    may itself have been damage the check could not see) larger than ``step``. When two samples
    in a row are rejected but agree with each other, the level really changed (or the reference
    was wrong): the second is accepted and becomes the reference. So one damaged sample costs
    itself, and never the samples after it."""

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.accepted: list[Vec3] = []  # the last two accepted values
        self.rejected: Vec3 | None = None

    def _close(self, a: Vec3, b: Vec3) -> bool:
        step = self.limits.step
        return step is None or all(abs(x - y) <= step for x, y in zip(a, b, strict=True))

    def accept(self, value: Vec3 | None) -> bool:
        """Whether ``value`` (None: nothing to check) is plausible; remembers it either way."""
        if value is None:
            return True
        fs = self.limits.full_scale
        if not all(math.isfinite(v) and abs(v) <= fs for v in value):
            return False
        if (
            not self.accepted
            or any(self._close(value, a) for a in self.accepted)
            or (self.rejected is not None and self._close(value, self.rejected))
        ):
            self.accepted = [*self.accepted[-1:], value]
            self.rejected = None
            return True
        self.rejected = value
        return False


class Parser(Protocol):
    """A byte-stream parser: fed bytes, returns the samples those bytes completed."""

    name: str
    stats: ParserStats

    def feed(self, data: bytes, host_ns: int) -> list[ImuSample]:
        """Consume ``data`` (received at ``host_ns``) and return the samples it completed."""
        ...

    def reset(self) -> None:
        """Start a new stream (the port is open again): forget the buffered bytes, any partial
        frame and what the parser learnt from the old stream (sequence and clock, plausibility
        references, a device's preamble), as a new parser would; keep ``stats``."""
        ...


class SequenceUnwrapper:
    """Unwraps a ``bits``-wide device counter and counts the values that never arrived.

    A step forward of ``d`` (modulo 2^bits) counts ``d - 1`` drops when ``d < 2^(bits-1)``; a step
    backwards (or a repeat) is taken as a device reset (e.g. an Arduino reset by DTR): the
    unwrapped counter keeps increasing by one, no drop is counted and ``resets`` is incremented.
    """

    def __init__(self, bits: int = 32) -> None:
        self.modulus = 1 << bits
        self.last_raw: int | None = None
        self.value = -1
        self.resets = 0

    def update(self, raw: int) -> tuple[int, int]:
        """Return (unwrapped value, number of values missed before ``raw``)."""
        raw %= self.modulus
        if self.last_raw is None:
            self.last_raw = raw
            self.value = raw
            return self.value, 0
        step = (raw - self.last_raw) % self.modulus
        self.last_raw = raw
        if 0 < step < self.modulus // 2:
            self.value += step
            return self.value, step - 1
        self.resets += 1
        self.value += 1
        return self.value, 0


class ClockUnwrapper:
    """Unwraps a device clock that counts ``unit_ns`` ticks modulo 2^bits into monotonic ns.

    Forward steps (modulo 2^bits) below half the range are added; a backwards step is a device
    reset: the unwrapped clock then continues from its last value plus the host time elapsed, so
    the result stays monotonic, and ``resets`` is incremented.
    """

    def __init__(self, bits: int = 32, unit_ns: int = 1000) -> None:
        self.modulus = 1 << bits
        self.unit_ns = unit_ns
        self.last_raw: int | None = None
        self.last_host_ns = 0
        self.ns = 0
        self.resets = 0

    def update(self, raw: int, host_ns: int) -> int:
        """Return the unwrapped device time (ns) for the raw tick count ``raw``."""
        if self.last_raw is None:
            self.ns = raw * self.unit_ns
        else:
            step = (raw - self.last_raw) % self.modulus
            if step < self.modulus // 2:
                self.ns += step * self.unit_ns
            else:
                self.resets += 1
                self.ns += max(host_ns - self.last_host_ns, 1)
        self.last_raw = raw
        self.last_host_ns = host_ns
        return self.ns

    def rebase(self, raw: int, host_ns: int) -> None:
        """Declare a device reset before tick ``raw``: the next :meth:`update` with ``raw``
        returns the last value plus the host time elapsed (>= 1 ns)."""
        if self.last_raw is None:
            return
        self.resets += 1
        self.ns += max(host_ns - self.last_host_ns, 1)
        self.last_raw = raw
        self.last_host_ns = host_ns


class SentenceScanner:
    """Splits a byte stream into ``$``-sentences with a bounded buffer (NMEA style).

    A sentence starts at ``start`` (``$``) and ends at CR or LF, or just before the next ``start``
    (a lost line end). Bytes outside sentences (except CR and LF) are counted in
    ``stats.skipped_bytes``; a sentence longer than ``max_len`` is dropped and counted in
    ``stats.rejected_frames``, so the buffer never holds more than ``max_len`` bytes.
    """

    def __init__(self, stats: ParserStats, max_len: int = 256, start: bytes = b"$") -> None:
        self.stats = stats
        self.max_len = max_len
        self.start = start
        self.buf = bytearray()

    def reset(self) -> None:
        """Forget the buffered bytes (a partial sentence); the counters stay."""
        self.buf.clear()

    def feed(self, data: bytes) -> list[bytes]:
        """Return the complete sentences (``$`` included, line end excluded) in ``data``."""
        self.buf += data
        out: list[bytes] = []
        buf = self.buf
        while True:
            i = buf.find(self.start)
            if i < 0:
                self.stats.skipped_bytes += _not_eol(buf)
                buf.clear()
                break
            if i:
                self.stats.skipped_bytes += _not_eol(buf[:i])
                del buf[:i]
            end = _first_of(buf, (b"\r", b"\n", self.start), 1)
            if end < 0:
                if len(buf) > self.max_len:
                    self.stats.rejected_frames += 1
                    self.stats.skipped_bytes += len(buf)
                    buf.clear()
                break
            if end > self.max_len:
                self.stats.rejected_frames += 1
                self.stats.skipped_bytes += end
            else:
                out.append(bytes(buf[:end]))
            del buf[:end]
        return out


class LineScanner:
    """Splits a byte stream into lines (LF or CR terminated) with a bounded buffer.

    Empty lines are ignored. A line longer than ``max_len`` is dropped and counted in
    ``stats.rejected_frames``.
    """

    def __init__(self, stats: ParserStats, max_len: int = 512) -> None:
        self.stats = stats
        self.max_len = max_len
        self.buf = bytearray()
        self.overlong = False

    def reset(self) -> None:
        """Forget the buffered bytes (a partial line, an overlong one); the counters stay."""
        self.buf.clear()
        self.overlong = False

    def feed(self, data: bytes) -> list[bytes]:
        """Return the complete non-empty lines in ``data`` (without terminators)."""
        self.buf += data
        out: list[bytes] = []
        buf = self.buf
        while True:
            end = _first_of(buf, (b"\r", b"\n"), 0)
            if end < 0:
                if len(buf) > self.max_len:
                    self.stats.skipped_bytes += len(buf)
                    if not self.overlong:
                        self.stats.rejected_frames += 1
                    self.overlong = True
                    buf.clear()
                break
            if self.overlong or end > self.max_len:
                if not self.overlong:
                    self.stats.rejected_frames += 1
                self.stats.skipped_bytes += end
                self.overlong = False
            elif end:
                out.append(bytes(buf[:end]))
            del buf[: end + 1]
        return out


def _not_eol(data: bytearray) -> int:
    """Number of bytes of ``data`` that are not CR or LF (line ends are not skipped bytes)."""
    return len(data) - data.count(b"\r") - data.count(b"\n")


def _first_of(buf: bytearray, needles: tuple[bytes, ...], start: int) -> int:
    """Index of the first occurrence of any of ``needles`` in ``buf[start:]``, or -1."""
    best = -1
    for needle in needles:
        j = buf.find(needle, start)
        if j >= 0 and (best < 0 or j < best):
            best = j
    return best


_NUMBER = re.compile(rb"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_INTEGER = re.compile(rb"\+?\d+")


def parse_number(text: bytes) -> float:
    """Parse a decimal number field strictly (no ``nan``, ``inf``, ``_`` or spaces).

    Raises:
        ValueError: the field is not a finite decimal number.
    """
    if not _NUMBER.fullmatch(text):
        raise ValueError(f"not a number: {text!r}")
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"not finite: {text!r}")
    return value


def parse_uint(text: bytes) -> int:
    """Parse an unsigned decimal integer field strictly.

    Raises:
        ValueError: the field is not an unsigned decimal integer.
    """
    if not _INTEGER.fullmatch(text):
        raise ValueError(f"not an unsigned integer: {text!r}")
    return int(text)
