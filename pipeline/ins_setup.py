"""What the ``ins`` filter needs before it starts, from the IMU alone: noise levels, a coarse
attitude and mounting, and where the road's pitch may change.

- **Noise levels** (:func:`noise_levels`): white-noise densities of the accelerometer and gyro,
  from the noise model when one is given, else measured from the session: the larger of the
  standard deviation at the longest stop and that of first differences while driving divided by
  sqrt(2) (exact for white noise, an upper bound for band-limited vibration), divided by
  sqrt(rate) to give a density.
- **Coarse alignment** (:func:`coarse_alignment`): up from the mean specific force of the first
  stop (of the whole drive when it starts on the move), the starting gyro bias from the mean rate
  there, forward from the principal direction of the horizontal acceleration
  (:func:`imulog.pipeline.alignment.forward_from_principal_direction`). Its sense: in a turn a
  car moving forwards accelerates towards the inside, so the yaw rate and the sideways specific
  force correlate positively (``a_left = v * yaw_rate``); when the drive turns too little to
  tell, the sense that makes the distance between stops positive.
- **Body pitch** (:func:`body_pitch_gain`): a car's body pitches nose up when it accelerates and
  down when it brakes (squat and dive), by about 0.5 deg per m/s^2; the gain is the least-squares
  fit of the gyro's pitch to the longitudinal specific force over what changes faster than the
  road.
- **Road pitch rate** (:func:`road_pitch_rate`): the random-walk rate (rad^2/s) of the road-pitch
  state per epoch: high where the gyro-integrated pitch of the vehicle, less its body pitch,
  changes over a window by more than ``threshold`` times what the gyro's white noise explains, a
  floor elsewhere, spread over the window. The road is held flat where the gyro cannot tell that
  it is not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imulog.pipeline.alignment import (
    AlignmentParams,
    forward_from_principal_direction,
    rotation_from_axes,
)
from imulog.pipeline.noise_model import NoiseModel
from imulog.pipeline.static import moving_mean, runs

#: The turn-correlation that decides the forward sense (below it, the distance decides).
TURN_CORRELATION_MIN = 0.2


@dataclass(frozen=True)
class NoiseLevels:
    """White-noise densities used by the filter: accelerometer m/s^2/sqrt(Hz), gyro
    rad/s/sqrt(Hz); bias random walks m/s^2/sqrt(s) and rad/s/sqrt(s); where they came from."""

    accelerometer: float
    gyroscope: float
    accelerometer_bias_rw: float
    gyroscope_bias_rw: float
    source: str


def _finite(value: float) -> bool:
    return value is not None and math.isfinite(value) and value > 0


def measured_noise(
    specific_force: np.ndarray, angular_rate: np.ndarray, static: np.ndarray, rate_hz: float
) -> tuple[float, float]:
    """Accelerometer (m/s^2/sqrt(Hz)) and gyro (rad/s/sqrt(Hz)) white-noise densities of a drive
    (see the module docstring); ``specific_force`` (n, 3), ``angular_rate`` (n, 3), ``static``
    (n,) bool, ``rate_hz`` the sample rate."""
    out = []
    start, end = runs(static)
    longest = int(np.argmax(end - start)) if len(start) else -1
    moving = ~np.asarray(static, dtype=bool)
    both = moving[1:] & moving[:-1]
    for x in (np.asarray(specific_force), np.asarray(angular_rate)):
        at_rest = float(x[start[longest] : end[longest]].std(axis=0).mean()) if longest >= 0 else 0
        diffs = np.diff(x, axis=0)[both]
        driving = float(diffs.std(axis=0).mean()) / math.sqrt(2.0) if len(diffs) > 10 else 0.0
        out.append(max(at_rest, driving) / math.sqrt(rate_hz))
    return out[0], out[1]


def noise_levels(
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    static: np.ndarray,
    rate_hz: float,
    model: NoiseModel | None,
    acc_bias_rw: float,
    gyro_bias_rw: float,
) -> NoiseLevels:
    """The :class:`NoiseLevels` of a drive: the ``model``'s figures where it has them, the
    drive's own (:func:`measured_noise`) and the defaults ``acc_bias_rw``, ``gyro_bias_rw``
    elsewhere."""
    acc, gyr = measured_noise(specific_force, angular_rate, static, rate_hz)
    if model is None:
        return NoiseLevels(acc, gyr, acc_bias_rw, gyro_bias_rw, "measured from the drive")
    return NoiseLevels(
        model.accelerometer_noise_density if _finite(model.accelerometer_noise_density) else acc,
        model.gyroscope_noise_density if _finite(model.gyroscope_noise_density) else gyr,
        model.accelerometer_random_walk
        if _finite(model.accelerometer_random_walk)
        else acc_bias_rw,
        model.gyroscope_random_walk if _finite(model.gyroscope_random_walk) else gyro_bias_rw,
        model.source or "noise model",
    )


@dataclass
class CoarseAlignment:
    """Starting values: ``up`` (3,) unit vector in sensor axes, ``gyro_bias`` (3,) rad/s,
    ``mount`` (3, 3) sensor-to-vehicle rotation (rows forward, left, up in sensor axes),
    ``level_from`` (``first stop`` or ``drive mean``), ``forward_from`` (how the forward sense
    was decided) and the turn correlation that decided it."""

    up: np.ndarray
    gyro_bias: np.ndarray
    mount: np.ndarray
    level_from: str
    forward_from: str
    turn_correlation: float


def turn_correlation(
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    mount: np.ndarray,
    moving: np.ndarray,
    window: int,
) -> float:
    """Correlation (-1 .. 1) of the yaw rate and the sideways specific force of ``mount``'s
    vehicle frame over the ``moving`` (n,) samples, both smoothed over ``window`` samples;
    positive when ``mount``'s forward is the car's (see the module docstring)."""
    lateral = moving_mean(np.asarray(specific_force) @ mount[1], window)[moving]
    yaw = moving_mean(np.asarray(angular_rate) @ mount[2], window)[moving]
    lateral, yaw = lateral - lateral.mean(), yaw - yaw.mean()
    denom = math.sqrt(float(lateral @ lateral) * float(yaw @ yaw))
    return float(lateral @ yaw) / denom if denom > 0 else 0.0


def coarse_alignment(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    static: np.ndarray,
    rate_hz: float,
    starts_at_rest: bool,
) -> CoarseAlignment:
    """Up, starting gyro bias and mounting of a drive (see the module docstring).
    ``stamp_ns`` (n,) int64 ns, ``specific_force`` (n, 3) m/s^2 (calibrated when a calibration
    is known), ``angular_rate`` (n, 3) rad/s, ``static`` (n,) bool the stops.

    Raises:
        ValueError: the drive has fewer than 2 s of straight driving (no forward direction).
    """
    f = np.asarray(specific_force, dtype=np.float64)
    w = np.asarray(angular_rate, dtype=np.float64)
    static = np.asarray(static, dtype=bool)
    start, end = runs(static)
    if starts_at_rest and len(start):
        first = slice(int(start[0]), int(end[0]))
        up, bias, level_from = f[first].mean(axis=0), w[first].mean(axis=0), "first stop"
    else:
        up, level_from = f.mean(axis=0), "drive mean"
        bias = w[static].mean(axis=0) if static.any() else np.zeros(3)
    up = up / np.linalg.norm(up)
    forward, _ = forward_from_principal_direction(
        stamp_ns, f, w - bias, up, static, AlignmentParams()
    )
    mount = rotation_from_axes(forward, up)
    corr = turn_correlation(f, w - bias, mount, ~static, max(int(round(rate_hz)), 1))
    forward_from = "distance between stops positive"
    if abs(corr) >= TURN_CORRELATION_MIN:
        forward_from = "turns"
        if corr < 0:
            mount = rotation_from_axes(-forward, up)
            corr = -corr
    return CoarseAlignment(up, bias, mount, level_from, forward_from, corr)


def nose_up_angle(
    pitch_increment: np.ndarray, duration: np.ndarray, moving: np.ndarray
) -> np.ndarray:
    """The car's nose-up angle (K,) rad at the end of each epoch from the gyro alone: the
    rotation about the vehicle's left axis (``pitch_increment`` (K,) rad per epoch; nose up is a
    negative rotation about left) summed over each drive between stops (``moving`` (K,) bool),
    from 0, with the drive's mean rate (residual bias) removed; 0 at stops."""
    angle = np.zeros(len(duration))
    for a, b in zip(*runs(moving), strict=True):
        rate = -pitch_increment[a:b] / duration[a:b]
        angle[a:b] = np.cumsum((rate - rate.mean()) * duration[a:b])
    return angle


def _high_pass(values: np.ndarray, moving: np.ndarray, window: int) -> np.ndarray:
    """``values`` (K,) less their centred moving mean over ``window`` epochs, per drive between
    stops; 0 at stops."""
    out = np.zeros(len(values))
    for a, b in zip(*runs(moving), strict=True):
        out[a:b] = values[a:b] - moving_mean(values[a:b], window)
    return out


def body_pitch_gain(
    angle: np.ndarray,
    forward_force: np.ndarray,
    moving: np.ndarray,
    duration: np.ndarray,
    window_s: float,
    limit: float,
) -> float:
    """The car's body pitch per unit of longitudinal acceleration (rad per m/s^2; squat and
    dive, nose up when accelerating), by least squares of the gyro's ``angle`` (K,) rad
    (:func:`nose_up_angle`) on the ``forward_force`` (K,) m/s^2 (specific force along the car),
    both less their moving mean over ``window_s`` (what changes faster than the road), in
    ``[0, limit]``. The specific force carries ``g`` times the body pitch too, hence the
    ``1 / (1 - g k)`` (Earth's ``g`` taken as 9.8: a 1 % effect on a 10 % correction)."""
    epoch_s = float(np.median(duration)) if len(duration) else 1.0
    window = max(int(round(window_s / epoch_s)), 3)
    theta, force = _high_pass(angle, moving, window), _high_pass(forward_force, moving, window)
    denom = float(force @ force)
    k = float(theta @ force) / denom if denom > 0 else 0.0
    k = k / (1.0 - 9.8 * k) if 0 < 9.8 * k < 0.5 else k
    return min(max(k, 0.0), limit)


def road_pitch_rate(
    angle: np.ndarray,
    duration: np.ndarray,
    moving: np.ndarray,
    gyro_density: float,
    window_s: float,
    threshold: float,
    floor: float,
) -> np.ndarray:
    """The road-pitch random-walk rate (K,) rad^2/s per epoch (see the module docstring).

    ``angle`` (K,) rad: the gyro's nose-up angle of the car less its body pitch
    (:func:`nose_up_angle`); ``duration`` (K,) s; ``moving`` (K,) bool; ``gyro_density``
    rad/s/sqrt(Hz); the change over centred windows of ``window_s`` s counts when its square
    exceeds ``threshold^2`` times the gyro's angle variance over the window, else the rate is
    ``floor``.
    """
    K = len(duration)
    q = np.full(K, floor)
    epoch_s = float(np.median(duration)) if K else 1.0
    half = max(int(round(0.5 * window_s / epoch_s)), 1)
    elapsed = np.concatenate(([0.0], np.cumsum(duration)))
    for a, b in zip(*runs(moving), strict=True):
        if b - a < 2:
            continue
        i = np.arange(b - a)
        lo, hi = np.clip(i - half, 0, b - a - 1), np.clip(i + half, 0, b - a - 1)
        span = np.maximum(elapsed[a + hi + 1] - elapsed[a + lo + 1], 1e-3)
        change2 = (angle[a:b][hi] - angle[a:b][lo]) ** 2
        local = np.where(change2 > threshold**2 * gyro_density**2 * span, change2 / span, floor)
        padded = np.pad(local, half, mode="edge")
        q[a:b] = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1).max(axis=1)
    return q
