"""NMEA 0183 speed over ground (RMC, VTG; any talker id): parser, decoders and encoders.

Sentences are rows of :data:`SENTENCES` (type, minimum field count, decoder); fields are read by
index, so the extra fields of newer NMEA versions are tolerated. The checksum (XOR of the bytes
between ``$`` and ``*``) is required. Speed: knots x ``MPS_PER_KNOT`` (1 kn = 1852/3600 m/s) or
km/h x ``MPS_PER_KMH``; the resolution is one unit of the last digit sent.

- RMC gives speed and the UTC time of the fix, which is the reading's stamp where it lies within
  :data:`FIX_TIME_TOLERANCE_NS` of the receive time (else the receive time is). Status ``V`` and
  mode ``N`` are rejected (``stats.no_data``).
- VTG has no time: it belongs to the current RMC epoch, i.e. the epoch of the last RMC. A VTG that
  follows an RMC (status A or V) in the same epoch repeats that epoch's speed and is not emitted
  again (``attached_vtg``); a VTG with no RMC in the last ``epoch_ns`` (a receiver set to send VTG
  only) is emitted on its own, stamped with its receive time. So /gps/speed gets one reading per
  fix.

Faults: bad checksum -> ``checksum_errors``; a known sentence whose fields do not parse ->
``rejected``; other sentence types (GGA, GSV, ...) are ignored; bytes outside sentences ->
``skipped_bytes``; sentences are bounded at 128 bytes (NMEA's maximum is 82).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime

from imulog.recorder.drivers.base import ParserStats, SentenceScanner
from imulog.recorder.drivers.checksums import nmea_xor, split_checked
from imulog.schemas import topics
from imulog.schemas.units import MPS_PER_KMH, MPS_PER_KNOT

from .readings import Reading, ReferenceStats

#: A fix time is a reading's stamp only this close to its receive time (ns): an emulator replaying
#: an old session, or a receiver without a fix, must not move it.
FIX_TIME_TOLERANCE_NS = 1_000_000_000


class NoFixError(ValueError):
    """The sentence parsed but says there is no valid fix (status V, mode N)."""


@dataclass(frozen=True)
class NmeaSpeed:
    """A decoded speed: m/s, its resolution (m/s) and the fix time (ns, UTC) if the sentence has
    one."""

    speed_mps: float
    resolution_mps: float
    time_ns: int | None = None


def _decimal(text: str, unit_mps: float) -> tuple[float, float]:
    """(value x unit, resolution x unit) of a decimal field such as ``022.4``."""
    if not text or not all(c.isdigit() or c == "." for c in text) or text.count(".") > 1:
        raise ValueError(f"bad number {text!r}")
    decimals = len(text) - text.index(".") - 1 if "." in text else 0
    return float(text) * unit_mps, 10.0**-decimals * unit_mps


def _fix_time_ns(hhmmss: str, ddmmyy: str) -> int | None:
    """UTC ns of ``hhmmss.ss`` on ``ddmmyy`` (yy < 80 -> 20yy), or None if either is unusable."""
    try:
        hh, mm, ss = int(hhmmss[0:2]), int(hhmmss[2:4]), float(hhmmss[4:])
        dd, mo, yy = int(ddmmyy[0:2]), int(ddmmyy[2:4]), int(ddmmyy[4:6])
        year = 2000 + yy if yy < 80 else 1900 + yy
        day = datetime(year, mo, dd, hh, mm, tzinfo=UTC)
    except (ValueError, IndexError):
        return None
    if len(ddmmyy) != 6 or not 0 <= ss < 61:
        return None
    return int(day.timestamp()) * 1_000_000_000 + round(ss * 1e9)


def decode_rmc(f: Sequence[str]) -> NmeaSpeed:
    """RMC: ``addr,time,status,lat,N|S,lon,E|W,sog_kn,cog,ddmmyy,magvar,E|W[,mode[,nav]]``.

    Raises:
        NoFixError: status V or mode N.
        ValueError: the speed field does not parse.
    """
    if f[2] != "A":
        raise NoFixError(f"status {f[2]!r}")
    if len(f) > 12 and f[12][:1] == "N":
        raise NoFixError("mode N")
    speed, res = _decimal(f[7], MPS_PER_KNOT)
    return NmeaSpeed(speed, res, _fix_time_ns(f[1], f[9]))


def decode_vtg(f: Sequence[str]) -> NmeaSpeed:
    """VTG: ``addr,cog,T,cogM,M,sog_kn,N,sog_kmh,K[,mode]`` (or the old ``addr,cog,cogM,kn,kmh``).

    The km/h field is used when present (finer), else knots.

    Raises:
        NoFixError: mode N.
        ValueError: no speed field parses.
    """
    if len(f) >= 9 and f[2] == "T":
        if len(f) > 9 and f[9][:1] == "N":
            raise NoFixError("mode N")
        kn, kmh = f[5], f[7]
    else:
        kn, kmh = f[3], f[4] if len(f) > 4 else ""
    if kmh:
        speed, res = _decimal(kmh, MPS_PER_KMH)
    else:
        speed, res = _decimal(kn, MPS_PER_KNOT)
    return NmeaSpeed(speed, res)


@dataclass(frozen=True)
class SentenceType:
    """One row of the sentence table."""

    kind: str
    min_fields: int
    decoder: Callable[[Sequence[str]], NmeaSpeed]


SENTENCES: dict[str, SentenceType] = {
    s.kind: s for s in (SentenceType("RMC", 10, decode_rmc), SentenceType("VTG", 5, decode_vtg))
}


class NmeaSpeedParser:
    """GPS speed from NMEA RMC/VTG (see the module docstring). Fed bytes, returns readings."""

    name = "nmea"

    def __init__(self, epoch_ns: int = 2_000_000_000, source: str = "gps") -> None:
        self.epoch_ns = epoch_ns
        self.source = source
        self.stats = ReferenceStats()
        self._scan_stats = ParserStats()
        self.scanner = SentenceScanner(self._scan_stats, max_len=128)
        self.last_rmc_host_ns: int | None = None
        self.vtg_attached_to_epoch = True
        self.attached_vtg = 0

    def feed(self, data: bytes, host_ns: int) -> list[Reading]:
        """Consume ``data`` received at ``host_ns``; return the speed readings it completed
        (``/gps/speed``)."""
        out: list[Reading] = []
        for sentence in self.scanner.feed(data):
            body, status = split_checked(sentence)
            if status != "ok":
                self.stats.checksum_errors += 1
                continue
            text = body.decode("ascii", errors="replace")
            fields = text.split(",")
            addr = fields[0]
            row = SENTENCES.get(addr[-3:]) if len(addr) == 5 and addr[0] != "P" else None
            if row is None:
                continue
            is_rmc = row.kind == "RMC"
            if is_rmc:
                self.last_rmc_host_ns = host_ns
                self.vtg_attached_to_epoch = False
            try:
                if len(fields) < row.min_fields:
                    raise ValueError("too few fields")
                speed = row.decoder(fields)
            except NoFixError:
                self.stats.replies += 1
                self.stats.no_data += 1
                continue
            except ValueError:
                self.stats.rejected += 1
                continue
            self.stats.replies += 1
            if not is_rmc:
                in_epoch = (
                    self.last_rmc_host_ns is not None
                    and host_ns - self.last_rmc_host_ns <= self.epoch_ns
                )
                if in_epoch:
                    if not self.vtg_attached_to_epoch:
                        self.vtg_attached_to_epoch = True
                        self.attached_vtg += 1
                    continue
            self.stats.readings += 1
            fix = speed.time_ns
            stamp = (
                fix if fix is not None and abs(fix - host_ns) <= FIX_TIME_TOLERANCE_NS else host_ns
            )
            out.append(
                Reading(
                    topics.GPS_SPEED,
                    stamp,
                    speed.speed_mps,
                    speed.resolution_mps,
                    self.source,
                    host_ns,
                )
            )
        self.stats.skipped_bytes = self._scan_stats.skipped_bytes
        self.stats.rejected += self._scan_stats.rejected_frames
        self._scan_stats.rejected_frames = 0
        return out


# --- encoders (for the GPS emulator) --------------------------------------------------------


def _sentence(body: str) -> bytes:
    raw = body.encode("ascii")
    return b"$" + raw + f"*{nmea_xor(raw):02X}\r\n".encode("ascii")


def _latlon(value: float, width: int, pos: str, neg: str) -> tuple[str, str]:
    a = abs(value)
    deg = int(a)
    return f"{deg:0{width}d}{(a - deg) * 60:07.4f}", pos if value >= 0 else neg


def encode_rmc(
    speed_mps: float,
    time_ns: int,
    *,
    lat_deg: float = 56.95,
    lon_deg: float = 24.1,
    course_deg: float = 0.0,
    status: str = "A",
    mode: str = "A",
    talker: str = "GP",
    decimals: int = 3,
) -> bytes:
    """An RMC sentence (NMEA 2.3 form with the mode field); speed sent in knots.

    Args:
        speed_mps: speed over ground (m/s), sent with ``decimals`` decimals of a knot.
        time_ns: fix time (ns since the Unix epoch, UTC), sent at 10 ms resolution.
    """
    t = datetime.fromtimestamp(time_ns // 1_000_000_000, tz=UTC)
    cs = (time_ns // 10_000_000) % 100
    lat, ns = _latlon(lat_deg, 2, "N", "S")
    lon, ew = _latlon(lon_deg, 3, "E", "W")
    fields = [
        f"{talker}RMC",
        f"{t:%H%M%S}.{cs:02d}",
        status,
        lat,
        ns,
        lon,
        ew,
        f"{speed_mps / MPS_PER_KNOT:.{decimals}f}",
        f"{course_deg:.1f}",
        f"{t:%d%m%y}",
        "",
        "",
        mode,
    ]
    return _sentence(",".join(fields))


def encode_vtg(
    speed_mps: float,
    *,
    course_deg: float = 0.0,
    mode: str = "A",
    talker: str = "GP",
    decimals: int = 2,
) -> bytes:
    """A VTG sentence (NMEA 2.3 form) with speed in knots and km/h (``decimals`` decimals)."""
    kn = f"{speed_mps / MPS_PER_KNOT:.{decimals}f}"
    kmh = f"{speed_mps / MPS_PER_KMH:.{decimals}f}"
    fields = [f"{talker}VTG", f"{course_deg:.2f}", "T", "", "M", kn, "N", kmh, "K", mode]
    return _sentence(",".join(fields))
