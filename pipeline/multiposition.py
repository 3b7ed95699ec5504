"""Multi-position accelerometer calibration without external equipment.

Source: D. Tedaldi, A. Pretto, E. Menegatti, "A robust and easy to implement method for IMU
calibration without external equipments", IEEE ICRA 2014, pp. 3042-3049 (the method of IMU-TK).

The sensor is set by hand into many (>= 9, typically 20-40) static orientations. In each, the only
specific force is the reaction to gravity, so the calibrated magnitude must equal local g. With the
model (the paper's eqs. 7-10, written here with the bias subtracted)::

    a = T K (f - b)

    T = [[1, -a_yz,  a_zy],      K = diag(s_x, s_y, s_z)      b = (b_x, b_y, b_z)
         [0,     1, -a_zx],
         [0,     0,     1]]

(``f`` the raw reading, ``T`` the axis misalignment with the accelerometer's x axis taken as the
reference and its y axis in the reference x-y plane, ``K`` the scale, ``b`` the bias), the nine
parameters minimise the paper's cost (eq. 11) over the static intervals ``k``::

    L = sum_k (g^2 - |T K (mean f_k - b)|^2)^2

solved here with Levenberg-Marquardt (``scipy.optimize.least_squares``) from ``T = K = I``,
``b = 0`` (a raw-count session imported with nominal scale and offset starts close to that).

Static intervals come from the pipeline's detector (:mod:`imulog.pipeline.static`). As in the
paper (Sec. IV-A), the detector's threshold is not fixed: the fit is run for each of several
threshold factors and the one with the smallest residual is kept. Units: ``f`` and ``b`` in the
session's m/s^2 (for a raw-count sensor: the nominal conversion of the import), ``T`` and ``K``
dimensionless.

In the terms of :class:`imulog.pipeline.calibration.Calibration` (``out = M a + b``):
``M = (T K)^-1`` and ``matrix_bias = b``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

from imulog.pipeline import columns as cols
from imulog.pipeline.calibration import Calibration
from imulog.pipeline.errors import CalibrationError, CalibrationSkippedError
from imulog.pipeline.estimate import calibrate_session, not_a_calibration, site_gravity
from imulog.pipeline.params import StaticParams
from imulog.pipeline.static import detect_static, interval_table
from imulog.schemas.session import Session

#: ``Calibration.method`` of this calibration.
MULTI_POSITION = "multi-position"
#: Fewest static poses for nine parameters (the paper asks for more than 9; 3-4 per axis pair).
MIN_POSES = 9


@dataclass(frozen=True)
class MultipositionParams:
    """``window_s`` and ``min_duration_s``: the static detector's window and shortest pose (s);
    ``factors``: the detector thresholds tried (multiples of the noise floor, as the paper's
    ``k * sigma_init^2``); ``max_iterations`` of the solver; two intervals less than
    ``merge_gap_s`` apart whose mean directions differ by less than ``merge_angle_deg`` are one
    pose (a knock on the table splits a pose, it does not make a new one); poses whose directions
    are within ``distinct_angle_deg`` of each other count as one orientation: the nine parameters
    need :data:`MIN_POSES` distinct ones (a six-position session, each axis up and down, has six:
    its misalignment is not determined, use the six-position method)."""

    window_s: float = 1.0
    min_duration_s: float = 2.0
    factors: tuple[float, ...] = (2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)
    max_iterations: int = 200
    merge_gap_s: float = 1.0
    merge_angle_deg: float = 1.0
    distinct_angle_deg: float = 10.0


def misalignment_matrix(alpha: np.ndarray) -> np.ndarray:
    """``T`` (3, 3) from ``alpha = (a_yz, a_zy, a_zx)`` (rad, small angles; the paper's eq. 8)."""
    a_yz, a_zy, a_zx = np.asarray(alpha, dtype=np.float64).reshape(3)
    return np.array([[1.0, -a_yz, a_zy], [0.0, 1.0, -a_zx], [0.0, 0.0, 1.0]])


def apply_model(
    specific_force: np.ndarray, bias: np.ndarray, scale: np.ndarray, alpha: np.ndarray
) -> np.ndarray:
    """Calibrated ``T K (f - b)`` (n, 3) for raw ``specific_force`` (n, 3); ``bias`` (3,) in its
    unit, ``scale`` (3,) dimensionless, ``alpha`` (3,) rad."""
    TK = misalignment_matrix(alpha) * np.asarray(scale, dtype=np.float64).reshape(1, 3)
    return (np.asarray(specific_force, dtype=np.float64) - np.asarray(bias).reshape(1, 3)) @ TK.T


def merge_poses(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    intervals: pa.Table,
    gap_s: float,
    angle_deg: float,
) -> pa.Table:
    """The ``static_intervals`` table with neighbours less than ``gap_s`` apart whose mean
    specific force directions differ by less than ``angle_deg`` joined into one interval (the
    samples between them are included). ``stamp_ns`` (n,) ns, ``specific_force`` (n, 3)."""
    if intervals.num_rows < 2:
        return intervals
    start = intervals[cols.START_INDEX].to_numpy()
    end = intervals[cols.END_INDEX].to_numpy()
    mean = np.column_stack([intervals[m].to_numpy() for m in cols.MEAN])
    unit = mean / np.linalg.norm(mean, axis=1, keepdims=True)
    gap = (stamp_ns[start[1:]] - stamp_ns[end[:-1] - 1]) / 1e9
    cos = np.clip(np.einsum("ij,ij->i", unit[1:], unit[:-1]), -1, 1)
    join = (gap < gap_s) & (np.degrees(np.arccos(cos)) < angle_deg)
    first = np.concatenate(([True], ~join))
    group = np.cumsum(first) - 1
    new_start = start[first]
    new_end = np.zeros(len(new_start), dtype=np.int64)
    np.maximum.at(new_end, group, end)
    return interval_table(np.asarray(stamp_ns, np.int64), specific_force, new_start, new_end)


def distinct_orientations(means: np.ndarray, angle_deg: float) -> int:
    """How many different orientations the pose means (k, 3) hold: the connected groups of poses
    whose directions are within ``angle_deg`` of each other."""
    m = np.asarray(means, dtype=np.float64).reshape(-1, 3)
    if not len(m):
        return 0
    unit = m / np.linalg.norm(m, axis=1, keepdims=True)
    close = unit @ unit.T >= np.cos(np.radians(angle_deg))
    from scipy.sparse import csr_matrix  # scipy only when a fit is run: it takes 1 s to import
    from scipy.sparse.csgraph import connected_components

    count, _ = connected_components(csr_matrix(close), directed=False)
    return int(count)


def magnitude_residual(means: np.ndarray, g: float) -> np.ndarray:
    """``|f_k| - g`` (k,) for pose means (k, 3), in their unit."""
    return np.linalg.norm(np.asarray(means, dtype=np.float64), axis=1) - g


def fit_poses(means: np.ndarray, g: float, max_iterations: int = 200) -> tuple[np.ndarray, ...]:
    """Fit the nine parameters to pose means (k, 3) (see the module docstring); ``g`` m/s^2.

    Returns ``bias`` (3,), ``scale`` (3,), ``alpha`` (3,) rad and the calibrated residual
    ``|a_k| - g`` (k,).

    Raises:
        ValueError: fewer than :data:`MIN_POSES` poses.
    """
    means = np.asarray(means, dtype=np.float64)
    if len(means) < MIN_POSES:
        raise ValueError(f"{len(means)} static poses; the fit needs at least {MIN_POSES}")

    def cost(x: np.ndarray) -> np.ndarray:
        a = apply_model(means, x[6:9], x[3:6], x[0:3])
        return (g * g - np.einsum("ij,ij->i", a, a)) / g  # / g: residual in m/s^2-ish units

    x0 = np.array([0, 0, 0, 1, 1, 1, 0, 0, 0], dtype=np.float64)
    from scipy.optimize import least_squares

    sol = least_squares(cost, x0, method="lm", max_nfev=max_iterations * 10, xtol=1e-12, ftol=1e-12)
    alpha, scale, bias = sol.x[0:3], sol.x[3:6], sol.x[6:9]
    return bias, scale, alpha, magnitude_residual(apply_model(means, bias, scale, alpha), g)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


@dataclass
class MultipositionResult:
    """A multi-position calibration. ``bias`` (3,) in the session's unit (m/s^2), ``scale`` (3,),
    ``alpha`` (3,) rad = (a_yz, a_zy, a_zx); ``gravity`` m/s^2; ``intervals`` the static poses used
    (``static_intervals`` table); ``residual_before`` / ``residual_after`` (k,) ``|f_k| - g`` per
    pose, raw and calibrated (m/s^2); ``factor`` the detector threshold kept."""

    bias: np.ndarray
    scale: np.ndarray
    alpha: np.ndarray
    gravity: float
    intervals: pa.Table
    residual_before: np.ndarray
    residual_after: np.ndarray
    factor: float
    notes: list[str] = field(default_factory=list)

    @property
    def rms_before(self) -> float:
        """RMS of ``|f| - g`` over the poses before calibration (m/s^2)."""
        return _rms(self.residual_before)

    @property
    def rms_after(self) -> float:
        """RMS of ``|a| - g`` over the poses after calibration (m/s^2)."""
        return _rms(self.residual_after)

    @property
    def rms_common_gain(self) -> float:
        """RMS of ``c |f| - g`` with the one gain ``c`` that fits best: what a single scale
        factor for all axes achieves (m/s^2), a fairer 'before' for a raw-count sensor whose
        nominal scale is a guess."""
        m = self.residual_before + self.gravity
        c = self.gravity * m.sum() / (m @ m)
        return _rms(c * m - self.gravity)

    @property
    def misalignment(self) -> np.ndarray:
        """``T`` (3, 3)."""
        return misalignment_matrix(self.alpha)

    def apply(self, specific_force: np.ndarray) -> np.ndarray:
        """Calibrated specific force (n, 3) m/s^2 from raw (n, 3)."""
        return apply_model(specific_force, self.bias, self.scale, self.alpha)

    def calibration(self, source: str = "", start_ns: int | None = None) -> Calibration:
        """As a :class:`Calibration` (``out = M a + b`` with ``M = (T K)^-1``); apply it with
        ``use_matrix``. Per axis, ``bias = b`` and ``scale_factor = diag(M) - 1``."""
        M = np.linalg.inv(self.misalignment * self.scale.reshape(1, 3))
        return Calibration(
            bias=self.bias.copy(),
            scale_factor=np.diag(M) - 1,
            matrix=M,
            matrix_bias=self.bias.copy(),
            residual=np.full(3, self.rms_after),
            gravity=self.gravity,
            source=source,
            method=MULTI_POSITION,
            start_ns=start_ns,
            repetitions=np.full(3, self.intervals.num_rows),
            notes=self.notes
            + [
                f"multi-position (Tedaldi et al. 2014): {self.intervals.num_rows} "
                f"poses, RMS |a| - g {self.rms_before:.4f} -> {self.rms_after:.4f} "
                f"m/s^2; residual is that of the magnitude, on every axis"
            ],
        )


def calibrate_multiposition(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    g: float,
    params: MultipositionParams = MultipositionParams(),  # noqa: B008 - frozen dataclass
) -> MultipositionResult:
    """Multi-position calibration of one session (see the module docstring).

    ``stamp_ns`` int64 (n,) ns; ``specific_force`` (n, 3) m/s^2 raw; ``angular_rate`` (n, 3) rad/s
    (the detector uses both); ``g`` local gravity m/s^2. Each detector threshold in
    ``params.factors`` is tried; the fit with the smallest RMS residual is kept.

    Raises:
        ValueError: no threshold gives :data:`MIN_POSES` static poses in as many distinct
            orientations.
    """
    best: MultipositionResult | None = None
    tried = []
    for factor in params.factors:
        sp = StaticParams(
            window_s=params.window_s, factor=factor, min_duration_s=params.min_duration_s
        )
        found = merge_poses(
            np.asarray(stamp_ns, np.int64),
            specific_force,
            detect_static(stamp_ns, specific_force, angular_rate, sp),
            params.merge_gap_s,
            params.merge_angle_deg,
        )
        means = np.column_stack([found[m].to_numpy() for m in cols.MEAN])
        distinct = distinct_orientations(means, params.distinct_angle_deg)
        tried.append(f"{factor:g}: {found.num_rows}/{distinct}")
        if found.num_rows < MIN_POSES or distinct < MIN_POSES:
            continue
        bias, scale, alpha, after = fit_poses(means, g, params.max_iterations)
        result = MultipositionResult(
            bias, scale, alpha, g, found, magnitude_residual(means, g), after, factor
        )
        if best is None or result.rms_after < best.rms_after:
            best = result
    if best is None:
        raise ValueError(
            f"fewer than {MIN_POSES} static poses in distinct orientations at every "
            f"detector threshold (factor: poses/orientations {', '.join(tried)}); "
            f"the nine parameters need at least {MIN_POSES} orientations more than "
            f"{params.distinct_angle_deg:g} deg apart (a six-position session has "
            f"six: use the six-position method)"
        )
    best.notes.append(
        f"detector threshold factor {best.factor:g} kept (tried factor: "
        f"poses/orientations {', '.join(tried)})"
    )
    return best


def calibrate_session_multiposition(
    session: Session,
    gravity: float | None = None,
    params: MultipositionParams = MultipositionParams(),  # noqa: B008 - frozen dataclass
    source: str | None = None,
) -> MultipositionResult:
    """:func:`calibrate_multiposition` of a calibration session. ``gravity`` (m/s^2) if given,
    else the International Gravity Formula at the session's latitude and height (the default
    site, with a note, when it does not say).

    Raises:
        CalibrationError: too few static poses (names the session).
    """
    notes: list[str] = []
    if gravity is None:
        g, notes = site_gravity(session.metadata.latitude_deg, session.metadata.height_m)
    else:
        g = float(gravity)
        notes.append(f"g = {g} m/s^2 given")
    imu = session.imu
    try:
        result = calibrate_multiposition(
            imu.stamp_ns, imu.specific_force, imu.angular_rate, g, params
        )
    except ValueError as err:
        where = source if source is not None else str(session.path or "calibration session")
        raise not_a_calibration(session, where) or CalibrationError(where, str(err)) from err
    result.notes[:0] = notes
    return result


def calibrate_session_any(
    session: Session,
    params: StaticParams = StaticParams(),  # noqa: B008 - frozen dataclass
    source: str | None = None,
) -> Calibration:
    """The calibration ``imulog process`` takes from a calibration session: the six-position
    estimate (:func:`imulog.pipeline.estimate.calibrate_session`) when the session holds each axis
    up and down; otherwise (hand-held poses, an IMU-TK style session) the multi-position one
    (:func:`calibrate_session_multiposition`, with a note saying why), its poses as the holds.

    Raises:
        CalibrationError: the session is not a calibration session (its metadata says so).
        CalibrationSkippedError: neither method gives an estimate; the reason names both, and how to
            calibrate it by hand and give the result with ``--calibration``.
    """
    where = source if source is not None else str(session.path or "calibration session")
    try:
        return calibrate_session(session, params, source=where)
    except CalibrationError as six:
        if not_a_calibration(session, where) is not None:
            raise
        six_reason = getattr(six, "reason", str(six))
    try:
        result = calibrate_session_multiposition(session, source=where)
    except CalibrationError as multi:
        raise CalibrationSkippedError(
            where,
            (
                f"not calibrated: six-position: {six_reason}; multi-position: "
                f"{getattr(multi, 'reason', multi)}; calibrate it by hand (imulog calibrate {where} "
                f"--method multiposition -o cal.json, with --gravity if need be) and give "
                f"--calibration cal.json"
            ),
        ) from multi
    start = int(session.imu.stamp_ns[0]) if len(session.imu) else None
    cal = result.calibration(where, start)
    cal.holds = result.intervals
    cal.notes.insert(
        0, f"not a six-position session ({six_reason}): calibrated with the multi-position method"
    )
    return cal
