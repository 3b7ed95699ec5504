"""Correct stage: calibration, mounting alignment and in-run residual bias.

For raw specific force ``f_raw`` (n, 3) m/s^2 in the sensor frame:

1. calibration, per axis ``f = (f_raw - bias) / (1 + SF)``, or with the full model
   ``f = M^-1 (f_raw - b)``;
2. mounting alignment (optional): ``f <- R f`` with either the given ``rotation`` (the full
   sensor-to-vehicle rotation of :mod:`imulog.pipeline.alignment`, levelled and turned so that x
   is the car's forward axis), or the levelling rotation: the one that takes the mean of ``f``
   over the reference static interval onto +z (the smallest such rotation: it levels the sensor
   and leaves its heading alone); afterwards the forward axis x is horizontal;
3. in-run residual bias: the mean over the reference static interval minus ``(0, 0, g)`` is removed
   (after alignment this is zero on x and y and the magnitude error on z; without alignment it is
   the whole static offset, bias and tilt alike).

The reference static interval is the first one (the static initialisation at the start of a drive).
The gyro's bias over the same interval is removed and its axes rotated with ``R``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from imulog.pipeline import columns as cols
from imulog.pipeline.alignment import euler_zyx_deg
from imulog.pipeline.calibration import Calibration
from imulog.pipeline.estimate import in_run_bias

PER_AXIS = "per-axis"
MATRIX = "matrix"
NONE = "none"


def apply_calibration(
    specific_force: np.ndarray, calibration: Calibration, use_matrix: bool = False
) -> tuple[np.ndarray, str]:
    """Calibrated specific force (n, 3) m/s^2 from raw ``specific_force`` (n, 3) m/s^2, and which
    correction was applied (``per-axis``, ``matrix`` or ``none``). ``use_matrix`` falls back to
    per axis when the calibration has no matrix."""
    f = np.asarray(specific_force, dtype=np.float64)
    if use_matrix and calibration.has_matrix:
        return np.linalg.solve(calibration.matrix, (f - calibration.matrix_bias).T).T, MATRIX
    bias = np.nan_to_num(calibration.bias)
    sf = np.nan_to_num(calibration.scale_factor)
    kind = PER_AXIS if (bias.any() or sf.any()) else NONE
    return (f - bias) / (1.0 + sf), kind


def leveling_rotation(gravity_reading: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) that takes the direction of ``gravity_reading`` (3,) (the specific
    force at rest: it points up) onto +z by the smallest angle."""
    u = np.asarray(gravity_reading, dtype=np.float64)
    norm = np.linalg.norm(u)
    if not np.isfinite(norm) or norm == 0:
        raise ValueError(f"gravity_reading must be a finite non-zero vector, got {u}")
    u = u / norm
    z = np.array([0.0, 0.0, 1.0])
    c = float(u @ z)
    if c < -1 + 1e-12:  # upside down: half a turn about x
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(u, z)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def roll_pitch_deg(gravity_reading: np.ndarray) -> tuple[float, float]:
    """Roll and pitch (deg) of a sensor whose specific force at rest is ``gravity_reading`` (3,):
    roll right-handed about x (y reads ``+g sin(roll)``), pitch right-handed about y (positive nose
    down: x reads ``-g sin(pitch)``)."""
    u = np.asarray(gravity_reading, dtype=np.float64)
    roll = np.degrees(np.arctan2(u[1], u[2]))
    pitch = np.degrees(np.arctan2(-u[0], np.hypot(u[1], u[2])))
    return float(roll), float(pitch)


@dataclass
class Correction:
    """What :func:`correct` did: the ``corrected`` table, the correction kind, the rotation
    (3, 3), roll and pitch (deg; NaN without alignment), the in-run residual bias removed (3,)
    m/s^2 (vehicle frame) and the gyro bias removed (3,) rad/s (sensor frame)."""

    table: pa.Table
    kind: str
    rotation: np.ndarray
    roll_deg: float
    pitch_deg: float
    in_run_bias: np.ndarray
    gyro_bias: np.ndarray


def correct(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    static: np.ndarray,
    reference: np.ndarray,
    calibration: Calibration,
    g: float,
    *,
    use_matrix: bool = False,
    align: bool = True,
    rotation: np.ndarray | None = None,
) -> Correction:
    """Corrected IMU samples (``corrected`` table, vehicle frame x forward, y left, z up).

    ``stamp_ns`` int64 (n,) ns; ``specific_force`` (n, 3) m/s^2 and ``angular_rate`` (n, 3) rad/s
    raw; ``static`` bool (n,) the samples at rest (copied to the table); ``reference`` bool (n,) the
    reference static interval for alignment and in-run bias (no alignment or in-run bias when it is
    empty); ``calibration`` what to apply; ``g`` local gravity (m/s^2); ``rotation`` (3, 3), if
    given (and ``align``), the sensor-to-vehicle rotation applied instead of the levelling one
    (``f_vehicle = rotation @ f_sensor``); roll and pitch are then its ZYX Euler angles.
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    reference = np.asarray(reference, dtype=bool)
    f, kind = apply_calibration(specific_force, calibration, use_matrix)
    roll = pitch = float("nan")
    have_ref = bool(reference.any())
    if align and rotation is not None:
        rotation = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
        roll, pitch, _ = euler_zyx_deg(rotation)
        f = f @ rotation.T
    elif align and have_ref:
        mean = f[reference].mean(axis=0)
        rotation = leveling_rotation(mean)
        roll, pitch = roll_pitch_deg(mean)
        f = f @ rotation.T
    else:
        rotation = np.eye(3)
    residual = in_run_bias(f, reference, g) if have_ref else np.zeros(3)
    f = f - residual
    w = np.asarray(angular_rate, dtype=np.float64)
    gyro_bias = w[reference].mean(axis=0) if have_ref else np.zeros(3)
    w = (w - gyro_bias) @ rotation.T
    t = (stamp_ns - stamp_ns[0]) / 1e9 if len(stamp_ns) else np.zeros(0)
    data: dict[str, object] = {
        cols.STAMP_NS: stamp_ns,
        cols.TIME_S: t,
        cols.STATIC: np.asarray(static, bool),
    }
    for i in range(3):
        data[cols.ACC[i]] = f[:, i]
        data[cols.RATE[i]] = w[:, i]
    return Correction(cols.CORRECTED.table(data), kind, rotation, roll, pitch, residual, gyro_bias)
