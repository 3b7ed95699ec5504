"""The mapping file of ``imulog import csv``: a small TOML file that says which CSV columns are
which stream, in which unit, and how the sensor sits in the vehicle.

:func:`load_mapping` reads and checks it into a :class:`Mapping` (CSV paths, unit factors to SI,
the rotation from the sensor axes to the vehicle frame: x forward, y left, z up); reading the CSV
files is :mod:`.csv_reading`, building the session :mod:`.csv_session`.

The format is documented for users in ``docs/import.md``. In short::

    [session]   kind, vehicle, sensor, latitude_deg, height_m, notes, source, licence
    [time]      column, unit (s | ms | us | ns), utc_offset_s
    [imu]       axes = ["x", "-y", "-z"] or rotation = [[...], [...], [...]], match_tolerance_s
    [imu.accel] file, columns (3), unit (m/s^2 | g | mg), scale, offset
    [imu.gyro]  file, columns (3), unit (rad/s | deg/s | mrad/s), scale, offset
    [mag]       file, columns (3), unit (T | mT | uT | nT | G | mG), scale, offset
    [[speed]]   topic (obd | gps | speedometer), file, column, unit (m/s | km/h | knots | mph),
                resolution, source, where = { column = "value" }
    [[distance]] topic (odometer), file, column, unit (m | km | mi), resolution, source

Every stream may override ``time_column``, ``time_unit`` and ``utc_offset_s``. Raw values become
``(raw - offset) * scale`` in ``unit``. File paths are relative to the mapping file unless
``data_dir`` is given.

Errors: a bad mapping file raises :class:`~imulog.schemas.errors.InputError` whose message is one
line naming the file, the line and the key.
"""

from __future__ import annotations

import contextvars
import math
import re
import tomllib
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np

from imulog.schemas import topics
from imulog.schemas.errors import InputError
from imulog.schemas.units import MPS_PER_KMH, MPS_PER_KNOT, STANDARD_GRAVITY

#: Optional ``format`` marker of a mapping file.
MAPPING_FORMAT = "imulog.csv-mapping/1"

# ---- units: name -> factor to SI -----------------------------------------------------------------
ACCEL_UNITS = {
    "m/s^2": 1.0,
    "m/s2": 1.0,
    "mps2": 1.0,
    "g": STANDARD_GRAVITY,
    "mg": STANDARD_GRAVITY / 1000,
}
GYRO_UNITS = {
    "rad/s": 1.0,
    "radps": 1.0,
    "mrad/s": 1e-3,
    "deg/s": math.pi / 180,
    "dps": math.pi / 180,
}
MAG_UNITS = {
    "T": 1.0,
    "mT": 1e-3,
    "uT": 1e-6,
    "µT": 1e-6,
    "nT": 1e-9,
    "G": 1e-4,
    "gauss": 1e-4,
    "mG": 1e-7,
}
SPEED_UNITS = {
    "m/s": 1.0,
    "mps": 1.0,
    "km/h": MPS_PER_KMH,
    "kmh": MPS_PER_KMH,
    "kph": MPS_PER_KMH,
    "knots": MPS_PER_KNOT,
    "kn": MPS_PER_KNOT,
    "mph": 0.44704,
}
DISTANCE_UNITS = {"m": 1.0, "km": 1000.0, "mi": 1609.344, "ft": 0.3048}
#: Time units: name -> nanoseconds per unit (integers, so the conversion is exact).
TIME_UNITS = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "µs": 1_000, "ns": 1}

SPEED_TOPIC_NAMES = {
    "speedometer": topics.SPEEDOMETER,
    "obd": topics.OBD_SPEED,
    "gps": topics.GPS_SPEED,
}
DISTANCE_TOPIC_NAMES = {"odometer": topics.ODOMETER}

_AXIS = {"x": 0, "y": 1, "z": 2}
_KINDS = ("drive", "calibration")

_SESSION_KEYS = {
    "kind",
    "vehicle",
    "sensor",
    "protocol",
    "latitude_deg",
    "height_m",
    "notes",
    "source",
    "licence",
    "license",
    "started_at",
}
_TIME_KEYS = {"column", "unit", "utc_offset_s"}
_STREAM_KEYS = {
    "file",
    "columns",
    "unit",
    "scale",
    "offset",
    "time_column",
    "time_unit",
    "utc_offset_s",
    "delimiter",
    "header",
    "drop_empty",
}
_IMU_KEYS = {"axes", "rotation", "match_tolerance_s", "accel", "gyro"}
_REF_KEYS = (_STREAM_KEYS - {"columns"}) | {"column", "topic", "resolution", "source", "where"}
_TOP_KEYS = {
    "format",
    "session",
    "time",
    "imu",
    "mag",
    "speed",
    "distance",
    "allow_outside_data_folder",
}
#: Bounds of the numbers a mapping gives (beyond them a number cannot be meant): a UTC offset in
#: s (int64 ns stamps reach +-9.2e9 s), the accelerometer/gyro match tolerance in s, a scale or
#: offset, a height in m.
MAX_UTC_OFFSET_S = 9.0e9
MAX_MATCH_TOLERANCE_S = 60.0
MAX_SCALE = 1e12
MAX_HEIGHT_M = (-500.0, 10_000.0)


# ---- the mapping ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class TimeSpec:
    """The time column: name, nanoseconds per unit, and the offset (ns) that makes it UTC."""

    column: str | int
    ns_per_unit: int
    utc_offset_ns: int
    utc_known: bool


@dataclass(frozen=True)
class Stream:
    """Columns of one CSV file that make one stream: SI value = ``(raw - offset) * scale * factor``.

    ``columns``: names (or 1-based numbers when the file has no header); ``scale``/``offset`` (k,)
    per column; ``factor`` the unit's factor to SI; ``where`` keeps only rows whose column equals
    the given text; ``label`` names the mapping table, for messages.
    """

    label: str
    file: Path
    columns: tuple[str | int, ...]
    factor: float
    scale: np.ndarray
    offset: np.ndarray
    time: TimeSpec
    delimiter: str = ","
    header: bool = True
    drop_empty: bool = False
    where: tuple[tuple[str | int, str], ...] = ()


@dataclass(frozen=True)
class Reference:
    """A speed or distance reference: its topic, its stream, resolution (SI) and source text."""

    topic: str
    stream: Stream
    resolution: float
    source: str


@dataclass
class Mapping:
    """A parsed mapping file. ``rotation`` (3, 3) takes sensor axes to vehicle axes:
    ``v_vehicle = rotation @ v_sensor``."""

    path: Path
    metadata: dict[str, Any]
    accel: Stream
    gyro: Stream
    rotation: np.ndarray
    match_tolerance_ns: int
    mag: Stream | None = None
    mag_rotation: np.ndarray | None = None
    speed: list[Reference] = field(default_factory=list)
    distance: list[Reference] = field(default_factory=list)


class _Text:
    """Finds the line of a table or key in the mapping's text, for error messages (best effort:
    dotted keys and inline tables fall back to the table's header line)."""

    _HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.lines = text.splitlines()

    def line(self, table: str, key: str | None = None, index: int = 0) -> int | None:
        current, count, found_header = "", -1, None
        for no, raw in enumerate(self.lines, start=1):
            m = self._HEADER.match(raw)
            if m:
                current = m.group(2).replace(" ", "")
                if current == table:
                    count += 1
                    if count == index:
                        found_header = no
                        if key is None:
                            return no
                continue
            if (
                found_header is not None
                and current == table
                and count == index
                and key
                and re.match(rf"^\s*\"?{re.escape(key)}\"?\s*=", raw)
            ):
                return no
            if (
                table == ""
                and current == ""
                and key
                and re.match(rf"^\s*{re.escape(key)}\s*=", raw)
            ):
                return no
        return found_header

    def error(self, table: str, key: str | None, reason: str, index: int = 0) -> InputError:
        line = self.line(f"{table}.{key}" if table else str(key)) if key else None
        if line is None or (key and self.line(table, key, index) != self.line(table, None, index)):
            line = self.line(table, key, index)
        where = f"{self.path}:{line}" if line else str(self.path)
        what = f"[{table}]" if table else "top level"
        if key:
            what += f" {key}"
        return InputError(where, f"{what}: {reason}")


def _is_num(v: object) -> bool:
    """A finite TOML number (not a bool, not inf or nan)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _number(
    text: _Text, table: str, doc: dict, key: str, low: float, high: float, what: str, index: int = 0
) -> float:
    """``doc[key]``, a finite number within ``[low, high]``.

    Raises:
        InputError: anything else (names the file, line and key).
    """
    value = doc[key]
    if not _is_num(value) or not low <= value <= high:
        raise text.error(
            table,
            key,
            f"expected {what} (a finite number within {low:g} .. {high:g}), got {value!r}",
            index,
        )
    return float(value)


def _check_keys(text: _Text, table: str, doc: dict, allowed: set[str], index: int = 0) -> None:
    for key in doc:
        if key not in allowed:
            raise text.error(
                table, key, f"unknown key (expected one of: {', '.join(sorted(allowed))})", index
            )


def _unit(text: _Text, table: str, doc: dict, units: dict[str, float], index: int = 0) -> float:
    if "unit" not in doc:
        raise text.error(table, None, f"missing key 'unit' (one of: {', '.join(units)})", index)
    name = doc["unit"]
    if name not in units:
        raise text.error(
            table, "unit", f"unknown unit {name!r} (one of: {', '.join(units)})", index
        )
    return units[name]


def _per_column(
    text: _Text, table: str, doc: dict, key: str, k: int, default: float, index: int = 0
) -> np.ndarray:
    value = doc.get(key, default)
    if _is_num(value):
        out = np.full(k, float(value))
    elif isinstance(value, list) and len(value) == k and all(_is_num(v) for v in value):
        out = np.array(value, dtype=np.float64)
    else:
        raise text.error(
            table,
            key,
            f"expected a finite number or a list of {k} finite numbers, got {_short(value)}",
            index,
        )
    if (np.abs(out) > MAX_SCALE).any() or (key == "scale" and (out == 0).any()):
        raise text.error(
            table,
            key,
            f"expected numbers within +-{MAX_SCALE:g}"
            + (", not 0" if key == "scale" else "")
            + f", got {_short(value)}",
            index,
        )
    return out


def _short(value: object) -> str:
    """``repr(value)``, cut to 60 characters (a mapping's value in a message)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _offset_ns(value: object) -> int:
    """Seconds (TOML number) to integer ns, through the shortest decimal of the float."""
    return int((Decimal(repr(float(value))) * 1_000_000_000).to_integral_value())


def _time_spec(
    text: _Text, table: str, doc: dict, default: TimeSpec | None, index: int = 0
) -> TimeSpec:
    column = doc.get("time_column", default.column if default else None)
    if column is None:
        raise text.error(table, None, "no time column: give [time] column or time_column", index)
    unit = doc.get("time_unit")
    if unit is not None and unit not in TIME_UNITS:
        raise text.error(
            table, "time_unit", f"unknown unit {unit!r} (one of: {', '.join(TIME_UNITS)})", index
        )
    ns = TIME_UNITS[unit] if unit else (default.ns_per_unit if default else TIME_UNITS["s"])
    if "utc_offset_s" in doc:
        offset = _number(
            text,
            table,
            doc,
            "utc_offset_s",
            -MAX_UTC_OFFSET_S,
            MAX_UTC_OFFSET_S,
            "a number of seconds",
            index,
        )
        return TimeSpec(column, ns, _offset_ns(offset), True)
    if default is not None:
        return TimeSpec(column, ns, default.utc_offset_ns, default.utc_known)
    return TimeSpec(column, ns, 0, False)


def _file(
    text: _Text, table: str, doc: dict, base: Path, index: int = 0, outside: bool = False
) -> Path:
    """The CSV path of a stream: inside the data folder ``base`` (symlinks resolved), unless
    the mapping sets ``allow_outside_data_folder = true``."""
    name = doc.get("file")
    if not isinstance(name, str) or not name or "\x00" in name:
        raise text.error(
            table,
            "file" if "file" in doc else None,
            "missing or empty key 'file' (a CSV path)",
            index,
        )
    path = base / name
    if not outside:
        try:
            inside = path.resolve().is_relative_to(base.resolve())
        except (OSError, RuntimeError):
            inside = False
        if not inside:
            raise text.error(
                table,
                "file",
                f"{_short(name)} is outside the data folder "
                f"{base} (set allow_outside_data_folder = true at "
                f"the top of the mapping to allow it)",
                index,
            )
    return path


def _columns(
    text: _Text, table: str, doc: dict, k: int, header: bool, index: int = 0
) -> tuple[str | int, ...]:
    key = "columns" if k > 1 else "column"
    value = doc.get(key)
    if value is None:
        raise text.error(table, None, f"missing key {key!r}", index)
    cols = value if isinstance(value, list) else [value]
    if len(cols) != k:
        raise text.error(table, key, f"expected {k} column(s), got {len(cols)}", index)
    want = int if not header else str
    if not all(isinstance(c, want) and not isinstance(c, bool) for c in cols):
        kind = "column numbers (1-based; the file has no header)" if not header else "column names"
        raise text.error(table, key, f"expected {kind}, got {value!r}", index)
    if not header and any(c < 1 for c in cols):  # type: ignore[operator]
        raise text.error(table, key, "column numbers start at 1", index)
    return tuple(cols)


def _stream(
    text: _Text,
    table: str,
    doc: object,
    k: int,
    units: dict[str, float],
    base: Path,
    time: TimeSpec | None,
    allowed: set[str],
    index: int = 0,
) -> Stream:
    if not isinstance(doc, dict):
        raise text.error(table, None, "expected a table", index)
    _check_keys(text, table, doc, allowed, index)
    header = doc.get("header", True)
    if not isinstance(header, bool):
        raise text.error(table, "header", "expected true or false", index)
    delimiter = doc.get("delimiter", ",")
    if not isinstance(delimiter, str) or len(delimiter) != 1:
        raise text.error(table, "delimiter", "expected one character", index)
    spec = _time_spec(text, table, doc, time, index)
    if isinstance(spec.column, int) == header:
        raise text.error(
            table,
            "time_column",
            "give a column name (or a 1-based number with header = false)",
            index,
        )
    where: list[tuple[str | int, str]] = []
    given = doc.get("where", {})
    if not isinstance(given, dict):
        raise text.error(
            table,
            "where",
            f'expected a table like {{ column = "value" }}, got {_short(given)}',
            index,
        )
    for col, value in given.items():
        if not isinstance(value, str | int | float) or isinstance(value, bool):
            raise text.error(
                table, "where", f"the value of {col!r} must be text or a number", index
            )
        if not header and not col.isdigit():
            raise text.error(
                table,
                "where",
                f"{col!r}: give a 1-based column number (the file has no header)",
                index,
            )
        where.append((col if header else int(col), str(value)))
    return Stream(
        label=table,
        file=_file(text, table, doc, base, index, _OUTSIDE.get()),
        columns=_columns(text, table, doc, k, header, index),
        factor=_unit(text, table, doc, units, index),
        scale=_per_column(text, table, doc, "scale", k, 1.0, index),
        offset=_per_column(text, table, doc, "offset", k, 0.0, index),
        time=spec,
        delimiter=delimiter,
        header=header,
        drop_empty=bool(doc.get("drop_empty", False)),
        where=tuple(where),
    )


def axis_map_rotation(axes: list[str]) -> np.ndarray:
    """Rotation (3, 3) from an axis map: ``axes[i]`` is the vehicle axis (``"x"``, ``"-y"``, ...)
    that sensor axis i points along, e.g. ``["x", "-y", "-z"]`` for a [forward, right, down]
    sensor. Column i of the result is that unit vector, so ``v_vehicle = R @ v_sensor``.

    Raises:
        ValueError: not three distinct axes, or a reflection (a left-handed map).
    """
    if len(axes) != 3:
        raise ValueError(f"expected 3 axes, got {len(axes)}")
    R = np.zeros((3, 3))
    for i, a in enumerate(axes):
        s = str(a).strip().lower()
        sign = -1.0 if s.startswith("-") else 1.0
        name = s.lstrip("+-")
        if name not in _AXIS:
            raise ValueError(f"{a!r} is not an axis (x, y, z with an optional sign)")
        R[_AXIS[name], i] = sign
    if not np.allclose(np.abs(R).sum(axis=0), 1) or not np.allclose(np.abs(R).sum(axis=1), 1):
        raise ValueError(f"{axes} does not name each vehicle axis once")
    if np.linalg.det(R) < 0:
        raise ValueError(f"{axes} is a reflection (left-handed): flip the sign of one axis")
    return R


def checked_rotation(matrix: object, tolerance: float = 1e-3) -> np.ndarray:
    """A rotation matrix (3, 3) given by rows ``matrix`` (vehicle from sensor), made exactly
    orthonormal (nearest rotation, by SVD) when it is within ``tolerance`` of one.

    Raises:
        ValueError: not 3x3, not orthonormal within ``tolerance``, or a reflection.
    """
    R = np.asarray(matrix, dtype=np.float64)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise ValueError(f"expected 3 rows of 3 numbers, got shape {R.shape}")
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > tolerance:
        raise ValueError(f"rows are not orthonormal (|R R^T - I| = {err:.2g} > {tolerance})")
    u, _, vt = np.linalg.svd(R)
    R = u @ vt
    if np.linalg.det(R) < 0:
        raise ValueError("is a reflection (determinant -1): flip the sign of one row")
    return R


def _rotation(text: _Text, table: str, doc: dict) -> np.ndarray:
    if "axes" in doc and "rotation" in doc:
        raise text.error(table, "rotation", "give either axes or rotation, not both")
    try:
        if "axes" in doc:
            axes = doc["axes"]
            if not isinstance(axes, list):
                raise ValueError(f'expected a list like ["x", "-y", "-z"], got {axes!r}')
            return axis_map_rotation(axes)
        if "rotation" in doc:
            return checked_rotation(doc["rotation"])
    except (ValueError, TypeError) as err:
        raise text.error(table, "axes" if "axes" in doc else "rotation", str(err)) from err
    return np.eye(3)


def _reference(
    text: _Text,
    table: str,
    doc: object,
    index: int,
    base: Path,
    time: TimeSpec,
    names: dict[str, str],
    units: dict[str, float],
) -> Reference:
    if not isinstance(doc, dict):
        raise text.error(table, None, "expected a table", index)
    _check_keys(text, table, doc, _REF_KEYS, index)
    topic = doc.get("topic")
    full = names.get(topic, topic if topic in names.values() else None)  # type: ignore[arg-type]
    if full is None:
        raise text.error(
            table,
            "topic" if "topic" in doc else None,
            f"topic must be one of {', '.join(names)} (or the full topic name), got {topic!r}",
            index,
        )
    stream = _stream(text, table, doc, 1, units, base, time, _REF_KEYS, index)
    resolution = doc.get("resolution", 0.0)
    if not _is_num(resolution) or not 0 <= resolution <= MAX_SCALE:
        raise text.error(
            table, "resolution", "expected a finite number >= 0 (in the column's unit)", index
        )
    source = doc.get("source", topic)
    return Reference(full, stream, float(resolution) * stream.scale[0] * stream.factor, str(source))


def load_mapping(path: str | Path, data_dir: str | Path | None = None) -> Mapping:
    """Read and check a mapping file. CSV paths are relative to ``data_dir`` or, by default, to
    the mapping file's folder.

    Raises:
        InputError: the file cannot be read, is not TOML, or says something invalid (names the
            file, the line and the key).
    """
    path = Path(path)
    try:
        raw = path.read_text(encoding="utf-8")
    except OSError as err:
        raise InputError(str(path), f"cannot read mapping ({err.strerror or err})") from err
    except UnicodeDecodeError as err:
        raise InputError(str(path), f"mapping is not UTF-8 text ({err.reason})") from err
    try:
        doc = tomllib.loads(raw)
    except RecursionError as err:
        raise InputError(str(path), "not a mapping: values nested too deeply") from err
    except tomllib.TOMLDecodeError as err:
        m = re.search(r"\(at line (\d+), column (\d+)\)", str(err))
        where = f"{path}:{m.group(1)}" if m else str(path)
        msg = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(err))
        col = f" (column {m.group(2)})" if m else ""
        raise InputError(where, f"not valid TOML: {msg}{col}") from err
    text = _Text(path, raw)
    base = Path(data_dir) if data_dir is not None else path.parent
    _check_keys(text, "", doc, _TOP_KEYS)
    outside = doc.get("allow_outside_data_folder", False)
    if not isinstance(outside, bool):
        raise text.error("", "allow_outside_data_folder", "expected true or false")
    token = _OUTSIDE.set(outside)
    try:
        return _load(path, doc, text, base)
    finally:
        _OUTSIDE.reset(token)


#: The mapping being read allows CSV files outside its data folder.
_OUTSIDE: contextvars.ContextVar[bool] = contextvars.ContextVar("outside", default=False)


def _load(path: Path, doc: dict, text: _Text, base: Path) -> Mapping:
    """The checked mapping of a parsed TOML document (see :func:`load_mapping`)."""
    if "format" in doc and doc["format"] != MAPPING_FORMAT:
        raise text.error("", "format", f"expected {MAPPING_FORMAT!r}, got {doc['format']!r}")

    session = doc.get("session", {})
    if not isinstance(session, dict):
        raise text.error("session", None, "expected a table")
    _check_keys(text, "session", session, _SESSION_KEYS)
    kind = session.get("kind", "drive")
    if kind not in _KINDS:
        raise text.error("session", "kind", f"expected one of {', '.join(_KINDS)}, got {kind!r}")
    if "latitude_deg" in session:
        _number(text, "session", session, "latitude_deg", -90, 90, "degrees")
    if "height_m" in session:
        _number(text, "session", session, "height_m", *MAX_HEIGHT_M, "metres")
    for key in _SESSION_KEYS - {"latitude_deg", "height_m", "started_at"}:
        if key in session and not isinstance(session[key], str):
            raise text.error("session", key, f"expected text, got {_short(session[key])}")

    tdoc = doc.get("time", {})
    if not isinstance(tdoc, dict):
        raise text.error("time", None, "expected a table")
    _check_keys(text, "time", tdoc, _TIME_KEYS)
    time = None
    if "unit" in tdoc and tdoc["unit"] not in TIME_UNITS:
        raise text.error(
            "time", "unit", f"unknown unit {tdoc['unit']!r} (one of: {', '.join(TIME_UNITS)})"
        )
    if "utc_offset_s" in tdoc:
        _number(
            text,
            "time",
            tdoc,
            "utc_offset_s",
            -MAX_UTC_OFFSET_S,
            MAX_UTC_OFFSET_S,
            "a number of seconds",
        )
    if "column" in tdoc and not isinstance(tdoc["column"], str | int):
        raise text.error("time", "column", "expected a column name (or a 1-based number)")
    if tdoc:
        time = _time_spec(
            text,
            "time",
            {
                "time_column": tdoc.get("column"),
                "time_unit": tdoc.get("unit"),
                **({"utc_offset_s": tdoc["utc_offset_s"]} if "utc_offset_s" in tdoc else {}),
            },
            None,
        )

    imu = doc.get("imu")
    if not isinstance(imu, dict):
        raise text.error("imu", None, "missing [imu] table (with [imu.accel] and [imu.gyro])")
    _check_keys(text, "imu", imu, _IMU_KEYS)
    for part in ("accel", "gyro"):
        if part not in imu:
            raise text.error("imu", None, f"missing [imu.{part}] table")
    accel = _stream(text, "imu.accel", imu["accel"], 3, ACCEL_UNITS, base, time, _STREAM_KEYS)
    gyro = _stream(text, "imu.gyro", imu["gyro"], 3, GYRO_UNITS, base, time, _STREAM_KEYS)
    rotation = _rotation(text, "imu", imu)
    tol = 0.0
    if "match_tolerance_s" in imu:
        tol = _number(
            text,
            "imu",
            imu,
            "match_tolerance_s",
            0.0,
            MAX_MATCH_TOLERANCE_S,
            "a number of seconds >= 0",
        )

    mapping = Mapping(path, dict(session), accel, gyro, rotation, _offset_ns(tol))
    if "mag" in doc:
        mag = doc["mag"]
        if not isinstance(mag, dict):
            raise text.error("mag", None, "expected a table")
        mapping.mag = _stream(
            text,
            "mag",
            {k: v for k, v in mag.items() if k not in ("axes", "rotation")},
            3,
            MAG_UNITS,
            base,
            time,
            _STREAM_KEYS,
        )
        mapping.mag_rotation = (
            _rotation(text, "mag", mag) if ("axes" in mag or "rotation" in mag) else rotation
        )
    for key, names, units, out in (
        ("speed", SPEED_TOPIC_NAMES, SPEED_UNITS, mapping.speed),
        ("distance", DISTANCE_TOPIC_NAMES, DISTANCE_UNITS, mapping.distance),
    ):
        entries = doc.get(key, [])
        if not isinstance(entries, list):
            raise text.error("", key, f"expected [[{key}]] tables")
        for i, entry in enumerate(entries):
            ref = _reference(text, key, entry, i, base, time, names, units)  # type: ignore[arg-type]
            if any(r.topic == ref.topic for r in out):
                raise text.error(key, "topic", f"{ref.topic} is given twice", i)
            out.append(ref)
    return mapping
