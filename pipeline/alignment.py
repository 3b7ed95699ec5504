"""Mounting alignment without a ruler: the rotation from the sensor frame to the vehicle frame.

A sensor fixed in a car at an unknown angle (a phone in a holder, a box under a seat) is aligned in
two steps, from the recording alone:

1. **Up** (levelling): the mean specific force over the static samples, normalised. At rest the
   accelerometer reads the reaction to gravity, which points up (DESIGN.md: +g on an axis that
   points up). A per-axis bias of ``b`` m/s^2 tilts this by about ``b / g`` rad, so a calibrated
   sensor gives the better up.
2. **Forward** (heading within the horizontal plane), from the accelerations while driving:

   - with a speed reference (OBD, CAN, speedometer, GPS): the horizontal direction ``h`` whose
     acceleration best matches the reference's change of speed. Over windows between reference
     readings ``t_j < t_{j+1}`` (at least ``window_s`` apart), least squares of
     ``v(t_{j+1}) - v(t_j) = h . int a_h dt + c (t_{j+1} - t_j)`` with ``a_h`` the specific
     force projected onto the horizontal plane and ``c`` a constant (bias and mean grade); the
     reference's latency (GPS speed lags by a second or two) is the one of ``-max_lag_s ..
     max_lag_s`` that correlates best.
     Integrating the IMU instead of differentiating the reference keeps its quantisation (OBD
     speed is integer km/h) from dominating; ``|h|`` should come out near 1 (it is the IMU's
     horizontal scale against the reference) and its sign is the forward sense. The fit only
     fixes the heading when the drive accelerates across as well as along (turns): on a straight
     drive the component of ``h`` across the track multiplies nearly nothing and is free, so a
     fit whose heading standard error exceeds ``max_heading_se_deg`` is not used (the principal
     direction below is, which is exactly what a straight drive determines);
   - without one: the principal direction of the horizontal acceleration while moving and not
     turning (``|yaw rate| < max_yaw_rate``, so centripetal acceleration does not pull it
     sideways), smoothed over ``smooth_s``; its sense is the one that makes the distance driven
     between stops positive (cars mostly drive forwards).

The result is ``R`` (3, 3) with rows forward, left (= up x forward) and up in sensor axes, so that
``f_vehicle = R @ f_sensor`` (x forward, y left, z up). Its angles are reported as ZYX Euler angles
of the sensor in the vehicle frame (``R = Rz(yaw) Ry(pitch) Rx(roll)``) and as the tilt of the
sensor's z axis from vertical.

Static samples come from :mod:`imulog.pipeline.static` (the pipeline's detector); the zero-speed
readings of the reference are not used to find them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from imulog.pipeline.integrate import cumulative, zupt_velocity
from imulog.pipeline.static import (
    StaticParams,
    detect_static,
    interval_mask,
    moving_mean,
    sample_rate,
)
from imulog.schemas import topics
from imulog.schemas.session import Session

#: ``method`` values of :class:`Alignment`.
SPEED_REFERENCE = "speed-reference"
PRINCIPAL_DIRECTION = "principal-direction"


@dataclass(frozen=True)
class AlignmentParams:
    """``window_s``: shortest window between reference readings for the speed fit (s);
    ``min_speed``: windows where the reference stays below this at both ends are left out (m/s);
    ``max_yaw_rate``: samples turning faster are left out of the principal direction (rad/s);
    ``smooth_s``: moving-average length of the horizontal acceleration for it (s);
    ``max_lag_s``, ``lag_step_s``: latencies of the reference tried (s; GPS speed lags);
    ``max_heading_se_deg``: the speed fit is used only when its heading's standard error is
    below this (deg)."""

    window_s: float = 2.0
    min_speed: float = 0.5
    max_yaw_rate: float = 0.05
    smooth_s: float = 1.0
    max_lag_s: float = 3.0
    lag_step_s: float = 0.1
    max_heading_se_deg: float = 2.0


@dataclass
class Alignment:
    """A mounting alignment. ``rotation`` (3, 3): ``f_vehicle = rotation @ f_sensor``; its rows
    ``forward``, ``left``, ``up`` (3,) are unit vectors in sensor axes. Angles in degrees:
    ``roll_deg``, ``pitch_deg``, ``yaw_deg`` (ZYX Euler angles of the sensor in the vehicle frame)
    and ``tilt_deg`` (sensor z from vertical). ``method`` is ``speed-reference`` (then
    ``reference`` names the topic, ``correlation`` is that of fitted and reference speed changes
    and ``gain`` is ``|h|``) or ``principal-direction`` (``correlation`` is then the share of the
    horizontal acceleration variance along forward). ``static_samples`` were averaged for up."""

    rotation: np.ndarray
    forward: np.ndarray
    left: np.ndarray
    up: np.ndarray
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    tilt_deg: float
    method: str
    reference: str = ""
    correlation: float = float("nan")
    gain: float = float("nan")
    static_samples: int = 0
    notes: list[str] = field(default_factory=list)

    def apply(self, vectors: np.ndarray) -> np.ndarray:
        """``vectors`` (n, 3) in sensor axes rotated into the vehicle frame, (n, 3)."""
        return apply_rotation(vectors, self.rotation)

    def as_dict(self) -> dict[str, object]:
        """Plain numbers for JSON / reports."""
        return {
            "method": self.method,
            "reference": self.reference,
            "rotation": self.rotation.tolist(),
            "forward": self.forward.tolist(),
            "left": self.left.tolist(),
            "up": self.up.tolist(),
            "roll_deg": self.roll_deg,
            "pitch_deg": self.pitch_deg,
            "yaw_deg": self.yaw_deg,
            "tilt_deg": self.tilt_deg,
            "correlation": self.correlation,
            "gain": self.gain,
            "static_samples": self.static_samples,
            "notes": list(self.notes),
        }


def apply_rotation(vectors: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """``rotation @ v`` for each row of ``vectors`` (n, 3); ``rotation`` (3, 3)."""
    return np.asarray(vectors, dtype=np.float64) @ np.asarray(rotation, dtype=np.float64).T


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(3)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0:
        raise ValueError(f"{name} must be a finite non-zero vector, got {v}")
    return v / n


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (deg) between two vectors (3,)."""
    a, b = _unit(a, "a"), _unit(b, "b")
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)))


def gravity_direction(specific_force: np.ndarray, static: np.ndarray) -> np.ndarray:
    """Unit vector (3,) "up" in sensor axes: the mean specific force (n, 3) m/s^2 over the samples
    where ``static`` (n,) is True.

    Raises:
        ValueError: no static sample.
    """
    static = np.asarray(static, dtype=bool)
    if not static.any():
        raise ValueError("no static samples: the gravity direction needs the sensor at rest")
    return _unit(np.asarray(specific_force, dtype=np.float64)[static].mean(axis=0), "mean at rest")


def horizontal_basis(up: np.ndarray) -> np.ndarray:
    """Two orthonormal vectors (2, 3) spanning the plane normal to ``up`` (3,)."""
    u = _unit(up, "up")
    seed = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = _unit(seed - (seed @ u) * u, "e1")
    return np.vstack([e1, np.cross(u, e1)])


def rotation_from_axes(forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation (3, 3), rows forward, left, up (sensor axes), from ``up`` (3,) and a ``forward``
    (3,) that is made exactly horizontal (its component along up is removed)."""
    u = _unit(up, "up")
    f = _unit(np.asarray(forward, dtype=np.float64) - (np.asarray(forward) @ u) * u, "forward")
    return np.vstack([f, np.cross(u, f), u])


def euler_zyx_deg(rotation: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (deg) with ``rotation = Rz(yaw) Ry(pitch) Rx(roll)`` (3, 3)."""
    R = np.asarray(rotation, dtype=np.float64)
    roll = np.degrees(np.arctan2(R[2, 1], R[2, 2]))
    pitch = np.degrees(-np.arcsin(np.clip(R[2, 0], -1.0, 1.0)))
    yaw = np.degrees(np.arctan2(R[1, 0], R[0, 0]))
    return float(roll), float(pitch), float(yaw)


def forward_from_speed(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    up: np.ndarray,
    speed_stamp_ns: np.ndarray,
    speed: np.ndarray,
    params: AlignmentParams = AlignmentParams(),  # noqa: B008 - frozen dataclass
) -> tuple[np.ndarray, float, float, float, int]:
    """Forward direction (3,) in sensor axes from a speed reference (see the module docstring).

    ``stamp_ns`` int64 (n,) ns and ``specific_force`` (n, 3) m/s^2 of the IMU; ``up`` (3,);
    ``speed_stamp_ns`` int64 (k,) ns and ``speed`` (k,) m/s of the reference. Returns the unit
    forward vector, the correlation of fitted and reference speed changes, ``|h|`` (the IMU's
    horizontal gain against the reference; noise in the integrated acceleration biases it low, so
    it is a check, not a scale calibration), the latency of the reference (s, within
    ``params.max_lag_s``; the one with the best correlation) and the number of windows used.

    Raises:
        ValueError: fewer than 10 usable windows (the reference does not overlap the IMU while
            the car moves), or the heading's standard error exceeds
            ``params.max_heading_se_deg`` (too little acceleration across the track).
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    basis = horizontal_basis(up)
    a_h = np.asarray(specific_force, dtype=np.float64) @ basis.T  # (n, 2)
    t = (stamp_ns - stamp_ns[0]) / 1e9
    ts = (np.asarray(speed_stamp_ns, dtype=np.int64) - stamp_ns[0]) / 1e9
    v = np.asarray(speed, dtype=np.float64)
    inside = (ts >= t[0]) & (ts <= t[-1]) & np.isfinite(v)
    ts, v = ts[inside], v[inside]
    # readings at least window_s apart: the first reading in each window_s bin
    _, pick = np.unique(
        np.floor((ts - ts[0]) / params.window_s) if len(ts) else ts, return_index=True
    )
    ts, v = ts[pick], v[pick]
    if len(ts) < 11:
        raise ValueError("fewer than 10 reference windows inside the IMU span")
    cum = np.column_stack(
        [
            np.concatenate(([0.0], np.cumsum(0.5 * (a_h[1:, i] + a_h[:-1, i]) * np.diff(t))))
            for i in range(2)
        ]
    )
    dv, dt = np.diff(v), np.diff(ts)
    moving = np.maximum(v[1:], v[:-1]) >= params.min_speed
    if moving.sum() < 10:
        raise ValueError(f"fewer than 10 reference windows with speed >= {params.min_speed} m/s")
    best = None
    step = params.lag_step_s
    lags = np.arange(-round(params.max_lag_s / step), round(params.max_lag_s / step) + 1) * step
    for lag in lags:  # a few dozen candidate latencies of the reference, not a loop over samples
        A = np.column_stack([np.interp(ts - lag, t, cum[:, i]) for i in range(2)])
        design = np.column_stack([np.diff(A, axis=0)[moving], dt[moving]])
        sol, *_ = np.linalg.lstsq(design, dv[moving], rcond=None)
        corr = float(np.corrcoef(design @ sol, dv[moving])[0, 1])
        if best is None or corr > best[0]:
            best = (corr, sol, float(lag))
    corr, sol, lag = best  # type: ignore[misc]
    # standard error of the heading atan2(h2, h1) from the least-squares covariance
    A = np.column_stack([np.interp(ts - lag, t, cum[:, i]) for i in range(2)])
    design = np.column_stack([np.diff(A, axis=0)[moving], dt[moving]])
    dof = max(len(design) - 3, 1)
    s2 = float(np.sum((design @ sol - dv[moving]) ** 2)) / dof
    cov = s2 * np.linalg.pinv(design.T @ design)[:2, :2]
    h1, h2 = sol[0], sol[1]
    r2 = max(h1 * h1 + h2 * h2, 1e-300)
    jac = np.array([-h2, h1]) / r2
    heading_se = float(np.degrees(np.sqrt(max(jac @ cov @ jac, 0.0))))
    if not heading_se <= params.max_heading_se_deg:
        raise ValueError(
            f"heading from the speed fit uncertain by {heading_se:.1f} deg (too "
            f"little acceleration across the track)"
        )
    h = sol[:2] @ basis
    return _unit(h, "forward fit"), corr, float(np.linalg.norm(sol[:2])), lag, int(moving.sum())


def forward_from_principal_direction(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    up: np.ndarray,
    static: np.ndarray,
    params: AlignmentParams = AlignmentParams(),  # noqa: B008 - frozen dataclass
) -> tuple[np.ndarray, float]:
    """Forward direction (3,) in sensor axes without a speed reference (see the module
    docstring): the principal direction of the smoothed horizontal specific force (n, 3) m/s^2
    over moving, non-turning samples; ``angular_rate`` (n, 3) rad/s; ``static`` (n,) bool.
    Returns the unit vector and the share of the horizontal variance along it (0.5 .. 1: near
    0.5 the direction is poorly determined).

    Raises:
        ValueError: fewer than two seconds of moving, non-turning samples.
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    static = np.asarray(static, dtype=bool)
    u = _unit(up, "up")
    basis = horizontal_basis(u)
    rate = sample_rate(stamp_ns)
    win = max(int(round(params.smooth_s * rate)), 1)
    f = np.asarray(specific_force, dtype=np.float64)
    a_h = moving_mean(f @ basis.T, win)
    yaw = moving_mean(np.asarray(angular_rate, dtype=np.float64) @ u, win)
    use = ~static & (np.abs(yaw) < params.max_yaw_rate)
    if use.sum() < 2 * rate:
        raise ValueError("fewer than 2 s of moving, non-turning samples")
    x = a_h[use] - a_h[use].mean(axis=0)
    w, vec = np.linalg.eigh(x.T @ x)
    h = vec[:, 1] @ basis
    share = float(w[1] / max(w.sum(), 1e-300))
    # sense: the distance driven between stops, integrated along h, should be positive
    t = (stamp_ns - stamp_ns[0]) / 1e9
    v, _ = zupt_velocity(t, f @ h, static)
    return (h if cumulative(v, t)[-1] >= 0 else -h), share


def estimate_alignment(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    static: np.ndarray,
    speed_stamp_ns: np.ndarray | None = None,
    speed: np.ndarray | None = None,
    reference: str = "",
    params: AlignmentParams = AlignmentParams(),  # noqa: B008 - frozen dataclass
) -> Alignment:
    """The mounting alignment of a drive (see the module docstring).

    ``stamp_ns`` int64 (n,) ns; ``specific_force`` (n, 3) m/s^2 (calibrated if a calibration is
    known) and ``angular_rate`` (n, 3) rad/s in sensor axes; ``static`` (n,) bool, samples at rest
    (from :func:`imulog.pipeline.static.static_mask` or the intervals of ``detect_static``);
    ``speed_stamp_ns`` (k,) ns and ``speed`` (k,) m/s: a speed reference, optional;
    ``reference`` its name, for the report. Falls back to the principal direction (with a note)
    when the reference gives too few windows.

    Raises:
        ValueError: no static sample, or no way to find forward.
    """
    up = gravity_direction(specific_force, static)
    notes: list[str] = []
    method, corr, gain = PRINCIPAL_DIRECTION, float("nan"), float("nan")
    forward = None
    if speed_stamp_ns is not None and speed is not None and len(speed):
        try:
            forward, corr, gain, lag, windows = forward_from_speed(
                stamp_ns, specific_force, up, speed_stamp_ns, speed, params
            )
            method = SPEED_REFERENCE
            notes.append(
                f"forward from {windows} windows of {reference or 'the speed reference'}"
                f" (reference latency {lag:+.1f} s)"
            )
        except ValueError as err:
            notes.append(f"speed reference not usable ({err}): principal direction used")
    if forward is None:
        forward, corr = forward_from_principal_direction(
            stamp_ns, specific_force, angular_rate, up, static, params
        )
        reference = ""
    R = rotation_from_axes(forward, up)
    roll, pitch, yaw = euler_zyx_deg(R)
    tilt = float(np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0))))
    return Alignment(
        R,
        R[0],
        R[1],
        R[2],
        roll,
        pitch,
        yaw,
        tilt,
        method,
        reference,
        corr,
        gain,
        int(np.count_nonzero(static)),
        notes,
    )


def session_alignment(
    session: Session,
    specific_force: np.ndarray | None = None,
    static_params: StaticParams | None = None,
    params: AlignmentParams = AlignmentParams(),  # noqa: B008 - frozen dataclass
    use_reference: bool = True,
) -> Alignment:
    """:func:`estimate_alignment` of a session: static intervals from the pipeline's detector,
    the best speed reference present (:data:`~imulog.schemas.topics.SPEED_PREFERENCE`) unless
    ``use_reference`` is false. ``specific_force`` (n, 3) m/s^2 replaces the raw one (e.g. after calibration)."""
    imu = session.imu
    f = imu.specific_force if specific_force is None else np.asarray(specific_force, np.float64)
    found = detect_static(imu.stamp_ns, f, imu.angular_rate, static_params or StaticParams())
    static = interval_mask(len(imu), found)
    topic = topics.preferred_speed_topic(session.speed_topics()) if use_reference else None
    ref = session.speed[topic] if topic else None
    return estimate_alignment(
        imu.stamp_ns,
        f,
        imu.angular_rate,
        static,
        ref.stamp_ns if ref else None,
        ref.speed if ref else None,
        topic or "",
        params,
    )
