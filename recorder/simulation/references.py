"""The car's own references, as a driver reads them: speedometer and odometer; and, when asked
for, OBD-II and GPS speed.

Speedometer: the dial reads high, as real ones do (UN ECE R39 allows 0 to +10 % + 4 km/h):
``reading_kmh = round(gain * v_kmh + offset_kmh)`` while ``v_kmh >= 1``, else 0, at 1 km/h
resolution, read every 5-10 s (uniform) while the car is out of its initial and final static
periods. Odometer: the display floors the internal count to 0.1 km; read at the first and last
sample. Reading times are IMU sample stamps; ``log_ns`` adds the operator's typing latency.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imulog.schemas.session import DistanceReadings, SpeedReadings
from imulog.schemas.units import METRES_PER_NAUTICAL_MILE, MPS_PER_KMH

SOURCE = "simulator"


@dataclass(frozen=True)
class ReferenceParameters:
    """Speedometer ``gain`` (1) and ``offset_kmh``, reading interval (s), operator latency (s);
    odometer resolution (m) and ``odometer_gain`` (1: the odometer counts the true distance)."""

    speedometer_gain: float = 1.03
    speedometer_offset_kmh: float = 1.0
    speedometer_resolution_kmh: float = 1.0
    interval_s: tuple[float, float] = (5.0, 10.0)
    latency_s: tuple[float, float] = (0.3, 1.5)
    odometer_resolution_m: float = 100.0
    odometer_gain: float = 1.0


def speedometer_reading_kmh(velocity: np.ndarray, params: ReferenceParameters) -> np.ndarray:
    """What the dial shows (km/h) at true ``velocity`` (m/s): high by gain and offset, rounded to
    the resolution; 0 below 1 km/h."""
    v_kmh = np.asarray(velocity) / MPS_PER_KMH
    res = params.speedometer_resolution_kmh
    shown = np.round((params.speedometer_gain * v_kmh + params.speedometer_offset_kmh) / res) * res
    return np.where(v_kmh >= 1.0, shown, 0.0)


def reading_indices(
    rng: np.random.Generator,
    t_s: np.ndarray,
    start_s: float,
    end_s: float,
    interval_s: tuple[float, float],
) -> np.ndarray:
    """Sample indices of readings taken every ``interval_s`` (uniform range, s) in [start, end]."""
    if end_s <= start_s:
        return np.zeros(0, dtype=np.int64)
    count = int(np.ceil((end_s - start_s) / interval_s[0])) + 1
    times = start_s + np.cumsum(rng.uniform(*interval_s, size=count))
    times = times[times <= end_s]
    return np.unique(np.clip(np.searchsorted(t_s, times), 0, len(t_s) - 1))


def speedometer(
    rng: np.random.Generator,
    stamp_ns: np.ndarray,
    t_s: np.ndarray,
    velocity: np.ndarray,
    window_s: tuple[float, float],
    params: ReferenceParameters,
) -> SpeedReadings:
    """Speedometer readings (m/s) at random times within ``window_s`` (s since the first sample)."""
    index = reading_indices(rng, t_s, window_s[0], window_s[1], params.interval_s)
    latency = np.rint(rng.uniform(*params.latency_s, size=len(index)) * 1e9).astype(np.int64)
    return SpeedReadings(
        stamp_ns=stamp_ns[index],
        speed=speedometer_reading_kmh(velocity[index], params) * MPS_PER_KMH,
        resolution=params.speedometer_resolution_kmh * MPS_PER_KMH,
        source=SOURCE,
        log_ns=stamp_ns[index] + latency,
    )


def odometer(
    rng: np.random.Generator,
    stamp_ns: np.ndarray,
    distance: np.ndarray,
    start_count_m: float,
    params: ReferenceParameters,
) -> DistanceReadings:
    """Odometer readings (m) at the first and last sample: ``floor(count / res) * res`` with
    ``count = start_count_m + odometer_gain * distance``."""
    index = np.array([0, len(stamp_ns) - 1])
    return odometer_at(rng, stamp_ns, distance, start_count_m, params, index)


def odometer_at(
    rng: np.random.Generator,
    stamp_ns: np.ndarray,
    distance: np.ndarray,
    start_count_m: float,
    params: ReferenceParameters,
    index: np.ndarray,
) -> DistanceReadings:
    """Odometer readings (m) at the samples ``index`` (e.g. the first, every stop, the last):
    ``floor(count / res) * res`` with ``count = start_count_m + odometer_gain * distance``."""
    index = np.asarray(index, dtype=np.int64)
    count = start_count_m + params.odometer_gain * distance[index]
    res = params.odometer_resolution_m
    latency = np.rint(rng.uniform(*params.latency_s, size=len(index)) * 1e9).astype(np.int64)
    return DistanceReadings(
        stamp_ns=stamp_ns[index],
        distance=np.floor(count / res) * res,
        resolution=res,
        source=SOURCE,
        log_ns=stamp_ns[index] + latency,
    )


#: OBD-II PID 0x0D: vehicle speed as an integer km/h; ELM327 answers take 50-150 ms.
OBD_RESOLUTION_KMH = 1.0
OBD_LATENCY_S = (0.05, 0.15)
#: GPS speed over ground: NMEA RMC knots with 2 decimals; 1-sigma noise of a consumer receiver.
GPS_RESOLUTION_MPS = 0.01 * METRES_PER_NAUTICAL_MILE / 3600.0
GPS_NOISE_MPS = 0.05


def sample_grid(t_s: np.ndarray, rate_hz: float) -> np.ndarray:
    """Indices of the samples nearest to a ``rate_hz`` grid over ``t_s`` (s), unique."""
    times = np.arange(0.0, t_s[-1] + 1e-12, 1.0 / rate_hz)
    return np.unique(np.clip(np.searchsorted(t_s, times), 0, len(t_s) - 1))


def obd_speed(
    rng: np.random.Generator,
    stamp_ns: np.ndarray,
    t_s: np.ndarray,
    velocity: np.ndarray,
    rate_hz: float,
) -> SpeedReadings:
    """OBD-II speed readings (m/s) every ``1 / rate_hz`` s over the session: the true speed
    rounded to whole km/h (PID 0x0D; the wheel-speed signal itself taken as exact)."""
    index = sample_grid(t_s, rate_hz)
    latency = np.rint(rng.uniform(*OBD_LATENCY_S, size=len(index)) * 1e9).astype(np.int64)
    kmh = np.round(np.abs(velocity[index]) / MPS_PER_KMH / OBD_RESOLUTION_KMH) * OBD_RESOLUTION_KMH
    return SpeedReadings(
        stamp_ns=stamp_ns[index],
        speed=kmh * MPS_PER_KMH,
        resolution=OBD_RESOLUTION_KMH * MPS_PER_KMH,
        source=SOURCE,
        log_ns=stamp_ns[index] + latency,
    )


def gps_speed(
    rng: np.random.Generator,
    stamp_ns: np.ndarray,
    t_s: np.ndarray,
    horizontal_speed: np.ndarray,
    rate_hz: float,
) -> SpeedReadings:
    """GPS speed over ground (m/s) every ``1 / rate_hz`` s: ``|v_h + noise|`` (``GPS_NOISE_MPS``
    1-sigma, so a car at rest reads a few cm/s), rounded to 0.01 knot; ``horizontal_speed`` is
    the speed in the horizontal plane (m/s: ``v cos(grade)``). Stamped at the fix; received
    0.1-0.3 s later."""
    index = sample_grid(t_s, rate_hz)
    noisy = np.abs(horizontal_speed[index] + rng.standard_normal(len(index)) * GPS_NOISE_MPS)
    latency = np.rint(rng.uniform(0.1, 0.3, size=len(index)) * 1e9).astype(np.int64)
    return SpeedReadings(
        stamp_ns=stamp_ns[index],
        speed=np.round(noisy / GPS_RESOLUTION_MPS) * GPS_RESOLUTION_MPS,
        resolution=GPS_RESOLUTION_MPS,
        source=SOURCE,
        log_ns=stamp_ns[index] + latency,
    )
