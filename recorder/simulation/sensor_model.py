"""Error models of a low-cost MEMS IMU: accelerometer, gyroscope and magnetometer.

Accelerometer, per the paper's equation 1 extended by a misalignment matrix::

    acc_out = diag(1 + scale_factor) @ misalignment @ f + bias(t) + vibration + noise

with ``f`` the true specific force in the sensor frame (m/s^2; an axis pointing up reads +g) and
``bias(t) = bias + turn_on + random_walk(t)``. The defaults are the paper's Table 1 (MotionNode).
Gyroscope, the same form::

    omega_out = diag(1 + gyro_scale_factor) @ gyro_misalignment @ omega + gyro_bias + noise

(rad/s; scale factor 0 and misalignment identity by default, so ``omega_out = omega + gyro_bias +
noise``). Magnetometer: ``B + noise`` (T).

White noise is given as a density (unit/sqrt(Hz)) so that a session at any rate has the same
noise per unit bandwidth: the standard deviation of one sample is ``density * sqrt(rate_hz)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

#: Table 1 of the paper (MotionNode accelerometer): mean bias (m/s^2) and scale factor per axis.
TABLE1_BIAS = (-0.1418, 0.2275, -0.1060)
TABLE1_SCALE_FACTOR = (-0.0043, -0.00079, -0.0019)
#: Table 1 deviations (over the repeated calibration days) of bias (m/s^2) and scale factor.
TABLE1_BIAS_DEVIATION = (0.0014, 0.0023, 0.0020)
TABLE1_SCALE_FACTOR_DEVIATION = (9.6177e-5, 4.98e-4, 1.6733e-4)

#: Default white noise of the accelerometer: 0.02 m/s^2 per sample at 60 Hz (2.6e-3
#: m/s^2/sqrt(Hz), about 260 micro-g/sqrt(Hz), typical of low-cost MEMS parts).
DEFAULT_ACCEL_NOISE_DENSITY = 0.02 / np.sqrt(60.0)
#: Default gyro white noise: 0.003 rad/s per sample at 60 Hz.
DEFAULT_GYRO_NOISE_DENSITY = 0.003 / np.sqrt(60.0)


def _identity() -> list[list[float]]:
    return np.eye(3).tolist()


@dataclass(frozen=True)
class SensorParameters:
    """Parameters of the simulated IMU. Accelerometer in m/s^2, gyroscope in rad/s, field in T.

    ``bias_random_walk`` in m/s^2/sqrt(s) (the bias drifts by that much in one second, as a 1-sigma
    random walk). ``turn_on_bias_sigma``: the standard deviation of the offset drawn once per day
    (the day-to-day turn-on repeatability; Table 1's deviations). ``misalignment``: 3x3 matrix
    applied before the scale factors (identity = no misalignment). Vibration: ``engine_vibration``
    (m/s^2 rms, engine running, vehicle at rest) plus ``road_vibration_per_speed`` (m/s^2 rms per
    m/s of speed), weighted per vehicle axis by ``vibration_axis_weights``. Gyro:
    ``gyro_scale_factor`` per axis (1) and ``gyro_misalignment`` (3x3, applied before the scale
    factors, as the accelerometer's; :func:`misalignment_matrix` builds a small one).

    Bias drift terms of IEEE 952 (Annex C), so that a static session has a known Allan curve
    (all off by default): ``bias_instability`` (m/s^2) and ``gyro_bias_instability`` (rad/s), the
    coefficient ``B`` of a flicker (1/f) bias whose Allan deviation is flat at ``0.664 B``
    (:func:`flicker_noise`); ``gyro_bias_random_walk`` (rad/s/sqrt(s)), the gyro's rate random
    walk (the accelerometer's is ``bias_random_walk``); ``bias_random_walk_step_s``: both random
    walks step every so many seconds and hold in between (1 s, as before), or at every sample when
    it is 0 (then the Allan deviation is exactly ``K sqrt(tau / 3)``).
    """

    bias: tuple[float, float, float] = TABLE1_BIAS
    scale_factor: tuple[float, float, float] = TABLE1_SCALE_FACTOR
    misalignment: list[list[float]] = field(default_factory=_identity)
    noise_density: float = float(DEFAULT_ACCEL_NOISE_DENSITY)
    bias_random_walk: float = 2.0e-5
    turn_on_bias_sigma: tuple[float, float, float] = TABLE1_BIAS_DEVIATION
    gyro_bias: tuple[float, float, float] = (0.008, -0.005, 0.003)
    gyro_noise_density: float = float(DEFAULT_GYRO_NOISE_DENSITY)
    gyro_turn_on_sigma: float = 0.001
    mag_noise: float = 0.2e-6
    engine_vibration: float = 0.03
    road_vibration_per_speed: float = 0.004
    vibration_axis_weights: tuple[float, float, float] = (0.5, 0.4, 1.0)
    gyro_scale_factor: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_misalignment: list[list[float]] = field(default_factory=_identity)
    bias_instability: float = 0.0
    gyro_bias_instability: float = 0.0
    gyro_bias_random_walk: float = 0.0
    bias_random_walk_step_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("misalignment", "gyro_misalignment"):
            m = np.asarray(getattr(self, name), dtype=float)
            if m.shape != (3, 3):
                raise ValueError(f"{name} must be 3x3, got shape {m.shape}")
        vectors = ("bias", "scale_factor", "turn_on_bias_sigma", "gyro_bias", "gyro_scale_factor")
        for name in vectors:
            if len(getattr(self, name)) != 3:
                raise ValueError(f"{name} must have 3 values (x, y, z)")

    def scale_misalignment_matrix(self) -> np.ndarray:
        """``diag(1 + scale_factor) @ misalignment`` (3, 3): what maps true to measured force."""
        return np.diag(1.0 + np.asarray(self.scale_factor)) @ np.asarray(self.misalignment)

    def gyro_scale_misalignment_matrix(self) -> np.ndarray:
        """``diag(1 + gyro_scale_factor) @ gyro_misalignment`` (3, 3): true to measured rate."""
        return np.diag(1.0 + np.asarray(self.gyro_scale_factor)) @ np.asarray(
            self.gyro_misalignment
        )

    def to_json_dict(self) -> dict[str, object]:
        """The parameters as plain JSON-able values. Fields added after the committed samples
        were made (not in :data:`SAMPLE_FIELDS`) are left out while they hold their default, so
        the samples' truth metadata stays byte for byte what it was."""
        out = {}
        for f in dataclasses.fields(self):
            value = _plain(getattr(self, f.name))
            if f.name not in SAMPLE_FIELDS and value == _plain(_default(f)):
                continue
            out[f.name] = value
        out["scale_misalignment_matrix"] = self.scale_misalignment_matrix().tolist()
        if "gyro_scale_factor" in out or "gyro_misalignment" in out:
            out["gyro_scale_misalignment_matrix"] = self.gyro_scale_misalignment_matrix().tolist()
        return out


#: The fields :class:`SensorParameters` had when the committed samples were made.
SAMPLE_FIELDS = frozenset(
    {
        "bias",
        "scale_factor",
        "misalignment",
        "noise_density",
        "bias_random_walk",
        "turn_on_bias_sigma",
        "gyro_bias",
        "gyro_noise_density",
        "gyro_turn_on_sigma",
        "mag_noise",
        "engine_vibration",
        "road_vibration_per_speed",
        "vibration_axis_weights",
    }
)


def _default(f: dataclasses.Field) -> object:
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


def _plain(value: object) -> object:
    """Tuples and arrays as (nested) lists, for JSON and for comparing with a default."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def misalignment_matrix(angle_rad: float) -> np.ndarray:
    """A small non-orthogonality of three sensor axes (3, 3): ``I + sin(angle) / 2 [[0, 1, -1],
    [1, 0, 1], [-1, 1, 0]]``. Its rows are the axes the sensor senses along; each pair is
    ``angle_rad`` (rad) from square, to first order in the angle. Symmetric, so no rotation
    (which would be a mounting, not a sensor error)."""
    pattern = np.array([[0.0, 1.0, -1.0], [1.0, 0.0, 1.0], [-1.0, 1.0, 0.0]])
    return np.eye(3) + 0.5 * np.sin(angle_rad) * pattern


def white_noise(rng: np.random.Generator, n: int, density: float, rate_hz: float) -> np.ndarray:
    """(n, 3) white noise with ``density`` (unit/sqrt(Hz)) sampled at ``rate_hz``."""
    return rng.standard_normal((n, 3)) * (density * np.sqrt(rate_hz))


def random_walk(
    rng: np.random.Generator, t_s: np.ndarray, sigma: float, step_s: float = 1.0
) -> np.ndarray:
    """(n, 3) random walk at times ``t_s`` (s since the start), 0 at the start, that grows by
    ``sigma`` (unit/sqrt(s)) per sqrt(second). It steps once every ``step_s`` seconds and holds
    in between (a bias drifts far slower than the sample rate; the held values keep the truth
    table small); with ``step_s`` 0 it steps at every sample, by ``sigma sqrt(dt)``."""
    if step_s <= 0:
        t = np.asarray(t_s, dtype=np.float64)
        dt = np.diff(t, prepend=t[:1])
        return np.cumsum(rng.standard_normal((len(t), 3)) * (sigma * np.sqrt(dt))[:, None], axis=0)
    knot = np.floor(np.asarray(t_s) / step_s).astype(np.int64)
    steps = rng.standard_normal((int(knot[-1]) + 1, 3)) * (sigma * np.sqrt(step_s))
    steps[0] = 0.0
    return np.cumsum(steps, axis=0)[knot]


def band_limited_unit_noise(rng: np.random.Generator, n: int, rate_hz: float) -> np.ndarray:
    """(n, 3) zero-mean noise of unit rms per axis, band-passed to 3-25 Hz (road and engine
    vibration band; clipped below Nyquist). White if the rate is too low for the band."""
    white = rng.standard_normal((n, 3))
    high = min(25.0, 0.45 * rate_hz)
    if high <= 4.0 or n < 30:
        return white
    sos = signal.butter(4, [3.0, high], btype="bandpass", fs=rate_hz, output="sos")
    filtered = signal.sosfilt(sos, white, axis=0)
    rms = np.sqrt(np.mean(filtered**2, axis=0))
    return filtered / np.where(rms > 0, rms, 1.0)


def vibration(
    rng: np.random.Generator,
    speed: np.ndarray,
    engine_on: bool,
    params: SensorParameters,
    rate_hz: float,
    vehicle_to_sensor: np.ndarray,
) -> np.ndarray:
    """(n, 3) vibration in the sensor frame (m/s^2): engine (when on) plus road (grows with
    ``speed``, m/s), per vehicle axis weights, rotated by ``vehicle_to_sensor`` (3, 3)."""
    amplitude = params.engine_vibration * float(engine_on) + params.road_vibration_per_speed * speed
    unit = band_limited_unit_noise(rng, len(speed), rate_hz) * np.asarray(
        params.vibration_axis_weights
    )
    return (unit * amplitude[:, None]) @ vehicle_to_sensor.T


def accelerometer_output(
    specific_force: np.ndarray,
    bias: np.ndarray,
    params: SensorParameters,
    disturbance: np.ndarray,
) -> np.ndarray:
    """Measured specific force (n, 3), m/s^2: ``K @ f + bias + disturbance`` per sample, with
    ``K = diag(1 + SF) @ misalignment``; ``bias`` (n, 3) and ``disturbance`` (noise and vibration,
    (n, 3)) in m/s^2."""
    return specific_force @ params.scale_misalignment_matrix().T + bias + disturbance


def gyro_output(angular_rate: np.ndarray, params: SensorParameters) -> np.ndarray:
    """Gyro rate (n, 3), rad/s, before bias and noise: ``K_g @ omega`` per sample with ``K_g =
    diag(1 + gyro_scale_factor) @ gyro_misalignment``; ``angular_rate`` (n, 3) true, rad/s,
    sensor frame. With the defaults (no scale error, no misalignment) it is ``angular_rate``
    itself, unchanged to the bit."""
    k = params.gyro_scale_misalignment_matrix()
    if np.array_equal(k, np.eye(3)):
        return angular_rate
    return angular_rate @ k.T


def earth_magnetic_field(latitude_deg: float, heading_deg: float) -> np.ndarray:
    """Earth's field (T) in a level frame (x forward, y left, z up) of a vehicle heading
    ``heading_deg`` clockwise from north, from a centred dipole: total intensity
    ``30 uT * sqrt(1 + 3 sin^2(lat))`` and inclination ``atan(2 tan(lat))`` (field points down in
    the north). Riga (56.95 N): about 53 uT at 72 deg inclination (IGRF: 51 uT, 72.5 deg)."""
    lat = np.radians(latitude_deg)
    total = 30e-6 * np.sqrt(1.0 + 3.0 * np.sin(lat) ** 2)
    inclination = np.arctan(2.0 * np.tan(lat))
    psi = np.radians(heading_deg)
    north = np.array([np.cos(psi), np.sin(psi), 0.0])
    return total * (np.cos(inclination) * north + np.sin(inclination) * np.array([0.0, 0.0, -1.0]))


def flicker_noise(
    rng: np.random.Generator, n: int, coefficient: float, rate_hz: float
) -> np.ndarray:
    """(n, 3) flicker (1/f) noise, the bias instability of IEEE 952 Annex C: two-sided PSD
    ``S(f) = B^2 / (2 pi f)`` (``B`` = ``coefficient``, unit) at every Fourier frequency
    ``k rate_hz / n`` (k >= 1) of the record, made by shaping white noise in the frequency domain
    (gain ``B sqrt(rate_hz / (2 pi f))``, none at 0 Hz). Its Allan deviation is flat at
    ``sqrt(2 ln 2 / pi) B = 0.664 B`` from a few samples to about a tenth of the record
    (:func:`flicker_allan_variance` gives it exactly); the record is one period of the process."""
    if n < 2 or coefficient == 0:
        return np.zeros((n, 3))
    spectrum = np.fft.rfft(rng.standard_normal((n, 3)), axis=0)
    spectrum *= _flicker_gain(n, coefficient, rate_hz)[:, None]
    return np.fft.irfft(spectrum, n=n, axis=0)


def _flicker_gain(n: int, coefficient: float, rate_hz: float) -> np.ndarray:
    f = np.fft.rfftfreq(n, 1.0 / rate_hz)
    gain = np.zeros_like(f)
    gain[1:] = coefficient * np.sqrt(rate_hz / (2.0 * np.pi * f[1:]))
    return gain


def flicker_allan_variance(
    tau: np.ndarray, n: int, coefficient: float, rate_hz: float
) -> np.ndarray:
    """The expected Allan variance (unit^2) at ``tau`` (s, multiples of ``1 / rate_hz``) of
    :func:`flicker_noise` of ``n`` samples: ``sum_k P_k 2 sin^4(pi f_k tau) / (m^2 sin^2(pi f_k /
    rate_hz))`` with ``m = tau rate_hz`` and ``P_k`` the variance of Fourier bin ``k`` (``2 g_k^2
    / n``, the Nyquist bin half that), the response of the difference of two ``m``-sample means."""
    gain2 = _flicker_gain(n, coefficient, rate_hz) ** 2
    power = 2.0 * gain2 / n
    if n % 2 == 0:
        power[-1] /= 2.0
    f = np.fft.rfftfreq(n, 1.0 / rate_hz)[1:]
    power = power[1:]
    out = []
    for t in np.atleast_1d(np.asarray(tau, dtype=np.float64)):
        m = t * rate_hz
        x = np.pi * f / rate_hz
        out.append(float(np.sum(power * 2.0 * np.sin(m * x) ** 4 / (m**2 * np.sin(x) ** 2))))
    return np.array(out)


def bias_drift(
    flicker_rng: np.random.Generator,
    walk_rng: np.random.Generator,
    t_s: np.ndarray,
    rate_hz: float,
    instability: float,
    walk: float,
    step_s: float = 1.0,
) -> np.ndarray:
    """(n, 3) bias drift: :func:`flicker_noise` of coefficient ``instability`` plus
    :func:`random_walk` of ``walk`` (unit/sqrt(s)); zeros, drawing nothing, when both are 0."""
    n = len(t_s)
    out = np.zeros((n, 3))
    if instability > 0:
        out += flicker_noise(flicker_rng, n, instability, rate_hz)
    if walk > 0:
        out += random_walk(walk_rng, t_s, walk, step_s)
    return out
