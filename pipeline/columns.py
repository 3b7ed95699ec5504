"""Every column the pipeline writes: name, Arrow type, unit and meaning, defined once.

The same definitions give the Parquet schemas (each field carries ``unit`` and ``description`` in
its field metadata) and the tables of ``docs/outputs.md`` (:func:`markdown`). The names
themselves are in :mod:`imulog.pipeline.names` and re-exported here: stages refer to columns as
``cols.NAME``, never through string literals.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from imulog.pipeline.names import *  # noqa: F403 - every name, re-exported as cols.NAME


@dataclass(frozen=True)
class Column:
    """One column: ``name``, Arrow ``type``, ``unit`` ("" when dimensionless or not a number) and
    what it means for a user."""

    name: str
    type: pa.DataType
    unit: str
    description: str

    def field(self) -> pa.Field:
        meta = {"unit": self.unit, "description": self.description}
        return pa.field(self.name, self.type, nullable=True, metadata=meta)


@dataclass(frozen=True)
class TableSpec:
    """One output table: its ``name`` (``<name>.parquet``), what one row is, and its columns."""

    name: str
    row: str
    description: str
    columns: tuple[Column, ...]

    @property
    def file_name(self) -> str:
        return f"{self.name}.parquet"

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.columns]

    def schema(self, metadata: Mapping[str, str] | None = None) -> pa.Schema:
        meta = {"imulog.table": self.name, **(metadata or {})}
        return pa.schema([c.field() for c in self.columns], metadata=meta)

    def table(
        self, data: Mapping[str, object], metadata: Mapping[str, str] | None = None
    ) -> pa.Table:
        """Build the table from ``data`` (column name -> array-like). Every column must be given;
        NaN in a float column and ``None`` anywhere become null."""
        missing = [n for n in self.names if n not in data]
        extra = [n for n in data if n not in self.names]
        if missing or extra:
            raise ValueError(
                f"table {self.name}: missing columns {missing}, unknown columns {extra}"
            )
        arrays = [_array(data[c.name], c.type) for c in self.columns]
        return pa.Table.from_arrays(arrays, schema=self.schema(metadata))


def _array(values: object, typ: pa.DataType) -> pa.Array:
    if isinstance(values, pa.Array | pa.ChunkedArray):
        return values.cast(typ) if values.type != typ else values
    if pa.types.is_floating(typ):
        arr = np.asarray(
            [np.nan if v is None else v for v in values] if isinstance(values, list) else values,
            dtype=np.float64,
        ).reshape(-1)
        return pa.array(arr, type=typ, mask=np.isnan(arr))
    if isinstance(values, np.ndarray) and values.dtype != object:
        return pa.array(values, type=typ)
    return pa.array(list(values), type=typ)  # type: ignore[call-overload]


def _c(name: str, typ: pa.DataType, unit: str, description: str) -> Column:
    return Column(name, typ, unit, description)


F64, I64, STR, BOOL = pa.float64(), pa.int64(), pa.string(), pa.bool_()
TS = pa.timestamp("ns", tz="UTC")

_STAMP = _c(STAMP_NS, I64, "ns", "Sample time, nanoseconds since the Unix epoch (UTC).")
_TIME = _c(TIME_S, F64, "s", "Seconds since the first IMU sample of the session.")

STATIC_INTERVALS = TableSpec(
    name="static_intervals",
    row="one interval in which the sensor was at rest",
    description="What the static-interval detector found. For a drive (`OUT/<drive_id>/`): the "
    "intervals it was taken to be at rest, where the zero-velocity update anchors and the first "
    "of which gives the levelling and the in-run bias (the `static` column of `corrected` marks "
    "the same samples). For a calibration session (`OUT/<calibration_id>/`): the holds the "
    "estimate used, each with its position and repetition.",
    columns=(
        _c(START_INDEX, I64, "", "Index of the first IMU sample of the interval."),
        _c(END_INDEX, I64, "", "Index one past the last IMU sample of the interval."),
        _c(START_NS, I64, "ns", "Time of the first sample (ns since the Unix epoch, UTC)."),
        _c(END_NS, I64, "ns", "Time of the last sample (ns since the Unix epoch, UTC)."),
        _c(DURATION_S, F64, "s", "Duration, last minus first sample time."),
        _c(SAMPLES, I64, "", "Number of IMU samples in the interval."),
        _c(
            POSITION,
            STR,
            "",
            "Calibration position (`x_up` ... `z_down`), from `/events` or from "
            "the gravity direction; null for drives.",
        ),
        _c(REPETITION, I64, "", "Repetition number of this position (1, 2, ...); null for drives."),
        *(
            _c(MEAN[i], F64, "m/s^2", f"Mean raw specific force on the sensor's {a} axis.")
            for i, a in enumerate(AXES)
        ),
        *(
            _c(
                STD[i],
                F64,
                "m/s^2",
                f"Standard deviation of the raw specific force on the {a} axis.",
            )
            for i, a in enumerate(AXES)
        ),
    ),
)

CALIBRATION = TableSpec(
    name="calibration",
    row="one accelerometer axis (x, y, z)",
    description="The accelerometer calibration used for a drive (or written by `imulog calibrate "
    "-o cal.parquet`). Model per axis: `out = (1 + scale_factor) a + bias`; full model: "
    "`out = M a + matrix_bias` with `M` the rows `matrix_x/y/z`.",
    columns=(
        _c(AXIS, STR, "", "Sensor axis: `x`, `y` or `z`."),
        _c(
            BIAS,
            F64,
            "m/s^2",
            "Bias, the mean over repetitions of `(E_up + E_down) / 2` (0 when no "
            "calibration was available).",
        ),
        _c(
            SCALE_FACTOR,
            F64,
            "",
            "Scale factor, the mean over repetitions of "
            "`(E_up - E_down) / (2 g) - 1` (0 when no calibration was available).",
        ),
        _c(
            BIAS_DEVIATION,
            F64,
            "m/s^2",
            "Sample standard deviation of the bias over the "
            "repetitions (the paper's Table 1 'deviation'); null with fewer than two.",
        ),
        _c(
            SCALE_FACTOR_DEVIATION,
            F64,
            "",
            "Sample standard deviation of the scale factor over "
            "the repetitions; null with fewer than two.",
        ),
        _c(REPETITIONS, I64, "", "Number of complete up/down repetitions of this axis."),
        *(
            _c(
                MATRIX[j],
                F64,
                "",
                f"Column {a} of this axis's row of the 3x3 scale/misalignment "
                f"matrix M (least squares over all holds): the response of this axis to specific "
                f"force along true {a}.",
            )
            for j, a in enumerate(AXES)
        ),
        _c(MATRIX_BIAS, F64, "m/s^2", "Bias of this axis in the full-matrix model."),
        _c(
            RESIDUAL,
            F64,
            "m/s^2",
            "RMS over the holds of the full-matrix model's residual on "
            "this axis (hold mean minus `M g_true + matrix_bias`).",
        ),
        _c(
            GRAVITY,
            F64,
            "m/s^2",
            "g used: International Gravity Formula (GRS80) at the "
            "calibration session's latitude and height, or the default site when it does not say.",
        ),
        _c(
            IN_RUN_BIAS,
            F64,
            "m/s^2",
            "For a drive: the residual bias found in its first static "
            "interval after calibration and alignment, in the vehicle frame, and removed. On x and "
            "y it cannot be told from a tilt of the sensor; with alignment it is 0 there.",
        ),
        _c(
            SOURCE,
            STR,
            "",
            "Where the calibration came from: the calibration session or file, or "
            "`in-run` when the drive's own static periods were all there was.",
        ),
        _c(METHOD, STR, "", "`six-position` (up/down holds) or `in-run`."),
    ),
)

REPETITION_TABLE = TableSpec(
    name="calibration_repetitions",
    row="one repetition of the up/down pair of one axis",
    description="The per-repetition estimates behind `calibration` (the paper's Table 1 is their "
    "mean and deviation), written for each calibration session as "
    "`OUT/<calibration_id>/calibration_repetitions.parquet`; also printed by `imulog calibrate "
    "-v` and stored in its JSON output.",
    columns=(
        _c(AXIS, STR, "", "Sensor axis: `x`, `y` or `z`."),
        _c(REPETITION, I64, "", "Repetition number (1, 2, ...)."),
        _c(UP_MEAN, F64, "m/s^2", "E_up: mean specific force on the axis while it pointed up."),
        _c(
            DOWN_MEAN,
            F64,
            "m/s^2",
            "E_down: mean specific force on the axis while it pointed down.",
        ),
        _c(UP_SAMPLES, I64, "", "Samples averaged for E_up."),
        _c(DOWN_SAMPLES, I64, "", "Samples averaged for E_down."),
        _c(BIAS, F64, "m/s^2", "`(E_up + E_down) / 2` (the paper's eq. 3, corrected)."),
        _c(SCALE_FACTOR, F64, "", "`(E_up - E_down) / (2 g) - 1` (the paper's eq. 4, corrected)."),
    ),
)

CORRECTED = TableSpec(
    name="corrected",
    row="one IMU sample",
    description="Calibrated (and, unless `--align none`, aligned) IMU samples in the vehicle frame "
    "(x forward, y left, z up).",
    columns=(
        _STAMP,
        _TIME,
        *(
            _c(
                ACC[i],
                F64,
                "m/s^2",
                f"Corrected specific force along vehicle {a}: calibration "
                f"applied, rotated by the mounting alignment, in-run residual bias removed.",
            )
            for i, a in enumerate(AXES)
        ),
        *(
            _c(
                RATE[i],
                F64,
                "rad/s",
                f"Angular rate about vehicle {a}, gyro bias from the first "
                f"static interval removed.",
            )
            for i, a in enumerate(AXES)
        ),
        _c(STATIC, BOOL, "", "True where the static-interval detector found the sensor at rest."),
    ),
)

INTEGRATED = TableSpec(
    name="integrated",
    row="one IMU sample",
    description="Forward acceleration integrated to velocity and distance (`paper`: the paper's "
    "eq. 6; `zupt`: with zero-velocity updates; `ins`: the strapdown smoother).",
    columns=(
        _STAMP,
        _TIME,
        _c(
            ACCELERATION,
            F64,
            "m/s^2",
            "Forward acceleration that was integrated: `acc_x` for "
            "`paper` and `zupt`; for `ins` the forward specific force less the estimated "
            "accelerometer bias and the gravity along the car's pitched forward axis.",
        ),
        _c(
            VELOCITY,
            F64,
            "m/s",
            "Estimated forward velocity. `paper`: cumulative trapezoid from "
            "v = `initial_speed` (summary) at the first sample. `zupt`: zero in static intervals, "
            "with the drift between two of them (or between a known initial speed and the first "
            "of them) removed, linear in time. `ins`: the smoothed forward speed of the "
            "strapdown filter (zero in the stops it accepted).",
        ),
        _c(
            DISTANCE,
            F64,
            "m",
            "Estimated distance travelled, cumulative trapezoid of `velocity` "
            "from 0 at the first sample.",
        ),
        _c(
            ZERO_VELOCITY,
            BOOL,
            "",
            "True where the velocity was taken as zero (the stops of "
            "`zupt`, the accepted stops of `ins`).",
        ),
        _c(
            VELOCITY_UNCORRECTED,
            F64,
            "m/s",
            "The plain cumulative trapezoid of `acceleration` "
            "from `initial_speed`, before any drift removal (equals `velocity` with `paper`).",
        ),
        _c(
            VELOCITY_STD,
            F64,
            "m/s",
            "Standard deviation of `velocity` (`ins`: from the "
            "smoothed covariance; null for `paper` and `zupt`).",
        ),
        _c(
            DISTANCE_STD,
            F64,
            "m",
            "Standard deviation of `distance` since the first sample "
            "(`ins`: the along-track distance is in the filter's state, this is its smoothed "
            "standard deviation; null for `paper` and `zupt`).",
        ),
        _c(ROAD_PITCH, F64, "deg", "Estimated road pitch, nose up positive (`ins` only)."),
    ),
)

SEGMENTS = TableSpec(
    name="segments",
    row="drive between two stops (and the part before the first and after the last stop)",
    description="Each drive between two stops against every reference over the same span: "
    "from the last sample of one stop to the first of the next. Reference distances are the "
    "trapezoid of the reference's speed readings over the span; their standard deviation is "
    "`duration * resolution / sqrt(12)` (rounding errors that do not average out while the speed "
    "holds: a bound). Null where the reference has no reading within 3 s of either end.",
    columns=(
        _c(SEGMENT, I64, "", "Segment number, 0 first."),
        _c(START_NS, I64, "ns", "Time of the first sample (ns since the Unix epoch, UTC)."),
        _c(END_NS, I64, "ns", "Time of the last sample (ns since the Unix epoch, UTC)."),
        _c(START_S, F64, "s", "Start, seconds since the first IMU sample."),
        _c(DURATION_S, F64, "s", "Duration."),
        _c(DISTANCE, F64, "m", "Estimated distance over the segment."),
        _c(
            DISTANCE_STD,
            F64,
            "m",
            "Its standard deviation (`ins`: from the smoothed covariance "
            "of the distance at both ends and between them; null for `paper` and `zupt`).",
        ),
        *(
            col
            for _, prefix in SEGMENT_REFERENCES
            for col in (
                _c(f"{prefix}_distance", F64, "m", f"Distance from the {prefix} speed readings."),
                _c(
                    f"{prefix}_distance_std",
                    F64,
                    "m",
                    f"Its uncertainty from the {prefix} readings' resolution.",
                ),
                _c(f"{prefix}_error", F64, "m", f"`distance - {prefix}_distance`."),
                _c(
                    f"{prefix}_error_percent",
                    F64,
                    "%",
                    f"`100 * {prefix}_error / {prefix}_distance`.",
                ),
            )
        ),
        _c(
            ODOMETER_DELTA,
            F64,
            "m",
            "Odometer delta between the readings at both ends (null "
            "unless a reading lies within 3 s of each end).",
        ),
        _c(ODOMETER_RESOLUTION, F64, "m", "Resolution of those odometer readings."),
        _c(ODOMETER_ERROR, F64, "m", "`distance - odometer_delta`."),
    ),
)

COMPARISON = TableSpec(
    name="comparison",
    row="one reading of one reference topic",
    description="Every reference reading next to the estimate at its time.",
    columns=(
        _c(
            TOPIC,
            STR,
            "",
            "Reference topic (`/vehicle/speedometer`, `/vehicle/obd_speed`, "
            "`/gps/speed`, `/vehicle/odometer`).",
        ),
        _c(QUANTITY, STR, "", "`speed` or `distance`."),
        _c(SOURCE, STR, "", "The reading's source field (e.g. `keyboard`, `obd`, `simulated`)."),
        _STAMP,
        _TIME,
        _c(
            REFERENCE,
            F64,
            "m/s or m",
            "The reference: a speed (m/s), or for the odometer the "
            "reading minus the first odometer reading (m).",
        ),
        _c(
            RESOLUTION,
            F64,
            "m/s or m",
            "The reading's resolution (what the reference itself can tell).",
        ),
        _c(
            ESTIMATE,
            F64,
            "m/s or m",
            "The estimate at the reading's time (linear interpolation): "
            "velocity, or distance since the first odometer reading. Null outside the IMU span.",
        ),
        _c(ERROR, F64, "m/s or m", "`estimate - reference`."),
    ),
)


SUMMARY = TableSpec(
    name="summary",
    row="one drive",
    description="`OUT/summary.parquet`: one row per drive processed (or up to date) in the run.",
    columns=(
        _c(
            DRIVE_ID,
            STR,
            "",
            "The drive's path below the input folder, without `.mcap`; its "
            "outputs are in `OUT/<drive_id>/`.",
        ),
        _c(SOURCE_FILE, STR, "", "The session file."),
        _c(SOURCE_SHA256, STR, "", "SHA-256 of the session file."),
        _c(STARTED_AT, TS, "", "Time of the first IMU sample (UTC)."),
        _c(DURATION_S, F64, "s", "Last minus first IMU sample time."),
        _c(SAMPLES, I64, "", "Number of IMU samples."),
        _c(RATE_HZ, F64, "Hz", "Mean IMU sample rate, `(samples - 1) / duration_s`."),
        _c(
            CALIBRATION_SOURCE,
            STR,
            "",
            "Calibration used: the calibration session paired, or "
            "the file given with `--calibration` (as given; `notes` names the session a "
            "calibration file was estimated from), `in-run` (no calibration: the drive's own "
            "static periods only; with `ins`, its filter's bias estimates), or `none` (no "
            "calibration and no static period: nothing was removed).",
        ),
        _c(
            CORRECTION,
            STR,
            "",
            "`per-axis` (`(a_raw - bias) / (1 + SF)`), `matrix` (inverse "
            "of the full 3x3 model) or `none`.",
        ),
        _c(
            ALIGNED,
            BOOL,
            "",
            "Whether a mounting alignment was applied (`align_method` says which).",
        ),
        _c(
            ALIGN_METHOD,
            STR,
            "",
            "`none` (not aligned: `--align none`, or no static interval); "
            "`level` (levelled with the gravity seen in the first static interval, heading left "
            "alone); `speed-reference` or `principal-direction` (`--align mount`: the full "
            "sensor-to-vehicle rotation, up from the gravity over all static intervals, forward "
            "from the accelerations that best match a speed reference's change of speed, or from "
            "the principal direction of horizontal acceleration when there is no usable "
            "reference); `ins` (the `ins` method's own estimate of the mounting from the IMU "
            "alone, smoothed over the drive).",
        ),
        _c(
            ALIGN_ROLL,
            F64,
            "deg",
            "Roll of the sensor found by the alignment (rotation about x, "
            "right-handed: positive left side up, where y reads +g sin(roll)).",
        ),
        _c(
            ALIGN_PITCH,
            F64,
            "deg",
            "Pitch of the sensor found by the alignment (rotation about "
            "y, right-handed: positive nose down, where x reads -g sin(pitch)).",
        ),
        _c(
            ALIGN_YAW,
            F64,
            "deg",
            "Yaw of the sensor in the car found by `--align mount` (ZYX "
            "Euler angle about the vehicle's z, with roll and pitch above: rotation = Rz(yaw) "
            "Ry(pitch) Rx(roll), vehicle from sensor); null unless `align_method` is "
            "`speed-reference`, `principal-direction` or `ins`.",
        ),
        _c(
            ALIGN_TILT,
            F64,
            "deg",
            "Angle of the sensor's z axis from the vertical (0: flat, "
            "180: upside down); null without alignment.",
        ),
        *(
            _c(BIAS_XYZ[i], F64, "m/s^2", f"Calibration bias applied on the sensor's {a} axis.")
            for i, a in enumerate(AXES)
        ),
        *(
            _c(SF_XYZ[i], F64, "", f"Calibration scale factor applied on the sensor's {a} axis.")
            for i, a in enumerate(AXES)
        ),
        *(
            _c(IN_RUN_XYZ[i], F64, "m/s^2", f"In-run residual bias removed along vehicle {a}.")
            for i, a in enumerate(AXES)
        ),
        _c(METHOD, STR, "", "Integration method: `paper`, `zupt` or `ins`."),
        _c(
            INITIAL_SPEED,
            F64,
            "m/s",
            "Velocity the integration starts from at the first "
            "sample: 0 when the drive starts at rest or nothing is known, else the speed reference "
            "there (see `initial_speed_source`).",
        ),
        _c(
            INITIAL_SPEED_SOURCE,
            STR,
            "",
            "Where `initial_speed` came from: `rest` (the drive "
            "starts in a static interval), a speed topic (e.g. `/vehicle/obd_speed`: the drive "
            "starts on the move and that reference gave its speed at the first sample), or "
            "`assumed` (starts on the move, no reference there: 0 assumed).",
        ),
        _c(STATIC_COUNT, I64, "", "Number of static intervals found."),
        _c(STATIC_S, F64, "s", "Total time in static intervals."),
        _c(DISTANCE, F64, "m", "Estimated distance at the end of the drive."),
        _c(DISTANCE_STD, F64, "m", "Its standard deviation (`ins`; null otherwise)."),
        _c(
            ODOMETER_DELTA,
            F64,
            "m",
            "Last minus first odometer reading; null without two odometer readings.",
        ),
        _c(
            ODOMETER_RESOLUTION,
            F64,
            "m",
            "Resolution of the odometer readings: the delta is uncertain by about this much.",
        ),
        _c(
            DISTANCE_OVER_ODOMETER,
            F64,
            "m",
            "Estimated distance between the times of the first and the last odometer reading.",
        ),
        _c(DISTANCE_ERROR, F64, "m", "`distance_over_odometer - odometer_delta`."),
        _c(DISTANCE_ERROR_PERCENT, F64, "%", "`100 * distance_error / odometer_delta`."),
        *(
            _c(
                name,
                F64,
                "m/s",
                f"RMS of `estimate - reference` over the `{topic}` readings; null "
                f"without readings.",
            )
            for topic, name in RMSE_COLUMNS
        ),
        _c(MAX_SPEED, F64, "m/s", "Maximum estimated velocity."),
        *(
            _c(
                INS_ACC_BIAS_XYZ[i],
                F64,
                "m/s^2",
                f"`ins`: accelerometer bias estimated on the "
                f"sensor's {a} axis (after any calibration; mean over the drive).",
            )
            for i, a in enumerate(AXES)
        ),
        *(
            _c(
                INS_GYRO_BIAS_XYZ[i],
                F64,
                "rad/s",
                f"`ins`: gyro bias estimated on the sensor's {a} axis (mean over the drive).",
            )
            for i, a in enumerate(AXES)
        ),
        _c(
            NOISE_MODEL,
            STR,
            "",
            "`ins`: where its accelerometer and gyro noise levels came "
            "from (the noise model of a calibration session or file, or the drive itself).",
        ),
        _c(
            REFUSED_STOPS,
            I64,
            "",
            "`ins`: stops the detector found that the filter refused (the IMU was moving there).",
        ),
        _c(SEGMENT_COUNT, I64, "", "Rows of the drive's `segments` table."),
        _c(
            QUALITY,
            STR,
            "",
            "How far the estimate can be trusted: `ok`, `doubtful` or `unusable` "
            '(docs/outputs.md, "Quality").',
        ),
        _c(QUALITY_REASON, STR, "", "Why, worst first, separated by `; ` (empty when `ok`)."),
        _c(
            NOTES,
            STR,
            "",
            "What the user should know about this drive (fallbacks, defaults "
            "used), separated by `; `.",
        ),
        _c(VERSION, STR, "", "imulog version that produced the outputs."),
    ),
)

#: The four tables of a processed drive that the viewers read.
DRIVE_TABLES = (CALIBRATION, CORRECTED, INTEGRATED, COMPARISON)
#: Every table written per drive, in the order they are written (``comparison`` last: its
#: presence with matching provenance means the drive is complete).
DRIVE_OUTPUTS = (CALIBRATION, STATIC_INTERVALS, CORRECTED, INTEGRATED, SEGMENTS, COMPARISON)
#: Every table written per calibration session (``calibration`` last, as above).
CALIBRATION_OUTPUTS: tuple[TableSpec, ...] = (REPETITION_TABLE, STATIC_INTERVALS, CALIBRATION)
#: Every table documented in ``docs/outputs.md``.
ALL_TABLES: tuple[TableSpec, ...] = (
    SUMMARY,
    CALIBRATION,
    CORRECTED,
    INTEGRATED,
    SEGMENTS,
    COMPARISON,
    REPETITION_TABLE,
    STATIC_INTERVALS,
)


def markdown(spec: TableSpec) -> str:
    """The documentation table of one output, as in ``docs/outputs.md``."""
    lines = [
        f"### `{spec.file_name}`",
        "",
        f"{spec.description} One row per {spec.row}.",
        "",
        "| column | type | unit | meaning |",
        "|---|---|---|---|",
    ]
    for c in spec.columns:
        unit = c.unit.replace("|", "\\|") if c.unit else "-"
        lines.append(f"| `{c.name}` | {c.type} | {unit} | {c.description} |")
    return "\n".join(lines) + "\n"


# ---- the Allan deviation (imulog.pipeline.noise) ---------------------------------------------------
ALLAN = TableSpec(
    name="allan",
    row="one averaging time of one sensor axis",
    description="The overlapping Allan deviation of each raw accelerometer and gyro axis, at "
    "octave-spaced averaging times, with its confidence interval: for each calibration session "
    "(`OUT/<calibration_id>/`, over its static holds, pooled) and from `imulog noise` "
    "(`OUT/<session>/`, over the static record it names). The key-value metadata "
    "`imulog.noise` holds the fitted noise terms and the noise model, the JSON also written "
    "beside it as `noise.json` ([noise.md](noise.md)).",
    columns=(
        _c(TAU, F64, "s", "Averaging time tau = m / rate, m = 1, 2, 4, ..."),
        _c(
            AXIS,
            STR,
            "",
            "`acc_x`, `acc_y`, `acc_z` (raw specific force) or `gyro_x`, "
            "`gyro_y`, `gyro_z` (raw angular rate), sensor axes.",
        ),
        _c(UNIT, STR, "", "Unit of `sigma`, `sigma_lo` and `sigma_hi`: `m/s^2` or `rad/s`."),
        _c(
            SIGMA,
            F64,
            "m/s^2 or rad/s",
            "Overlapping Allan deviation at `tau` "
            "(allantools.oadev; several records pooled by their terms).",
        ),
        _c(
            SIGMA_LO,
            F64,
            "m/s^2 or rad/s",
            "Lower end of the confidence interval (chi-square "
            "with `edf` degrees of freedom; the level is in the metadata, 95 % by default).",
        ),
        _c(SIGMA_HI, F64, "m/s^2 or rad/s", "Upper end of the confidence interval."),
        _c(
            TERMS,
            I64,
            "",
            "Number of second differences averaged (N + 1 - 2m per record of N "
            "samples, summed over the records).",
        ),
        _c(EDF, F64, "", "Equivalent degrees of freedom (Greenhall & Riley 2004)."),
        _c(
            NOISE_ALPHA,
            I64,
            "",
            "Power-law noise type used for the EDF: exponent of the rate "
            "PSD, 0 white, -1 flicker, -2 random walk (+1, +2: phase noise).",
        ),
    ),
)
#: A calibration session's outputs gain its Allan deviation (written before ``calibration``,
#: which stays last), and the documented tables gain it too.
CALIBRATION_OUTPUTS = (REPETITION_TABLE, STATIC_INTERVALS, ALLAN, CALIBRATION)
ALL_TABLES = (*ALL_TABLES, ALLAN)
