"""One drive through every stage, in memory: static intervals, correction, integration and
comparison (:func:`process_drive`, as named steps), its summary row (:func:`summary_row`), and the
summary table of many drives. No I/O: the batch runner (:mod:`imulog.pipeline.runner`) reads the
sessions, adds the provenance and writes the tables."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa

from imulog.pipeline import columns as cols
from imulog.pipeline.alignment import estimate_alignment, euler_zyx_deg
from imulog.pipeline.calibration import Calibration
from imulog.pipeline.compare import Figures, compare, figures
from imulog.pipeline.correct import NONE, Correction, apply_calibration, correct
from imulog.pipeline.errors import PipelineError
from imulog.pipeline.estimate import site_gravity
from imulog.pipeline.ins import InsResult, run_ins
from imulog.pipeline.integrate import cumulative, integrate
from imulog.pipeline.multiposition import MULTI_POSITION
from imulog.pipeline.noise_model import NoiseModel
from imulog.pipeline.params import (
    ALIGN_LEVEL,
    ALIGN_MOUNT,
    ALIGN_NONE,
    INS,
    PAPER,
    ZUPT,
    Params,
)
from imulog.pipeline.quality import Quality, drive_quality
from imulog.pipeline.segments import segment_spans, segments_table
from imulog.pipeline.static import (
    interval_mask,
    intervals_from_mask,
    long_runs,
    phase_mask,
    reference_rest_mask,
    reference_speed_at,
    runs_mask,
    sample_rate,
    static_mask,
)
from imulog.schemas import topics
from imulog.schemas.session import Session
from imulog.schemas.units import mps_to_kmh

#: With ``align="level"``, a note suggests ``mount`` when the sensor looks turned by more (deg).
MOUNT_HINT_YAW_DEG = 5.0
#: ``ins``: the starting speed from a reference is known to its resolution, and no better than
#: this (m/s; the reading's latency).
INITIAL_SPEED_SIGMA_MIN = 0.3
#: ``align_method`` of the ``ins`` method (it estimates the mounting itself).
INS_ALIGNMENT = "ins"
#: Key of a method's step summary: the stops its zero-velocity update used (not a column).
STOPS_USED = "stops_used"


# ---- one drive, in memory ------------------------------------------------------------------------
@dataclass
class DriveOutputs:
    """The tables of one drive (``cols.DRIVE_OUTPUTS``), its summary row (column -> value: what
    was measured, :func:`summary_row`) and notes."""

    tables: dict[str, pa.Table]
    summary: dict[str, Any]
    notes: list[str]


def reference_interval(static_intervals: pa.Table, n: int) -> np.ndarray:
    """Bool (n,): the first static interval (the static initialisation), or nothing."""
    mask = np.zeros(n, dtype=bool)
    if static_intervals.num_rows:
        mask[
            static_intervals[cols.START_INDEX][0].as_py() : static_intervals[cols.END_INDEX][
                0
            ].as_py()
        ] = True
    return mask


def speed_reference(session: Session) -> str | None:
    """The speed topic to trust for rest, start speed and forward direction: the first of
    :data:`~imulog.schemas.topics.SPEED_PREFERENCE` with readings; ``None`` without any."""
    return topics.preferred_speed_topic(session.speed_topics())


def _span(stamp_ns: np.ndarray, mask: np.ndarray, start_ns: int) -> str:
    """The runs of ``mask`` as ``a-b s`` (since ``start_ns``), at most three of them."""
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    parts = [
        f"{(stamp_ns[a] - start_ns) / 1e9:.1f}-{(stamp_ns[b - 1] - start_ns) / 1e9:.1f} s"
        for a, b in zip(edges[0::2], edges[1::2], strict=True)
    ]
    return ", ".join(parts[:3]) + (f" and {len(parts) - 3} more" if len(parts) > 3 else "")


def process_drive(
    session: Session,
    calibration: Calibration | None,
    params: Params = Params(),  # noqa: B008
    drive_id: str = "",
    notes: list[str] | None = None,
    noise: NoiseModel | None = None,
) -> DriveOutputs:
    """Every stage for one drive, as named steps: its rest (:func:`find_rest`), where its bias
    comes from (:func:`bias_source`), its start speed (:func:`start_speed`), the calibration model
    (:func:`full_model`), the correction and integration of its method (:func:`integrate_drive`),
    the comparison with its references (:func:`compare_drive`), its segments
    (:func:`drive_segments`) and its quality (:func:`quality_of`); then its summary row
    (:func:`summary_row`).

    ``calibration`` ``None`` means none is available: the in-run bias of the drive's first static
    interval is all that is removed (and a note says so). ``drive_id`` names the drive in errors.
    ``notes``: what the caller knows about the drive (e.g. why no calibration was paired), put
    first among the drive's notes. ``noise``: the sensor's noise model (from its calibration
    session or a file) for the ``ins`` method; ``None``: ``ins`` measures it from the drive
    itself. The summary row holds what was measured; the runner adds what it was made from
    (:func:`imulog.pipeline.runner.with_provenance`).

    Raises:
        PipelineError: the session has too few IMU samples.
    """
    n = len(session.imu)
    if n < 2:
        raise PipelineError(drive_id or str(session.path or "drive"), f"only {n} IMU sample(s)")
    loss = [session.loss.describe()] if session.loss is not None else []
    g, gravity_notes = site_gravity(session.metadata.latitude_deg, session.metadata.height_m)
    rest = find_rest(session, params)
    bias = bias_source(session, calibration, rest, params)
    start = start_speed(session, rest, params)
    use_matrix, model_notes = full_model(bias.calibration, params)
    step = integrate_drive(session, bias.calibration, use_matrix, rest, start, g, params, noise)
    comparison = compare_drive(session, step)
    segments = drive_segments(session, step, rest, params)
    quality = quality_of(session, params, bias, rest, step, comparison.figures)
    notes = [
        *(notes or []),
        *loss,
        *gravity_notes,
        *rest.notes,
        *bias.notes,
        *start.notes,
        *model_notes,
        *step.notes,
        *comparison.notes,
    ]
    tables = {
        cols.CALIBRATION.name: bias.calibration.to_table(step.correction.in_run_bias),
        cols.STATIC_INTERVALS.name: rest.intervals,
        cols.CORRECTED.name: step.correction.table,
        cols.INTEGRATED.name: step.integrated,
        cols.SEGMENTS.name: segments,
        cols.COMPARISON.name: comparison.table,
    }
    row = summary_row(
        session,
        params,
        rest=rest,
        bias=bias,
        start=start,
        step=step,
        fig=comparison.figures,
        segment_count=segments.num_rows,
        quality=quality,
        notes=notes,
    )
    return DriveOutputs(tables, row, notes)


# ---- the steps -----------------------------------------------------------------------------------
@dataclass
class Rest:
    """Where a drive is at rest (:func:`find_rest`): the ``static_intervals`` table, bool (n,)
    masks of the samples in them (``static``) and in the first one (``reference``: the static
    initialisation), whether the drive starts at rest, the speed topic trusted for rest, start
    speed and forward direction (:func:`speed_reference`; ``None`` without readings), and notes."""

    intervals: pa.Table
    static: np.ndarray
    reference: np.ndarray
    starts_at_rest: bool
    speed_topic: str | None
    notes: list[str]


def find_rest(session: Session, params: Params) -> Rest:
    """The static intervals of a drive: the detector's, restricted to the ``static`` phases when
    the session marks phases, and to where the speed reference does not say the car moves (with a
    note when that rules out a would-be stop). The drive starts at rest when its first static
    interval begins within one detector window of its first sample."""
    imu = session.imu
    n = len(imu)
    allowed = phase_mask(imu.stamp_ns, session.events) if params.use_events else None
    rest = static_mask(
        imu.specific_force, imu.angular_rate, sample_rate(imu.stamp_ns), params.static, allowed
    )
    topic = speed_reference(session)
    ref = session.speed[topic] if topic else None
    if ref is not None:
        moving_ok = reference_rest_mask(
            imu.stamp_ns, ref.stamp_ns, ref.speed, ref.resolution, params.static
        )
        unvetoed = long_runs(imu.stamp_ns, rest, params.static.min_duration_s)
        rest = rest & moving_ok
    intervals = intervals_from_mask(imu.stamp_ns, imu.specific_force, rest, params.static)
    static = interval_mask(n, intervals)
    notes = []
    if ref is not None:
        ruled_out = runs_mask(n, *unvetoed) & ~static
        # a note for a would-be stop, not for the few samples a reading trims off a stop's edge
        if ruled_out.sum() >= params.static.min_duration_s * sample_rate(imu.stamp_ns):
            notes.append(
                f"{topic} reads above {params.static.max_rest_speed:g} m/s where the "
                f"IMU looked static ({_span(imu.stamp_ns, ruled_out, session.start_ns)})"
                f": not taken as rest"
            )
    first_rest_ns = intervals[cols.START_NS][0].as_py() if intervals.num_rows else None
    starts_at_rest = first_rest_ns is not None and (
        first_rest_ns - int(imu.stamp_ns[0]) <= params.static.window_s * 1e9
    )
    return Rest(intervals, static, reference_interval(intervals, n), starts_at_rest, topic, notes)


@dataclass
class Bias:
    """Where a drive's bias comes from (:func:`bias_source`): the ``calibration`` applied
    (``Calibration.none()`` without one: the in-run bias only), whether one was given
    (``calibrated``), whether nothing at all is removed (no calibration and, for ``paper`` and
    ``zupt``, no static interval), and notes."""

    calibration: Calibration
    calibrated: bool
    nothing_removed: bool
    notes: list[str]


def bias_source(
    session: Session, calibration: Calibration | None, rest: Rest, params: Params
) -> Bias:
    """What removes the drive's bias: ``calibration``, and the in-run bias of its first static
    interval (``paper``, ``zupt``) or its filter's estimate (``ins``); notes when there is no
    calibration, no static interval, or none at the start."""
    notes = []
    has_rest = rest.intervals.num_rows > 0
    if calibration is None and params.method == INS:
        notes.append(
            "no calibration: in-run bias, the filter's estimate from the drive itself "
            "(scale factor not corrected)"
        )
    elif calibration is None:
        notes.append(
            "no calibration: in-run bias from the drive's first static interval only "
            "(scale factor not corrected)"
            if has_rest
            else "no calibration and no static interval: no bias removed"
        )
    if not has_rest:
        if params.method != INS:  # ins says itself what a drive without a stop means
            notes.append(
                "no static interval found: no alignment, no in-run bias"
                + (", no zero-velocity update" if params.method == ZUPT else "")
            )
    elif not rest.starts_at_rest:
        notes.append(
            f"drive does not start at rest: first static interval at "
            f"{(rest.intervals[cols.START_NS][0].as_py() - session.start_ns) / 1e9:.1f} s"
        )
    return Bias(
        calibration if calibration is not None else Calibration.none(),
        calibration is not None,
        calibration is None and params.method != INS and not has_rest,
        notes,
    )


#: ``initial_speed_source`` of a drive that starts at rest, and of one whose start speed no
#: reference gives (0 m/s assumed); otherwise it is the speed topic read.
START_AT_REST, START_ASSUMED = "rest", "assumed"


@dataclass
class StartSpeed:
    """Where a drive's integration starts (:func:`start_speed`): ``speed`` m/s, its ``source``
    (:data:`START_AT_REST`, :data:`START_ASSUMED` or the speed topic read), and notes."""

    speed: float
    source: str
    notes: list[str]

    @property
    def known(self) -> float | None:
        """The start speed when a reference gave it (m/s); ``None`` at rest or assumed."""
        return self.speed if self.source not in (START_AT_REST, START_ASSUMED) else None


def start_speed(session: Session, rest: Rest, params: Params) -> StartSpeed:
    """0 m/s for a drive that starts at rest; else the speed reference's reading at its first
    sample when there is one, else 0 m/s assumed (with a note either way)."""
    if rest.starts_at_rest:
        return StartSpeed(0.0, START_AT_REST, [])
    topic = rest.speed_topic
    v0 = math.nan
    if topic is not None:
        ref = session.speed[topic]
        v0 = float(
            reference_speed_at(
                session.imu.stamp_ns[:1], ref.stamp_ns, ref.speed, params.static.reference_gap_s
            )[0]
        )
    if np.isfinite(v0):
        return StartSpeed(
            v0,
            str(topic),
            [
                f"integration starts from {topic} at the first sample, "
                f"{v0:.2f} m/s ({mps_to_kmh(v0):.1f} km/h)"
            ],
        )
    return StartSpeed(
        0.0,
        START_ASSUMED,
        [
            "integration starts from 0 m/s, assumed: the drive does not start at "
            "rest and no speed reference reads at its first sample"
        ],
    )


def full_model(calibration: Calibration, params: Params) -> tuple[bool, list[str]]:
    """Whether the full 3x3 model of ``calibration`` is applied (``params.use_matrix``, and
    always for a multi-position calibration), with notes."""
    use_matrix = params.use_matrix
    notes = []
    if calibration.method == MULTI_POSITION and calibration.has_matrix and not use_matrix:
        use_matrix = True
        notes.append("multi-position calibration: its full 3x3 model applied")
    if use_matrix and not calibration.has_matrix and calibration.method != cols.IN_RUN:
        notes.append("calibration has no 3x3 matrix: per-axis correction applied")
    return use_matrix, notes


@dataclass
class IntegrationStep:
    """What the correct and integrate steps of one method give: the ``correction``, the
    ``integrated`` table, the alignment found (``align_method``, ``yaw``, ``tilt`` deg,
    ``aligned``), the segment spans and their distance standard deviations when the method has
    its own (``None``: from the static intervals, unknown), summary values and notes."""

    correction: Correction
    integrated: pa.Table
    align_method: str
    yaw: float
    tilt: float
    aligned: bool
    spans: list[tuple[int, int]] | None = None
    spans_std: list[float] | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def integrate_drive(
    session: Session,
    calibration: Calibration,
    use_matrix: bool,
    rest: Rest,
    start: StartSpeed,
    g: float,
    params: Params,
    noise: NoiseModel | None,
) -> IntegrationStep:
    """The correct and integrate steps of ``params.method``: the strapdown smoother for ``ins``
    (``noise``: the sensor's noise model, or ``None``), else the alignment ``params.align`` asks
    for and the trapezoid integration of ``paper`` or ``zupt``; ``g`` m/s^2."""
    if params.method == INS:
        return _ins_step(session, calibration, use_matrix, rest, start, g, params, noise)
    return _trapezoid_step(session, calibration, use_matrix, rest, start, g, params)


@dataclass
class DriveComparison:
    """A drive against its references (:func:`compare_drive`): the ``comparison`` table, its
    figures, and notes."""

    table: pa.Table
    figures: Figures
    notes: list[str]


def _speeds(session: Session) -> dict[str, Any]:
    """The speed readings of a drive, by topic."""
    return {t: session.speed[t] for t in session.speed_topics()}


def _odometers(session: Session) -> dict[str, Any]:
    """The distance readings of a drive, by topic (a topic without any left out)."""
    return {t: d for t, d in session.distance.items() if len(d)}


def compare_drive(session: Session, step: IntegrationStep) -> DriveComparison:
    """The integrated velocity and distance against every speed and distance reference, and
    the drive's figures (a note when the odometer gives no distance error)."""
    velocity = step.integrated[cols.VELOCITY].to_numpy()
    distance = step.integrated[cols.DISTANCE].to_numpy()
    odo = _odometers(session)
    table = compare(session.imu.stamp_ns, velocity, distance, _speeds(session), odo)
    fig = figures(table, velocity, distance)
    notes = []
    if topics.ODOMETER not in odo or not np.isfinite(fig.odometer_delta):
        notes.append("fewer than two odometer readings: no distance error")
    return DriveComparison(table, fig, notes)


def drive_segments(session: Session, step: IntegrationStep, rest: Rest, params: Params) -> pa.Table:
    """The ``segments`` table: the drive between its stops (the method's own spans, else those
    between the static intervals) against the references."""
    integ = step.integrated
    spans = step.spans if step.spans is not None else segment_spans(rest.static)
    return segments_table(
        session.imu.stamp_ns,
        integ[cols.DISTANCE].to_numpy(),
        spans,
        step.spans_std,
        _speeds(session),
        _odometers(session).get(topics.ODOMETER),
        integ[cols.ZERO_VELOCITY].to_numpy(zero_copy_only=False)
        if params.method != PAPER
        else rest.static,
    )


def _final_distance_std(integrated: pa.Table) -> float:
    """The standard deviation of the distance at the drive's end (m; NaN when unknown)."""
    return float(integrated[cols.DISTANCE_STD][-1].as_py() or math.nan)


def quality_of(
    session: Session, params: Params, bias: Bias, rest: Rest, step: IntegrationStep, fig: Figures
) -> Quality:
    """The drive's quality flag (:func:`imulog.pipeline.quality.drive_quality`) from its
    calibration, stops, uncertainty and figures."""
    integ = step.integrated
    return drive_quality(
        uses_uncertainty=params.method == INS,
        stops=int(step.summary.get(STOPS_USED, rest.intervals.num_rows)),
        calibrated=bias.calibrated,
        velocity=integ[cols.VELOCITY].to_numpy(),
        velocity_std=integ[cols.VELOCITY_STD].to_numpy(zero_copy_only=False),
        distance=fig.distance,
        distance_std=_final_distance_std(integ),
        odometer_error=fig.distance_error,
        odometer_resolution=fig.odometer_resolution,
        speed_rmse=fig.rmse,
        speed_resolution={t: _resolution(session.speed[t]) for t in fig.rmse},
    )


def summary_row(
    session: Session,
    params: Params,
    *,
    rest: Rest,
    bias: Bias,
    start: StartSpeed,
    step: IntegrationStep,
    fig: Figures,
    segment_count: int,
    quality: Quality,
    notes: list[str],
) -> dict[str, Any]:
    """A drive's row of the ``summary`` table (column -> value, SI units) from its steps: what was
    measured. The runner adds what it was made from
    (:func:`imulog.pipeline.runner.with_provenance`)."""
    n = len(session.imu)
    corr = step.correction
    duration = session.duration_s
    row: dict[str, Any] = {
        cols.STARTED_AT: session.start_ns,
        cols.DURATION_S: duration,
        cols.SAMPLES: n,
        cols.RATE_HZ: (n - 1) / duration if duration > 0 else math.nan,
        cols.CALIBRATION_SOURCE: cols.NO_CALIBRATION
        if bias.nothing_removed
        else bias.calibration.source,
        cols.CORRECTION: corr.kind,
        cols.ALIGNED: bool(step.aligned),
        cols.ALIGN_METHOD: step.align_method,
        cols.ALIGN_ROLL: corr.roll_deg,
        cols.ALIGN_PITCH: corr.pitch_deg,
        cols.ALIGN_YAW: step.yaw,
        cols.ALIGN_TILT: step.tilt,
        cols.METHOD: params.method,
        cols.INITIAL_SPEED: start.speed,
        cols.INITIAL_SPEED_SOURCE: start.source,
        cols.STATIC_COUNT: rest.intervals.num_rows,
        cols.STATIC_S: float(np.sum(rest.intervals[cols.DURATION_S].to_numpy()))
        if rest.intervals.num_rows
        else 0.0,
        cols.DISTANCE: fig.distance,
        cols.DISTANCE_STD: _final_distance_std(step.integrated),
        cols.ODOMETER_DELTA: fig.odometer_delta,
        cols.ODOMETER_RESOLUTION: fig.odometer_resolution,
        cols.DISTANCE_OVER_ODOMETER: fig.distance_over_odometer,
        cols.DISTANCE_ERROR: fig.distance_error,
        cols.DISTANCE_ERROR_PERCENT: fig.distance_error_percent,
        cols.MAX_SPEED: fig.max_speed,
        cols.SEGMENT_COUNT: segment_count,
        cols.NOISE_MODEL: step.summary.get(cols.NOISE_MODEL, ""),
        cols.REFUSED_STOPS: step.summary.get(cols.REFUSED_STOPS),
        cols.QUALITY: quality.flag,
        cols.QUALITY_REASON: quality.reason,
        cols.NOTES: "; ".join(notes),
    }
    calibration = bias.calibration
    applied_bias = np.zeros(3) if corr.kind == NONE else np.nan_to_num(calibration.bias)
    applied_sf = np.zeros(3) if corr.kind == NONE else np.nan_to_num(calibration.scale_factor)
    if corr.kind == "matrix":
        applied_bias = calibration.matrix_bias
        applied_sf = np.diag(calibration.matrix) - 1
    for i in range(3):
        row[cols.INS_ACC_BIAS_XYZ[i]] = step.summary.get(cols.INS_ACC_BIAS_XYZ[i], math.nan)
        row[cols.INS_GYRO_BIAS_XYZ[i]] = step.summary.get(cols.INS_GYRO_BIAS_XYZ[i], math.nan)
        row[cols.BIAS_XYZ[i]] = float(applied_bias[i])
        row[cols.SF_XYZ[i]] = float(applied_sf[i])
        row[cols.IN_RUN_XYZ[i]] = float(corr.in_run_bias[i])
    for topic, name in cols.RMSE_COLUMNS:
        row[name] = fig.rmse.get(topic, math.nan)
    return row


def _resolution(readings: Any) -> float:
    res = np.asarray(readings.resolution, dtype=np.float64)
    return float(np.nanmax(res)) if res.size and np.isfinite(res).any() else 0.0


def _trapezoid_step(
    session: Session,
    calibration: Calibration,
    use_matrix: bool,
    rest: Rest,
    start: StartSpeed,
    g: float,
    params: Params,
) -> IntegrationStep:
    """``paper`` and ``zupt``: the alignment ``params.align`` asks for, correction, and the
    trapezoid integration of the forward axis."""
    imu = session.imu
    static = rest.static
    notes: list[str] = []
    rotation, align_method, yaw, tilt = None, ALIGN_NONE, math.nan, math.nan
    if params.align == ALIGN_MOUNT:
        alignment, why = _mount(session, calibration, use_matrix, static, rest.speed_topic)
        if alignment is not None:
            rotation, align_method = alignment.rotation, alignment.method
            yaw, tilt = alignment.yaw_deg, alignment.tilt_deg
            notes.append(
                f"mounting alignment ({alignment.method}): roll {alignment.roll_deg:.1f}, "
                f"pitch {alignment.pitch_deg:.1f}, yaw {alignment.yaw_deg:.1f}, tilt "
                f"{alignment.tilt_deg:.1f} deg"
            )
            notes += alignment.notes
        elif rest.intervals.num_rows:
            notes.append(f"no mounting alignment ({why}): levelled only")
    elif params.align == ALIGN_LEVEL and static.any():
        # Levelling leaves the heading alone: say so when the sensor looks turned in the car.
        # The principal direction is enough for that (and cheap); its sign is open, so the
        # angle is folded into 0-90 deg.
        alignment, _ = _mount(session, calibration, use_matrix, static, None)
        turned = None if alignment is None else abs((alignment.yaw_deg + 90.0) % 180.0 - 90.0)
        if turned is not None and turned > MOUNT_HINT_YAW_DEG:
            notes.append(
                f"the car's forward axis looks {turned:.0f} deg off the sensor's x "
                f"axis ({alignment.method}): levelling does not turn it; try "
                f"--align mount or --method ins"
            )
    corr = correct(
        imu.stamp_ns,
        imu.specific_force,
        imu.angular_rate,
        static,
        rest.reference,
        calibration,
        g,
        use_matrix=use_matrix,
        align=params.align != ALIGN_NONE,
        rotation=rotation,
    )
    aligned = params.align != ALIGN_NONE and bool(np.isfinite(corr.roll_deg))
    if aligned and rotation is None:
        align_method = ALIGN_LEVEL
        tilt = float(np.degrees(np.arccos(np.clip(corr.rotation[2, 2], -1.0, 1.0))))
    acc = corr.table[cols.ACC[0]].to_numpy()
    integ = integrate(imu.stamp_ns, acc, static, params.method, start.known)
    return IntegrationStep(corr, integ, align_method, yaw, tilt, aligned, notes=notes)


def _ins_step(
    session: Session,
    calibration: Calibration,
    use_matrix: bool,
    rest: Rest,
    start: StartSpeed,
    g: float,
    params: Params,
    noise: NoiseModel | None,
) -> IntegrationStep:
    """``ins``: the strapdown smoother on the calibrated IMU (:mod:`imulog.pipeline.ins`),
    and the correction into the vehicle frame it found. A start speed from a reference is known
    to that reference's resolution, and no better than :data:`INITIAL_SPEED_SIGMA_MIN`."""
    imu = session.imu
    static = rest.static
    topic = rest.speed_topic
    v0_sigma = max(_resolution(session.speed[topic]), INITIAL_SPEED_SIGMA_MIN) if topic else 0.0
    f, kind = apply_calibration(imu.specific_force, calibration, use_matrix)
    try:
        res = run_ins(
            imu.stamp_ns,
            f,
            imu.angular_rate,
            static,
            g,
            params.ins,
            noise,
            rest.starts_at_rest,
            start.known,
            v0_sigma,
            calibrated=kind != NONE,
        )
    except ValueError as err:
        raise PipelineError(str(session.path or "drive"), f"ins: {err}") from None
    corr = correct(
        imu.stamp_ns,
        imu.specific_force,
        imu.angular_rate,
        static,
        rest.reference,
        calibration,
        g,
        use_matrix=use_matrix,
        align=True,
        rotation=res.mount,
    )
    t = (imu.stamp_ns - imu.stamp_ns[0]) / 1e9
    integ = cols.INTEGRATED.table(
        {
            cols.STAMP_NS: imu.stamp_ns,
            cols.TIME_S: t,
            cols.ACCELERATION: res.acceleration,
            cols.VELOCITY: res.velocity,
            cols.DISTANCE: res.distance,
            cols.ZERO_VELOCITY: res.zero_velocity,
            cols.VELOCITY_UNCORRECTED: cumulative(res.acceleration, t) + (start.known or 0.0),
            cols.VELOCITY_STD: res.velocity_std,
            cols.DISTANCE_STD: res.distance_std,
            cols.ROAD_PITCH: np.degrees(res.road_pitch),
        }
    )
    _, _, yaw = euler_zyx_deg(res.mount)
    tilt = float(np.degrees(np.arccos(np.clip(res.mount[2, 2], -1.0, 1.0))))
    summary: dict[str, Any] = {
        cols.NOISE_MODEL: res.noise.source if res.noise else "",
        cols.REFUSED_STOPS: len(res.refused),
        STOPS_USED: len(res.stops),
    }
    for i in range(3):
        summary[cols.INS_ACC_BIAS_XYZ[i]] = float(res.acc_bias[i])
        summary[cols.INS_GYRO_BIAS_XYZ[i]] = float(res.gyro_bias[i])
    return IntegrationStep(
        corr,
        integ,
        INS_ALIGNMENT,
        yaw,
        tilt,
        True,
        [(s.start, s.end) for s in res.segments],
        [s.distance_std for s in res.segments],
        summary,
        _ins_notes(res, imu.stamp_ns),
    )


def _ins_notes(res: InsResult, stamp_ns: np.ndarray) -> list[str]:
    """What a user should know about an ``ins`` estimate."""
    notes = []
    if res.noise is not None:
        source = res.noise.source
        source = source if source.startswith("measured") else f"from {source}"
        notes.append(
            f"ins: noise levels {source} (accelerometer "
            f"{res.noise.accelerometer:.2g} m/s^2/sqrt(Hz), gyro "
            f"{res.noise.gyroscope:.2g} rad/s/sqrt(Hz))"
        )
    if res.alignment is not None:
        a = res.alignment
        if a.level_from != "first stop":
            notes.append(
                "ins: the drive does not start in a stop: levelled from its mean specific force"
            )
        if a.forward_from != "turns":
            notes.append(
                f"ins: the drive turns too little to tell forward from its turns "
                f"(correlation {a.turn_correlation:.2f}): the sense that makes the "
                f"distance between stops positive was taken"
            )
    t0 = int(stamp_ns[0])
    if res.refused:
        spans = ", ".join(
            f"{(stamp_ns[a] - t0) / 1e9:.1f}-{(stamp_ns[b - 1] - t0) / 1e9:.1f} s"
            for a, b in res.refused[:3]
        )
        notes.append(f"ins: {len(res.refused)} stop(s) refused, the IMU was moving there ({spans})")
    if not res.stops:
        notes.append(
            f"ins: no stop: only the non-holonomic constraint bounds the speed error, "
            f"so the estimate cannot be trusted far (distance +-{res.distance_std[-1]:.0f}"
            f" m at 1 sigma at the end)"
        )
    return notes


def _mount(
    session: Session,
    calibration: Calibration,
    use_matrix: bool,
    static: np.ndarray,
    topic: str | None,
) -> tuple[Any, str]:
    """The mounting alignment of a drive from its calibrated specific force and its static
    samples, with ``topic`` as the speed reference; ``(None, why)`` when it cannot be found."""
    if not static.any():
        return None, "no static interval"
    imu = session.imu
    f, _ = apply_calibration(imu.specific_force, calibration, use_matrix)
    ref = session.speed[topic] if topic else None
    try:
        return estimate_alignment(
            imu.stamp_ns,
            f,
            imu.angular_rate,
            static,
            ref.stamp_ns if ref else None,
            ref.speed if ref else None,
            topic or "",
        ), ""
    except ValueError as err:
        return None, str(err)


def summary_table(
    rows: Iterable[dict[str, Any]], metadata: dict[str, str] | None = None
) -> pa.Table:
    """The ``summary`` table from summary rows (as :func:`process_drive` makes them)."""
    rows = list(rows)
    data: dict[str, Any] = {name: [r.get(name) for r in rows] for name in cols.SUMMARY.names}
    data[cols.STARTED_AT] = pa.array(
        data[cols.STARTED_AT], type=cols.TS
    )  # no cast: no pyarrow.compute
    return cols.SUMMARY.table(data, metadata)
