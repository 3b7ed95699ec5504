"""Line formats: imulog's ``$IMU`` sentence (Arduino/ESP32 sketches) and plain CSV.

``$IMU`` (docs/imucsv.md): ``$IMU,seq,t_us,ax,ay,az,gx,gy,gz[,mx,my,mz]*hh\\r\\n``, SI units
(m/s^2, rad/s, tesla), ``hh`` the NMEA XOR of the bytes between ``$`` and ``*`` (required), or
4 hex digits of CRC-16/XMODEM for a sketch that wants a stronger check.
``seq`` is a uint32 counter: gaps count in ``stats.dropped_samples`` and the emitted ``seq`` is
unwrapped. ``t_us`` is the board's micros(), wrapping at 2^32 us (71.6 min): it is unwrapped into a
monotonic ``device_time_ns``. A step back in ``seq`` is a board reset (DTR on port open): no drop is
counted, ``seq`` and the device clock continue monotonically (the clock by the host time elapsed),
and ``resets`` is incremented.

Faults: bytes outside ``$...`` (the sketch's banner, boot noise) count in ``skipped_bytes``; a bad
or missing checksum in ``checksum_errors``; a checked line that is not ``$IMU`` with 8 or 11 numeric
fields in ``rejected_frames``. Lines are bounded (``max_len``). A line that passed its checksum but
cannot be a sample (a value beyond :data:`ACC_LIMITS` and the other full scales, a jump between
two samples no sensor makes, a ``seq`` that jumps forward without ``t_us``) counts in
``implausible`` (and ``rejected_frames``): a corrupted counter is not taken as dropped samples.

Plain CSV (:class:`CsvParser`): one sample per line, columns picked by a user-given map such as
``"t_us=0,ax=1,ay=2,az=3,gx=4,gy=5,gz=6"`` (see :func:`parse_column_map`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from imulog.schemas.errors import InputError
from imulog.schemas.units import STANDARD_GRAVITY

from .base import (
    ClockUnwrapper,
    ImuSample,
    Limits,
    LineScanner,
    ParserStats,
    Plausibility,
    SentenceScanner,
    SequenceUnwrapper,
    Vec3,
    parse_number,
    parse_uint,
)
from .checksums import crc16_xmodem, nmea_xor, split_checked

U32 = 1 << 32

#: The largest full scales of the MEMS an ``$IMU`` sketch reads (+-32 g, +-4000 deg/s, +-4.9 mT:
#: ADXL/LSM6/ICM/AK09916 class parts) and the largest change between two samples (8 g, 1000
#: deg/s); the magnetometer has no step limit.
ACC_LIMITS = Limits(32.0 * STANDARD_GRAVITY, 8.0 * STANDARD_GRAVITY)
GYRO_LIMITS = Limits(math.radians(4000.0), math.radians(1000.0))
MAG_LIMITS = Limits(5e-3)
#: Before the sample period is known, a forward ``seq`` step up to this is taken as drops; once it
#: is, a step must agree with the time ``t_us`` advanced (within 5 %, or 2 samples).
MAX_SEQ_GAP_UNTIMED = 1000


def decode_imu_line(body: bytes) -> tuple[int, int, Vec3, Vec3, Vec3 | None]:
    """Decode a checked ``$IMU`` body into (seq, t_us, specific force, angular rate, mag).

    Raises:
        ValueError: not ``IMU``, not 8 or 11 fields, a field that does not parse, or ``seq`` /
            ``t_us`` beyond uint32 (``t_us`` may be up to 64 bits for boards with a 64-bit clock).
    """
    fields = body.split(b",")
    if fields[0] != b"IMU":
        raise ValueError(f"not an $IMU line: {fields[0]!r}")
    if len(fields) not in (9, 12):
        raise ValueError(f"$IMU has {len(fields) - 1} fields, not 8 or 11")
    seq, t_us = parse_uint(fields[1]), parse_uint(fields[2])
    if seq >= U32 or t_us >= 1 << 64:
        raise ValueError("seq or t_us out of range")
    v = [parse_number(f) for f in fields[3:]]
    mag = (v[6], v[7], v[8]) if len(v) == 9 else None
    return seq, t_us, (v[0], v[1], v[2]), (v[3], v[4], v[5]), mag


class ImuCsvParser:
    """Parser for ``$IMU`` lines (see the module docstring)."""

    name = "imucsv"

    def __init__(self, max_len: int = 256) -> None:
        self.stats = ParserStats()
        self.scanner = SentenceScanner(self.stats, max_len=max_len)
        self.reset()

    def reset(self) -> None:
        """Start a new stream: no partial line; the counter, the clock, the sample period and
        the plausibility references are learnt again from its lines; ``stats`` kept."""
        self.scanner.reset()
        self.seq = SequenceUnwrapper(32)
        self.clock = ClockUnwrapper(32, 1000)
        self.checks = (
            Plausibility(ACC_LIMITS),
            Plausibility(GYRO_LIMITS),
            Plausibility(MAG_LIMITS),
        )
        self.period_us: float | None = None  # the sample period, from steps of one
        self.recent: list[tuple[int, int]] = []  # (seq, t_us) of the last two accepted lines
        self.held: tuple[int, int] | None = None  # the last line refused for its seq/t_us

    def _counts_agree(self, seq: int, t_us: int) -> tuple[int, int] | None | bool:
        """The accepted line (the last, or the one before it) that ``seq`` and ``t_us`` follow
        from, True for the first line, or None: a step forward must agree with the time the
        board's clock advanced, a step back is a board reset only when ``t_us`` went back too (a
        counter that jumps alone is damage the checksum missed, not lost samples nor a reset).
        Two refused lines that agree with each other are a new start (a jump the board really
        made): True."""
        if not self.recent:
            return True
        best: tuple[int, tuple[int, int]] | None = None  # the nearest line it follows from
        reset: tuple[int, int] | None = None
        for last_seq, last_t in reversed(self.recent):
            step = (seq - last_seq) % U32
            dt = (t_us - last_t) % U32 if t_us < U32 and last_t < U32 else t_us - last_t
            if step == 0 or step >= U32 // 2:
                if reset is None and t_us < last_t and not 0 < dt < U32 // 4:
                    reset = (last_seq, last_t)  # both went back: a reset
                continue
            if not 0 < dt < U32 // 2:
                continue
            if self.period_us is None:
                agrees = step <= MAX_SEQ_GAP_UNTIMED
            else:
                expected = dt / self.period_us
                agrees = abs(step - expected) <= max(2.0, 0.05 * expected)
            if agrees and (best is None or step < best[0]):
                best = (step, (last_seq, last_t))
        if best is not None:
            return best[1]
        if reset is not None:
            return reset
        held = self.held
        if held is not None and (seq - held[0]) % U32 == 1 and 0 < t_us - held[1] < 10**6:
            return True
        return None

    def _remember(self, seq: int, t_us: int) -> None:
        if self.recent:
            last_seq, last_t = self.recent[-1]
            dt = (t_us - last_t) % U32 if t_us < U32 and last_t < U32 else t_us - last_t
            if (seq - last_seq) % U32 == 1 and 0 < dt < U32 // 2:
                p = self.period_us
                self.period_us = float(dt) if p is None else 0.9 * p + 0.1 * dt
        self.recent = [*self.recent[-1:], (seq, t_us)]
        self.held = None

    @property
    def resets(self) -> int:
        """How many times the board's counter went backwards (a reset)."""
        return self.seq.resets

    def feed(self, data: bytes, host_ns: int) -> list[ImuSample]:
        """Consume ``data`` received at ``host_ns``; return one sample per valid line."""
        out: list[ImuSample] = []
        for sentence in self.scanner.feed(data):
            body, status = split_checked(sentence, allow_crc16=True)
            if status != "ok":
                self.stats.checksum_errors += 1
                continue
            try:
                seq, t_us, acc, gyro, mag = decode_imu_line(body)
            except ValueError:
                self.stats.rejected_frames += 1
                continue
            ref = self._counts_agree(seq, t_us)
            values = [c.accept(v) for c, v in zip(self.checks, (acc, gyro, mag), strict=True)]
            if ref is None or not all(values):
                if ref is None:
                    self.held = (seq, t_us)
                self.stats.rejected_frames += 1
                self.stats.implausible += 1
                continue
            if isinstance(ref, tuple) and self.seq.last_raw is not None:
                self.seq.last_raw = ref[0]  # count drops from the line it follows
            elif ref is True and self.recent:
                self.seq.last_raw = (seq - 1) % U32  # a new start: no drops
                self.clock.rebase(t_us, host_ns)
            self._remember(seq, t_us)
            resets = self.seq.resets
            useq, missed = self.seq.update(seq)
            if self.seq.resets != resets:
                self.clock.rebase(t_us, host_ns)
            t_ns = self.clock.update(t_us, host_ns) if t_us < U32 else t_us * 1000
            self.stats.frames += 1
            self.stats.samples += 1
            self.stats.dropped_samples += missed
            out.append(ImuSample(host_ns, acc, gyro, mag, seq=useq, device_time_ns=t_ns))
        return out


def encode_imucsv(
    seq: int,
    t_us: int,
    specific_force: Sequence[float],
    angular_rate: Sequence[float],
    magnetic_field: Sequence[float] | None = None,
    *,
    checksum: str = "xor",
) -> bytes:
    """One ``$IMU`` line; ``seq`` and ``t_us`` are taken modulo 2^32 as a sketch would send them.

    Args:
        seq: sample counter.
        t_us: board time (us).
        specific_force: m/s^2 (7 significant digits).
        angular_rate: rad/s (7 significant digits).
        magnetic_field: tesla (7 significant digits), or ``None`` to send the 8-field form.
        checksum: ``"xor"`` (``*hh``) or ``"crc"`` (``*hhhh``, CRC-16/XMODEM).
    """
    vals = [*specific_force, *angular_rate, *(magnetic_field or ())]
    body = f"IMU,{seq % U32},{t_us % U32}," + ",".join(f"{v:.7g}" for v in vals)
    raw = body.encode("ascii")
    if checksum == "crc":
        return b"$" + raw + f"*{crc16_xmodem(raw):04X}\r\n".encode("ascii")
    if checksum != "xor":
        raise ValueError(f"checksum must be 'xor' or 'crc', got {checksum!r}")
    return b"$" + raw + f"*{nmea_xor(raw):02X}\r\n".encode("ascii")


# --- plain CSV ----------------------------------------------------------------------------

#: Column names a map may use. Time: one of ``t_ns``, ``t_us``, ``t_ms``, ``t_s`` (device clock).
CSV_KEYS = (
    *("seq", "t_ns", "t_us", "t_ms", "t_s"),
    *("ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"),
)
_TIME_NS = {"t_ns": 1, "t_us": 1_000, "t_ms": 1_000_000, "t_s": 1_000_000_000}


def parse_column_map(spec: str | Mapping[str, int]) -> dict[str, int]:
    """Parse a column map ``"t_us=0,ax=1,ay=2,az=3,gx=4,gy=5,gz=6[,mx=7,my=8,mz=9][,seq=10]"``.

    Keys are :data:`CSV_KEYS` (at most one time key), values 0-based column indices. ``ax ay az``
    and ``gx gy gz`` are required, ``mx my mz`` come all three or not at all.

    Raises:
        InputError: an unknown key, a bad index, a missing or incomplete axis group.
    """
    where = "csv column map"
    if isinstance(spec, str):
        cols: dict[str, int] = {}
        for item in (p.strip() for p in spec.split(",") if p.strip()):
            key, sep, idx = item.partition("=")
            key = key.strip()
            if not sep or not idx.strip().isdigit():
                raise InputError(where, f"{item!r} is not name=column_index")
            if key in cols:
                raise InputError(where, f"{key!r} given twice")
            cols[key] = int(idx)
    else:
        cols = dict(spec)
    for key, idx in cols.items():
        if key not in CSV_KEYS:
            raise InputError(where, f"unknown column {key!r} (known: {', '.join(CSV_KEYS)})")
        if not isinstance(idx, int) or idx < 0:
            raise InputError(where, f"column index of {key!r} must be an integer >= 0")
    for group in (("ax", "ay", "az"), ("gx", "gy", "gz")):
        if any(k not in cols for k in group):
            raise InputError(where, f"needs all of {', '.join(group)}")
    n_mag = sum(k in cols for k in ("mx", "my", "mz"))
    if n_mag not in (0, 3):
        raise InputError(where, "give all of mx, my, mz or none")
    if sum(k in cols for k in _TIME_NS) > 1:
        raise InputError(where, "give at most one time column (t_ns, t_us, t_ms or t_s)")
    return cols


class CsvParser:
    """Plain CSV lines with a user-given column map (see :func:`parse_column_map`).

    Values are multiplied by ``acc_scale`` (to m/s^2; ``STANDARD_GRAVITY`` for a file in g),
    ``gyro_scale`` (to rad/s; pi/180 for deg/s) and ``mag_scale`` (to tesla; 1e-6 for uT). The time column, if any,
    becomes ``device_time_ns`` (a ``t_us`` below 2^32 is unwrapped like ``$IMU``'s); a ``seq``
    column is unwrapped and its gaps counted. Lines that do not parse (a header, a banner) count in
    ``rejected_frames``.
    """

    name = "csv"

    def __init__(
        self,
        columns: str | Mapping[str, int],
        *,
        delimiter: str = ",",
        acc_scale: float = 1.0,
        gyro_scale: float = 1.0,
        mag_scale: float = 1.0,
        max_len: int = 1024,
    ) -> None:
        self.columns = parse_column_map(columns)
        if len(delimiter) != 1:
            raise InputError("csv delimiter", f"must be one character, got {delimiter!r}")
        self.delimiter = delimiter.encode()
        self.scales = {"a": float(acc_scale), "g": float(gyro_scale), "m": float(mag_scale)}
        self.time_key = next((k for k in _TIME_NS if k in self.columns), None)
        self.width = max(self.columns.values()) + 1
        self.stats = ParserStats()
        self.scanner = LineScanner(self.stats, max_len=max_len)
        self.reset()

    def reset(self) -> None:
        """Start a new stream: no partial line; the counter, the clock and the plausibility
        references are learnt again; ``stats`` kept."""
        self.scanner.reset()
        self.seq = SequenceUnwrapper(32)
        self.clock = ClockUnwrapper(32, 1000)
        self.checks = (
            Plausibility(ACC_LIMITS),
            Plausibility(GYRO_LIMITS),
            Plausibility(MAG_LIMITS),
        )

    def feed(self, data: bytes, host_ns: int) -> list[ImuSample]:
        """Consume ``data`` received at ``host_ns``; return one sample per line that parses and
        holds what a sensor can report (a plain CSV line has no checksum: a damaged digit is
        caught only by the full scale and the largest step between samples, as for ``$IMU``)."""
        out: list[ImuSample] = []
        for line in self.scanner.feed(data):
            try:
                sample = self._decode(line, host_ns)
            except ValueError:
                self.stats.rejected_frames += 1
                continue
            values = (sample.specific_force, sample.angular_rate, sample.magnetic_field)
            if not all([c.accept(v) for c, v in zip(self.checks, values, strict=True)]):
                self.stats.rejected_frames += 1
                self.stats.implausible += 1
                continue
            self.stats.frames += 1
            self.stats.samples += 1
            out.append(sample)
        return out

    def _decode(self, line: bytes, host_ns: int) -> ImuSample:
        fields = [f.strip() for f in line.split(self.delimiter)]
        if len(fields) < self.width:
            raise ValueError("too few columns")
        c = self.columns

        def vec(prefix: str) -> Vec3 | None:
            if prefix + "x" not in c:
                return None
            s = self.scales[prefix[0]]
            x, y, z = (parse_number(fields[c[prefix + a]]) * s for a in "xyz")
            return (x, y, z)

        acc, gyro, mag = vec("a"), vec("g"), vec("m")
        seq = parse_uint(fields[c["seq"]]) if "seq" in c else None
        t_ns = None
        if self.time_key is not None:
            t = parse_number(fields[c[self.time_key]])
            if self.time_key == "t_us" and t.is_integer() and 0 <= t < U32:
                t_ns = self.clock.update(int(t), host_ns)
            else:
                t_ns = round(t * _TIME_NS[self.time_key])
        useq = None
        if seq is not None:
            useq, missed = self.seq.update(seq)
            self.stats.dropped_samples += missed
        if acc is None or gyro is None or not all(map(math.isfinite, (*acc, *gyro))):
            raise ValueError("missing acceleration or angular rate")
        return ImuSample(host_ns, acc, gyro, mag, seq=useq, device_time_ns=t_ns)
