"""In-memory form of a session: per-topic columnar arrays and the ``imulog.session`` metadata.

Shapes and units: ``stamp_ns`` and ``log_ns`` are int64 (n,) ns since the Unix epoch (UTC);
vectors are float64 (n, 3) in the sensor frame, SI units. Strings are numpy arrays of ``str``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from imulog.schemas import topics

_EMPTY_NS = np.zeros(0, dtype=np.int64)


def _ns(values: object) -> np.ndarray:
    return np.asarray(values, dtype=np.int64).reshape(-1)


def _vec3(values: object, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 1 and arr.size == 3:
        arr = arr.reshape(1, 3)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    return arr


def _no_strings() -> np.ndarray:
    return np.zeros(0, dtype=object)


def _strings(values: str | Iterable[str], n: int) -> np.ndarray:
    if isinstance(values, str):
        return np.full(n, values, dtype=object)
    arr = np.asarray(list(values), dtype=object)
    if arr.shape != (n,):
        raise ValueError(f"expected {n} strings, got {arr.shape}")
    return arr


def _check_lengths(obj: object, names: tuple[str, ...]) -> None:
    n = len(getattr(obj, names[0]))
    for name in names[1:]:
        if len(getattr(obj, name)) != n:
            raise ValueError(
                f"{type(obj).__name__}.{name} has {len(getattr(obj, name))} rows, "
                f"{names[0]} has {n}"
            )


@dataclass
class ImuFrames:
    """Raw IMU frames as the sensor reports them, before any calibration.

    ``specific_force`` in m/s^2 (an axis pointing up reads +g), ``angular_rate`` in rad/s.
    """

    stamp_ns: np.ndarray
    specific_force: np.ndarray
    angular_rate: np.ndarray
    log_ns: np.ndarray = field(default_factory=lambda: _EMPTY_NS)

    def __post_init__(self) -> None:
        self.stamp_ns = _ns(self.stamp_ns)
        self.specific_force = _vec3(self.specific_force, "specific_force")
        self.angular_rate = _vec3(self.angular_rate, "angular_rate")
        self.log_ns = self.stamp_ns.copy() if len(self.log_ns) == 0 else _ns(self.log_ns)
        _check_lengths(self, ("stamp_ns", "specific_force", "angular_rate", "log_ns"))

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @classmethod
    def empty(cls) -> ImuFrames:
        return cls(_EMPTY_NS, np.zeros((0, 3)), np.zeros((0, 3)))


@dataclass
class MagFrames:
    """Magnetometer frames, ``magnetic_field`` in tesla."""

    stamp_ns: np.ndarray
    magnetic_field: np.ndarray
    log_ns: np.ndarray = field(default_factory=lambda: _EMPTY_NS)

    def __post_init__(self) -> None:
        self.stamp_ns = _ns(self.stamp_ns)
        self.magnetic_field = _vec3(self.magnetic_field, "magnetic_field")
        self.log_ns = self.stamp_ns.copy() if len(self.log_ns) == 0 else _ns(self.log_ns)
        _check_lengths(self, ("stamp_ns", "magnetic_field", "log_ns"))

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @classmethod
    def empty(cls) -> MagFrames:
        return cls(_EMPTY_NS, np.zeros((0, 3)))


def _readings_post_init(obj: SpeedReadings | DistanceReadings, value: str) -> None:
    obj.stamp_ns = _ns(obj.stamp_ns)
    n = len(obj.stamp_ns)
    setattr(obj, value, np.asarray(getattr(obj, value), dtype=np.float64).reshape(-1))
    obj.resolution = np.broadcast_to(np.asarray(obj.resolution, dtype=np.float64), (n,)).copy()
    obj.source = _strings(obj.source, n)
    obj.log_ns = obj.stamp_ns.copy() if len(obj.log_ns) == 0 else _ns(obj.log_ns)
    _check_lengths(obj, ("stamp_ns", value, "resolution", "source", "log_ns"))


@dataclass
class SpeedReadings:
    """Readings of a speed reference: ``speed`` and ``resolution`` in m/s."""

    stamp_ns: np.ndarray
    speed: np.ndarray
    resolution: np.ndarray
    source: np.ndarray
    log_ns: np.ndarray = field(default_factory=lambda: _EMPTY_NS)

    def __post_init__(self) -> None:
        _readings_post_init(self, "speed")

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @classmethod
    def empty(cls) -> SpeedReadings:
        return cls(_EMPTY_NS, np.zeros(0), np.zeros(0), _no_strings())


@dataclass
class DistanceReadings:
    """Readings of an odometer or trip meter: ``distance`` and ``resolution`` in m."""

    stamp_ns: np.ndarray
    distance: np.ndarray
    resolution: np.ndarray
    source: np.ndarray
    log_ns: np.ndarray = field(default_factory=lambda: _EMPTY_NS)

    def __post_init__(self) -> None:
        _readings_post_init(self, "distance")

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @classmethod
    def empty(cls) -> DistanceReadings:
        return cls(_EMPTY_NS, np.zeros(0), np.zeros(0), _no_strings())


@dataclass
class Events:
    """Marks on the timeline. ``kind``: ``phase`` (label ``static``, ``accelerate``, ``cruise``,
    ``brake``), ``position`` (label ``x_up`` ... ``z_down``, one per held calibration position,
    stamped at its start; ``text`` may carry ``end=<ns>``), ``note``, ``gap``: the vocabulary
    and the texts' formats are :mod:`imulog.schemas.events`."""

    stamp_ns: np.ndarray
    kind: np.ndarray
    label: np.ndarray
    text: np.ndarray
    log_ns: np.ndarray = field(default_factory=lambda: _EMPTY_NS)

    def __post_init__(self) -> None:
        self.stamp_ns = _ns(self.stamp_ns)
        n = len(self.stamp_ns)
        self.kind = _strings(self.kind, n)
        self.label = _strings(self.label, n)
        self.text = _strings(self.text, n)
        self.log_ns = self.stamp_ns.copy() if len(self.log_ns) == 0 else _ns(self.log_ns)
        _check_lengths(self, ("stamp_ns", "kind", "label", "text", "log_ns"))

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @classmethod
    def empty(cls) -> Events:
        return cls(_EMPTY_NS, _no_strings(), _no_strings(), _no_strings())


@dataclass
class RawByteBlocks:
    """Blocks of the untouched byte stream, as read from ``port``."""

    stamp_ns: np.ndarray
    port: np.ndarray
    data: list[bytes]
    log_ns: np.ndarray = field(default_factory=lambda: _EMPTY_NS)

    def __post_init__(self) -> None:
        self.stamp_ns = _ns(self.stamp_ns)
        self.port = _strings(self.port, len(self.stamp_ns))
        self.data = [bytes(d) for d in self.data]
        self.log_ns = self.stamp_ns.copy() if len(self.log_ns) == 0 else _ns(self.log_ns)
        _check_lengths(self, ("stamp_ns", "port", "data", "log_ns"))

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @classmethod
    def empty(cls) -> RawByteBlocks:
        return cls(_EMPTY_NS, _no_strings(), [])


_FLOAT_KEYS = ("rate_hz", "latitude_deg", "height_m")


@dataclass
class SessionMetadata:
    """The ``imulog.session`` metadata record. ``latitude_deg``/``height_m`` are ``None`` when the
    session does not say where it was recorded."""

    kind: str = "drive"  # "drive" | "calibration"
    vehicle: str = ""
    sensor: str = ""
    protocol: str = ""
    rate_hz: float | None = None
    latitude_deg: float | None = None
    height_m: float | None = None
    started_at: str = ""  # ISO 8601 UTC
    imulog_version: str = ""
    notes: str = ""
    extra: dict[str, str] = field(default_factory=dict)

    def to_record(self) -> dict[str, str]:
        """The metadata as the string map stored in MCAP. Unknown values are written as ``""``."""
        out = {}
        for f in dataclasses.fields(self):
            if f.name == "extra":
                continue
            value = getattr(self, f.name)
            out[f.name] = (
                "" if value is None else (repr(value) if isinstance(value, float) else str(value))
            )
        out.update(self.extra)
        return out

    @classmethod
    def from_record(cls, record: dict[str, str]) -> SessionMetadata:
        known = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        values: dict[str, object] = {}
        for key in known & record.keys():
            raw = record[key]
            if key in _FLOAT_KEYS:
                try:
                    values[key] = float(raw) if raw.strip() else None
                except ValueError:
                    values[key] = None
            else:
                values[key] = raw
        values["extra"] = {k: v for k, v in record.items() if k not in known}
        return cls(**values)  # type: ignore[arg-type]


@dataclass
class ReadLoss:
    """What reading a truncated or damaged file could not use, dropped or repaired.

    ``regions``: every byte range not used, ``(offset, bytes, reason)`` in file order (the
    incomplete record after the last complete chunk of a truncated file, a chunk that fails its
    CRC, bytes skipped to the next record); ``offset``/``lost_bytes``/``reason`` sum them up (the
    first region's offset and reason, the bytes of all). ``complete_chunks`` were read.
    ``dropped``: messages left out, by why (duplicates, messages that do not decode, ...);
    ``missing``: topic -> messages the file's summary lists that could not be read; ``notes``:
    repairs that lost nothing (a damaged message index: the chunk's own records were read)."""

    offset: int
    lost_bytes: int
    complete_chunks: int
    reason: str
    regions: list[tuple[int, int, str]] = field(default_factory=list)
    dropped: dict[str, int] = field(default_factory=dict)
    missing: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def truncated(self) -> bool:
        """Only the end of the file is missing (a recording cut short), nothing else."""
        regions = self.regions or [(self.offset, self.lost_bytes, self.reason)]
        return len(regions) == 1 and not (self.dropped or self.notes)

    def describe(self) -> str:
        """One line: what was lost, dropped and repaired."""
        if self.truncated:
            text = (
                f"truncated: read {self.complete_chunks} complete chunks; lost "
                f"{self.lost_bytes} bytes from offset {self.offset} ({self.reason})"
            )
        else:
            text = f"damaged: read {self.complete_chunks} complete chunks"
            places = [r for r in self.regions if r[1]]
            if places:
                shown = "; ".join(f"{n} at offset {o}: {why}" for o, n, why in places[:3])
                more = f"; {len(places) - 3} more" if len(places) > 3 else ""
                text += (
                    f"; lost {self.lost_bytes} bytes in {len(places)} "
                    f"place{'s' if len(places) > 1 else ''} ({shown}{more})"
                )
            ends = [why for _, n, why in self.regions if not n]
            if ends:
                text += f"; {ends[0]}"
            if self.dropped:
                text += "; dropped " + ", ".join(f"{n} {why}" for why, n in self.dropped.items())
            if self.notes:
                text += "; " + ", ".join(self.notes)
        if self.missing:
            text += (
                "; the summary lists "
                + ", ".join(f"{n} more {topic} messages" for topic, n in self.missing.items())
                + " than could be read"
            )
        return text


@dataclass
class Session:
    """One recorded session, as read from (or to be written to) one MCAP file."""

    metadata: SessionMetadata
    imu: ImuFrames
    mag: MagFrames = field(default_factory=MagFrames.empty)
    speed: dict[str, SpeedReadings] = field(default_factory=dict)
    distance: dict[str, DistanceReadings] = field(default_factory=dict)
    events: Events = field(default_factory=Events.empty)
    raw_bytes: RawByteBlocks = field(default_factory=RawByteBlocks.empty)
    path: Path | None = None
    loss: ReadLoss | None = None

    @property
    def start_ns(self) -> int:
        return int(self.imu.stamp_ns[0]) if len(self.imu) else 0

    @property
    def duration_s(self) -> float:
        return (
            (int(self.imu.stamp_ns[-1]) - int(self.imu.stamp_ns[0])) / 1e9
            if len(self.imu) > 1
            else 0.0
        )

    def speed_topics(self) -> list[str]:
        """Speed reference topics present, in the order of ``topics.SPEED_TOPICS``."""
        return [t for t in topics.SPEED_TOPICS if t in self.speed and len(self.speed[t])]
