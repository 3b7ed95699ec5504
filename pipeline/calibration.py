"""The accelerometer calibration as a value: what ``estimate`` produces and ``correct`` applies.

Model (sensor frame, SI): per axis ``out = (1 + scale_factor) a + bias``; full model
``out = matrix @ a + matrix_bias`` with ``matrix`` (3, 3) whose diagonal is ``1 + SF`` and whose
off-diagonal terms are the misalignment / cross-axis sensitivity.

Stored as the ``calibration`` table (one row per axis, :data:`imulog.pipeline.columns.CALIBRATION`)
in Parquet, or as JSON (the same numbers plus the per-repetition estimates and notes). Either file
is accepted by ``imulog process --calibration``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from imulog.pipeline import columns as cols
from imulog.pipeline.errors import CalibrationError
from imulog.pipeline.params import Params
from imulog.schemas import files
from imulog.schemas.reader import read_session

#: ``method`` values.
SIX_POSITION = "six-position"  # and cols.IN_RUN
#: JSON ``format`` marker.
JSON_FORMAT = "imulog.calibration/1"
#: What a loaded calibration may hold (see :meth:`Calibration.check`): |bias| m/s^2 (about 1 g:
#: more is a mounting or axis error, not a bias), |scale factor|, the condition number of the
#: full matrix, and gravity (m/s^2; Earth's surface spans 9.76-9.84).
MAX_BIAS = 10.0
MAX_SCALE_FACTOR = 0.5
MAX_MATRIX_CONDITION = 10.0
GRAVITY_RANGE = (9.7, 9.9)


def _vec(value: Iterable[float | None] | None, default: float = math.nan) -> np.ndarray:
    if value is None:
        return np.full(3, default)
    return np.array([default if v is None else v for v in value], dtype=np.float64).reshape(3)


@dataclass
class Calibration:
    """One accelerometer calibration. Vectors are (3,) per sensor axis x, y, z; NaN = unknown.

    ``bias`` m/s^2, ``scale_factor`` dimensionless, their ``*_deviation`` the sample standard
    deviation over ``repetitions``; ``matrix`` (3, 3) and ``matrix_bias`` (3,) m/s^2 the full model,
    ``residual`` (3,) m/s^2 its RMS misfit over the holds; ``gravity`` the g used (m/s^2);
    ``source`` the session or file it came from; ``source_sha256`` that file's hash; ``start_ns``
    when the calibration session started; ``repetition_table`` the per-repetition estimates
    (``calibration_repetitions``) and ``holds`` the static holds used (``static_intervals``),
    when known (neither is kept in the calibration table itself).
    """

    bias: np.ndarray
    scale_factor: np.ndarray
    bias_deviation: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    scale_factor_deviation: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    repetitions: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=np.int64))
    matrix: np.ndarray = field(default_factory=lambda: np.full((3, 3), math.nan))
    matrix_bias: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    residual: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    gravity: float = math.nan
    source: str = ""
    source_sha256: str = ""
    method: str = SIX_POSITION
    start_ns: int | None = None
    notes: list[str] = field(default_factory=list)
    repetition_table: pa.Table | None = None
    holds: pa.Table | None = None

    def __post_init__(self) -> None:
        self.bias = _vec(self.bias)
        self.scale_factor = _vec(self.scale_factor)
        self.bias_deviation = _vec(self.bias_deviation)
        self.scale_factor_deviation = _vec(self.scale_factor_deviation)
        self.repetitions = np.asarray(self.repetitions, dtype=np.int64).reshape(3)
        self.matrix = np.asarray(self.matrix, dtype=np.float64).reshape(3, 3)
        self.matrix_bias = _vec(self.matrix_bias)
        self.residual = _vec(self.residual)

    @classmethod
    def none(cls) -> Calibration:
        """No calibration: bias 0, scale factor 0 (the drive falls back to its in-run bias)."""
        return cls(np.zeros(3), np.zeros(3), source=cols.IN_RUN, method=cols.IN_RUN)

    @property
    def has_matrix(self) -> bool:
        return bool(np.isfinite(self.matrix).all() and np.isfinite(self.matrix_bias).all())

    # ---- the calibration table -----------------------------------------------------------------
    def to_table(
        self, in_run_bias: np.ndarray | None = None, metadata: dict[str, str] | None = None
    ) -> pa.Table:
        """The ``calibration`` table (3 rows); ``in_run_bias`` (3,) m/s^2 for a drive."""
        data: dict[str, object] = {
            cols.AXIS: list(cols.AXES),
            cols.BIAS: self.bias,
            cols.SCALE_FACTOR: self.scale_factor,
            cols.BIAS_DEVIATION: self.bias_deviation,
            cols.SCALE_FACTOR_DEVIATION: self.scale_factor_deviation,
            cols.REPETITIONS: self.repetitions,
            cols.MATRIX_BIAS: self.matrix_bias,
            cols.RESIDUAL: self.residual,
            cols.GRAVITY: np.full(3, self.gravity),
            cols.IN_RUN_BIAS: _vec(in_run_bias),
            cols.SOURCE: [self.source] * 3,
            cols.METHOD: [self.method] * 3,
        }
        for j in range(3):
            data[cols.MATRIX[j]] = self.matrix[:, j]
        meta = {
            "imulog.calibration_source_sha256": self.source_sha256,
            "imulog.calibration_start_ns": "" if self.start_ns is None else str(self.start_ns),
            "imulog.notes": json.dumps(self.notes),
            **(metadata or {}),
        }
        return cols.CALIBRATION.table(data, meta)

    @classmethod
    def from_table(cls, table: pa.Table, where: str = "calibration table") -> Calibration:
        """Read back a ``calibration`` table (as written by :meth:`to_table`)."""
        missing = [n for n in cols.CALIBRATION.names if n not in table.column_names]
        if missing or table.num_rows != 3:
            raise CalibrationError(
                where, f"not a calibration table (missing {missing}, {table.num_rows} rows)"
            )
        axes = table[cols.AXIS].to_pylist()
        if axes != list(cols.AXES):
            raise CalibrationError(where, f"axis rows are {axes}, expected x, y, z")

        def col(name: str) -> np.ndarray:
            return np.array(
                [math.nan if v is None else v for v in table[name].to_pylist()], dtype=np.float64
            )

        meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
        start = meta.get("imulog.calibration_start_ns", "")
        return cls(
            bias=col(cols.BIAS),
            scale_factor=col(cols.SCALE_FACTOR),
            bias_deviation=col(cols.BIAS_DEVIATION),
            scale_factor_deviation=col(cols.SCALE_FACTOR_DEVIATION),
            repetitions=np.nan_to_num(col(cols.REPETITIONS)).astype(np.int64),
            matrix=np.column_stack([col(m) for m in cols.MATRIX]),
            matrix_bias=col(cols.MATRIX_BIAS),
            residual=col(cols.RESIDUAL),
            gravity=float(col(cols.GRAVITY)[0]),
            source=str(table[cols.SOURCE][0].as_py() or ""),
            source_sha256=meta.get("imulog.calibration_source_sha256", ""),
            method=str(table[cols.METHOD][0].as_py() or SIX_POSITION),
            start_ns=int(start) if start else None,
            notes=json.loads(meta.get("imulog.notes", "[]")),
        )

    # ---- JSON ---------------------------------------------------------------------------------
    def to_json(self) -> str:
        def nums(a: np.ndarray) -> list:
            return [None if not np.isfinite(v) else float(v) for v in np.asarray(a).ravel()]

        doc = {
            "format": JSON_FORMAT,
            "source": self.source,
            "source_sha256": self.source_sha256,
            "method": self.method,
            "start_ns": self.start_ns,
            "gravity": None if not np.isfinite(self.gravity) else self.gravity,
            "axes": list(cols.AXES),
            "bias": nums(self.bias),
            "scale_factor": nums(self.scale_factor),
            "bias_deviation": nums(self.bias_deviation),
            "scale_factor_deviation": nums(self.scale_factor_deviation),
            "repetitions": [int(v) for v in self.repetitions],
            "matrix": [nums(row) for row in self.matrix],
            "matrix_bias": nums(self.matrix_bias),
            "residual": nums(self.residual),
            "notes": self.notes,
            "per_repetition": (
                self.repetition_table.to_pylist() if self.repetition_table is not None else []
            ),
        }
        return json.dumps(doc, indent=2) + "\n"

    @classmethod
    def from_json(cls, text: str, where: str = "calibration JSON") -> Calibration:
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as err:
            raise CalibrationError(where, f"not JSON ({err})") from err
        if not isinstance(doc, dict) or doc.get("format") != JSON_FORMAT:
            raise CalibrationError(where, f"not an imulog calibration (no format {JSON_FORMAT!r})")
        try:
            cal = cls(
                bias=_vec(doc["bias"]),
                scale_factor=_vec(doc["scale_factor"]),
                bias_deviation=_vec(doc.get("bias_deviation")),
                scale_factor_deviation=_vec(doc.get("scale_factor_deviation")),
                repetitions=doc.get("repetitions", [0, 0, 0]),
                matrix=np.array([_vec(r) for r in doc["matrix"]])
                if doc.get("matrix")
                else np.full((3, 3), math.nan),
                matrix_bias=_vec(doc.get("matrix_bias")),
                residual=_vec(doc.get("residual")),
                gravity=math.nan if doc.get("gravity") is None else float(doc["gravity"]),
                source=str(doc.get("source", "")),
                source_sha256=str(doc.get("source_sha256", "")),
                method=str(doc.get("method", SIX_POSITION)),
                start_ns=doc.get("start_ns"),
                notes=list(doc.get("notes", [])),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise CalibrationError(where, f"bad calibration JSON ({err})") from err
        if doc.get("per_repetition"):
            cal.repetition_table = pa.Table.from_pylist(
                doc["per_repetition"], schema=cols.REPETITION_TABLE.schema()
            )
        return cal

    # ---- files --------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write to ``path``: JSON for ``.json``, the calibration table for ``.parquet``
        (atomically)."""
        from imulog.pipeline import parquet_io

        path = Path(path)
        if path.suffix == ".json":
            parquet_io.atomic_write_bytes(path, self.to_json().encode())
        elif path.suffix == ".parquet":
            parquet_io.write_table(path, self.to_table())
        else:
            raise CalibrationError(path, "calibration files end in .json or .parquet")

    def check(self, where: str | Path) -> None:
        """Refuse values no accelerometer calibration has: a bias that is not a finite number
        within +-:data:`MAX_BIAS` m/s^2, a scale factor that is not finite within
        +-:data:`MAX_SCALE_FACTOR` (``a = (a_raw - bias) / (1 + SF)`` needs ``1 + SF`` well away
        from 0), a full matrix that is not finite and well conditioned, a gravity off Earth's.

        Raises:
            CalibrationError: names ``where``, the value and what it must be.
        """
        for name, values, limit, unit in (
            ("bias", self.bias, MAX_BIAS, " m/s^2"),
            ("scale_factor", self.scale_factor, MAX_SCALE_FACTOR, ""),
        ):
            for axis, v in zip(cols.AXES, values.tolist(), strict=True):
                if not (math.isfinite(v) and abs(v) <= limit):
                    raise CalibrationError(
                        where,
                        f"{name} {axis} = {v!r}: must be a finite number within +-{limit:g}{unit}",
                    )
        for name, values in (
            ("bias_deviation", self.bias_deviation),
            ("scale_factor_deviation", self.scale_factor_deviation),
        ):
            if (values < 0).any() or np.isinf(values).any():
                raise CalibrationError(where, f"{name} must be >= 0 and finite (or unknown)")
        known = np.isfinite(self.matrix).any() or np.isfinite(self.matrix_bias).any()
        if known and self.has_matrix:
            cond = float(np.linalg.cond(self.matrix))
            if (
                not (math.isfinite(cond) and cond <= MAX_MATRIX_CONDITION)
                or (np.abs(self.matrix_bias) > MAX_BIAS).any()
            ):
                raise CalibrationError(
                    where,
                    f"matrix is not a usable calibration matrix "
                    f"(condition number {cond:.3g}, bias "
                    f"{self.matrix_bias.tolist()})",
                )
        if (
            not math.isnan(self.gravity)
            and not GRAVITY_RANGE[0] <= self.gravity <= GRAVITY_RANGE[1]
        ):
            raise CalibrationError(
                where,
                f"gravity {self.gravity!r} m/s^2 is not Earth's "
                f"({GRAVITY_RANGE[0]} .. {GRAVITY_RANGE[1]})",
            )

    @classmethod
    def load_file(cls, path: str | Path) -> Calibration:
        """Read a calibration file written by :meth:`save` (or a drive's ``calibration.parquet``)
        and :meth:`check` it.

        Raises:
            CalibrationError: the file cannot be read, is not a calibration, or holds values no
                calibration has (one line naming the file and the value).
        """
        path = Path(path)
        cal = cls._read_file(path)
        cal.check(path)
        return cal

    @classmethod
    def _read_file(cls, path: Path) -> Calibration:
        try:
            if path.suffix == ".json":
                return cls.from_json(path.read_text(), str(path))
            if path.suffix == ".parquet":
                return cls.from_table(pq.read_table(path), str(path))
        except UnicodeDecodeError as err:
            raise CalibrationError(path, "not a calibration JSON (not UTF-8 text)") from err
        except OSError as err:
            raise CalibrationError(path, f"cannot read ({err.strerror or err})") from err
        except pa.ArrowInvalid as err:
            raise CalibrationError(path, f"not a readable Parquet file ({err})") from err
        raise CalibrationError(
            path, "calibration files end in .json or .parquet (or give an MCAP calibration session)"
        )


def load_calibration(path: str | Path, params: Params = Params()) -> Calibration:  # noqa: B008
    """A calibration given by the user: an MCAP calibration session (estimated now), or a file
    written by ``imulog calibrate`` (JSON or Parquet) or a drive's ``calibration.parquet``.

    Raises:
        CalibrationError, SessionFileError: the file gives no calibration.
    """
    path = Path(path)
    if path.is_dir():
        raise CalibrationError(
            path,
            "is a folder, not a calibration file (give a calibration "
            "session .mcap, or the .json or .parquet that `imulog calibrate "
            "-o` wrote)",
        )
    if not path.is_file():
        raise CalibrationError(path, "no such calibration file")
    if path.suffix == ".mcap":
        # the estimators import this module: theirs is imported when a session is given
        from imulog.pipeline.multiposition import calibrate_session_any

        cal = calibrate_session_any(read_session(path), params.static, source=str(path))
        cal.source_sha256 = files.sha256(path)
        return cal
    cal = Calibration.load_file(path)
    cal.source = cal.source or str(path)
    cal.source_sha256 = files.sha256(path)
    return cal
