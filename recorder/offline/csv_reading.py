"""Reading the CSV files a mapping names (:mod:`.csv_mapping`): one :class:`~.csv_mapping.Stream`
at a time, into int64 ns stamps and SI values, and pairing the stamps of two streams.

Nothing is resampled or interpolated. Errors: a CSV that is missing, malformed or does not fit its
stream raises :class:`~imulog.schemas.errors.InputError` whose message is one line naming the file,
the line and the column.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pcsv

from imulog.recorder.offline.csv_mapping import Stream
from imulog.schemas.errors import InputError


class CsvFileMissingError(InputError):
    """A CSV file the mapping names is not where its paths say (see
    :func:`~.csv_session.import_csv`, which says how to point at them)."""


#: int64 ns: a stamp must stay within this (a time column near int64 max cannot be one).
_MAX_NS = 2**63 - 1
_NUMBER = r"^\s*[-+]?((\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|nan|NaN|inf|Inf|infinity)\s*$"


def _data_lines(path: Path, header: bool) -> list[int]:
    """Physical line numbers (1-based) of the data rows of ``path`` (non-empty lines after the
    header); used only to name the line in an error."""
    with open(path, "rb") as fh:
        lines = fh.read().splitlines()
    numbers = [i + 1 for i, line in enumerate(lines) if line.strip()]
    return numbers[1:] if header else numbers


def _key(col: str | int) -> str:
    """Column key in the Arrow table: the name, or pyarrow's ``f<i>`` for 1-based number i."""
    return col if isinstance(col, str) else f"f{col - 1}"


def _name(stream: Stream, col: str | int) -> str:
    return f"column {col!r}" if stream.header else f"column {col}"


def _read_table(
    stream: Stream, numeric: list[str | int], text_cols: list[str | int], time_int: bool
) -> tuple[pa.Table, list[str]]:
    """Read the needed columns of the stream's file; numeric columns as float64 (the time column
    as int64 when ``time_int``). Returns the table (columns keyed by str) and the keys in order."""
    path = stream.file
    if not path.is_file():
        raise CsvFileMissingError(
            str(path),
            f"CSV file not found (named in [{stream.label}] file; looked in {path.parent})",
        )
    invalid: list[pcsv.InvalidRow] = []

    def on_invalid(row: pcsv.InvalidRow) -> str:
        invalid.append(row)
        return "skip"

    read = pcsv.ReadOptions(autogenerate_column_names=not stream.header, use_threads=True)
    parse = pcsv.ParseOptions(delimiter=stream.delimiter, invalid_row_handler=on_invalid)
    try:
        header = pcsv.open_csv(path, read_options=read, parse_options=parse).schema.names
    except pa.ArrowInvalid as err:  # its text quotes the file: not shown
        raise InputError(
            f"{path}:1", "cannot read a CSV header (not a CSV file, or another delimiter?)"
        ) from err
    except OSError as err:
        raise InputError(f"{path}:1", f"cannot read CSV ({err.strerror or 'read error'})") from err
    invalid.clear()

    key = _key
    for col in [stream.time.column, *numeric, *text_cols]:
        if key(col) not in header:
            what = (
                f"no column {col!r} among its {len(header)} columns"
                if stream.header
                else f"no column {col}: the file has {len(header)} columns"
            )
            raise InputError(f"{path}:1", f"{what} (named in [{stream.label}])")
    types = {key(c): pa.float64() for c in numeric}
    types[key(stream.time.column)] = pa.int64() if time_int else pa.float64()
    for c in text_cols:
        types[key(c)] = pa.string()
    wanted = list(
        dict.fromkeys([key(stream.time.column), *map(key, numeric), *map(key, text_cols)])
    )
    convert = pcsv.ConvertOptions(
        include_columns=wanted,
        column_types=types,
        null_values=["", "NA", "N/A", "null", "NULL", "None"],
        strings_can_be_null=False,
    )
    try:
        table = pcsv.read_csv(path, read_options=read, parse_options=parse, convert_options=convert)
    except pa.ArrowInvalid as err:
        # a value that is not a number: find its row with every column read as text
        names = {key(c): c for c in [stream.time.column, *numeric, *text_cols]}
        _diagnose(stream, [k for k in wanted if types[k] != pa.string()], names)
        raise InputError(str(path), "cannot parse CSV (a malformed row)") from err
    except OSError as err:
        raise InputError(str(path), f"cannot read CSV ({err.strerror or 'read error'})") from err
    if invalid:
        raw = invalid[0].text
        with open(path, "rb") as fh:
            lines = fh.read().decode("utf-8", "replace").splitlines()
        line = next((i + 1 for i, s in enumerate(lines) if s == raw), None)
        where = f"{path}:{line}" if line else str(path)
        raise InputError(
            where, f"expected {invalid[0].expected_columns} fields, got {invalid[0].actual_columns}"
        )
    return table, wanted


def _diagnose(stream: Stream, wanted: list[str], names: dict[str, str | int]) -> None:
    """Raise the InputError naming the first value of ``wanted`` columns that is not a number."""
    read = pcsv.ReadOptions(autogenerate_column_names=not stream.header)
    parse = pcsv.ParseOptions(delimiter=stream.delimiter, invalid_row_handler=lambda r: "skip")
    convert = pcsv.ConvertOptions(
        include_columns=wanted,
        column_types={k: pa.string() for k in wanted},
        null_values=[],
        strings_can_be_null=False,
    )
    table = pcsv.read_csv(
        stream.file, read_options=read, parse_options=parse, convert_options=convert
    )
    nulls = {"", "NA", "N/A", "null", "NULL", "None"}
    for k in wanted:
        col = table[k]
        ok = pc.or_(pc.match_substring_regex(col, _NUMBER), pc.is_in(col, pa.array(sorted(nulls))))
        bad = np.flatnonzero(~ok.to_numpy(zero_copy_only=False))
        if len(bad):
            row = int(bad[0])
            line = _data_lines(stream.file, stream.header)[row]
            value = str(col[row].as_py())
            shown = f"{value!r} is" if len(value) <= 16 and value.isprintable() else "the value is"
            raise InputError(
                f"{stream.file}:{line}", f"{_name(stream, names.get(k, k))}: {shown} not a number"
            )


def _fail_at(stream: Stream, row: int, col: str | int, reason: str) -> InputError:
    line = _data_lines(stream.file, stream.header)[row]
    return InputError(f"{stream.file}:{line}", f"{_name(stream, col)}: {reason}")


@dataclass
class StreamSamples:
    """One stream read from its CSV: stamps (n,) int64 ns, values (n, k) SI, and the rows kept."""

    stamp_ns: np.ndarray
    values: np.ndarray
    rows: np.ndarray


def to_stamp_ns(values: np.ndarray, ns_per_unit: int, offset_ns: int) -> np.ndarray:
    """Integer ns stamps from a time column (n,) in a unit of ``ns_per_unit`` ns, plus
    ``offset_ns``. Float values are split into whole units and a fraction so that epoch-sized
    stamps keep sub-microsecond precision."""
    if values.dtype.kind in "iu":
        return values.astype(np.int64) * ns_per_unit + offset_ns
    whole = np.floor(values)
    return (
        whole.astype(np.int64) * ns_per_unit
        + np.round((values - whole) * ns_per_unit).astype(np.int64)
        + offset_ns
    )


def read_stream(stream: Stream) -> StreamSamples:
    """Read one stream: SI values ``(raw - offset) * scale * factor`` (n, k) and ns stamps (n,).

    Raises:
        InputError: missing file or column, a value that is not a number, an empty value (unless
            ``drop_empty``), a time that does not increase (names the file, line and column).
    """
    where_cols = [c for c, _ in stream.where]
    time_int = stream.time.ns_per_unit == 1
    table, _ = _read_table(stream, list(stream.columns), where_cols, time_int)
    n = table.num_rows
    keep = np.ones(n, dtype=bool)
    for col, value in stream.where:
        keep &= pc.equal(table[_key(col)], value).to_numpy(zero_copy_only=False)
    value_keys = [_key(c) for c in stream.columns]
    tkey = _key(stream.time.column)
    cols = [tkey, *value_keys]
    names = [stream.time.column, *stream.columns]
    empty = np.column_stack([table[c].is_null().to_numpy(zero_copy_only=False) for c in cols])
    if stream.drop_empty:
        keep &= ~empty.any(axis=1)
    bad = empty & keep[:, None]
    if bad.any():
        row, j = np.argwhere(bad)[0]
        raise _fail_at(
            stream, int(row), names[j], "empty value (set drop_empty = true to skip such rows)"
        )
    rows = np.flatnonzero(keep)
    if not len(rows):
        raise InputError(
            str(stream.file),
            f"no rows left for [{stream.label}]"
            + (f" after where {dict(stream.where)}" if stream.where else ""),
        )
    t = table[tkey].to_numpy(zero_copy_only=False)[rows]
    raw = np.column_stack([table[c].to_numpy(zero_copy_only=False) for c in value_keys])[rows]
    finite = np.isfinite(raw)
    if t.dtype.kind == "f":
        finite = np.column_stack([np.isfinite(t), finite])
    else:
        finite = np.column_stack([np.ones(len(t), bool), finite])
    if not finite.all():
        r, j = np.argwhere(~finite)[0]
        raise _fail_at(stream, int(rows[r]), names[j], "not a finite number")
    # a time that is no int64 ns stamp (near int64 max, say) is refused before it wraps
    ns = t.astype(np.float64) * stream.time.ns_per_unit + stream.time.utc_offset_ns
    out = np.flatnonzero(~(np.abs(ns) < 0.99 * _MAX_NS))
    if len(out):
        raise _fail_at(
            stream,
            int(rows[out[0]]),
            stream.time.column,
            "time out of range (beyond what int64 nanoseconds hold, with utc_offset_s)",
        )
    stamp = to_stamp_ns(t, stream.time.ns_per_unit, stream.time.utc_offset_ns)
    back = np.flatnonzero(np.diff(stamp) <= 0)
    if len(back):
        r = int(back[0]) + 1
        raise _fail_at(
            stream,
            int(rows[r]),
            stream.time.column,
            f"time does not increase ({t[r]!r} after {t[r - 1]!r})",
        )
    with np.errstate(over="ignore", invalid="ignore"):
        values = (raw - stream.offset) * stream.scale * stream.factor
    bad = ~np.isfinite(values)
    if bad.any():
        r, j = np.argwhere(bad)[0]
        raise _fail_at(
            stream,
            int(rows[r]),
            stream.columns[j],
            "not a finite number after offset, scale and unit",
        )
    return StreamSamples(stamp, values, rows)


def match_stamps(
    a_ns: np.ndarray, b_ns: np.ndarray, tolerance_ns: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(ia, ib)`` pairing increasing stamps ``a_ns`` (n,) and ``b_ns`` (m,) int64 ns:
    equal stamps with ``tolerance_ns = 0``, else each ``a`` with the nearest ``b`` no further than
    ``tolerance_ns`` (a ``b`` taken by two ``a`` goes to the nearer one). Unpaired samples are
    left out; nothing is interpolated."""
    if tolerance_ns <= 0:
        _, ia, ib = np.intersect1d(a_ns, b_ns, assume_unique=True, return_indices=True)
        return ia, ib
    if not len(a_ns) or not len(b_ns):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    j = (
        np.clip(np.searchsorted(b_ns, a_ns), 1, len(b_ns) - 1)
        if len(b_ns) > 1
        else np.zeros(len(a_ns), np.int64)
    )
    if len(b_ns) > 1:
        left = j - 1
        j = np.where(np.abs(b_ns[left] - a_ns) <= np.abs(b_ns[j] - a_ns), left, j)
    d = np.abs(b_ns[j] - a_ns)
    ok = d <= tolerance_ns
    ia, ib, d = np.flatnonzero(ok), j[ok], d[ok]
    # one a per b: keep the nearest (stable order by distance, then first occurrence per b)
    order = np.lexsort((d, ib))
    first = np.ones(len(order), dtype=bool)
    first[1:] = ib[order][1:] != ib[order][:-1]
    chosen = np.sort(order[first])
    return ia[chosen], ib[chosen]
