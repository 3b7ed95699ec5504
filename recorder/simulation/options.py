"""Options of the scenarios and the random streams they draw from."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from imulog.recorder.simulation import references as refs
from imulog.recorder.simulation import sensor_model as sm
from imulog.schemas.earth import DEFAULT_HEIGHT_M, DEFAULT_LATITUDE_DEG

#: Default start of a calibration session (the drives follow, dated later).
DEFAULT_STARTED_AT = "2010-05-10T09:00:00Z"
#: Default start of a drive: the day after the default calibration, as the paper's first drive,
#: so that a drive and a calibration simulated with the defaults pair (calibration first).
DEFAULT_DRIVE_STARTED_AT = "2010-05-11T10:00:00Z"

# Random streams (the third element of the seed sequence).
ACCEL_NOISE, GYRO_NOISE, MAG_NOISE, BIAS_WALK, VIBRATION = 1, 2, 3, 4, 5
PROFILE, SPEEDOMETER, ODOMETER, LATENCY, TURN_ON = 6, 7, 8, 9, 10


@dataclass(frozen=True)
class Common:
    """Options every scenario shares. ``mag_rate_hz``: the magnetometer is reported on every
    ``round(rate_hz / mag_rate_hz)``-th IMU sample (``None``: on every sample). ``day`` selects
    the turn-on bias draw (sessions of one day share it); ``session`` separates the noise streams
    of sessions with one seed."""

    seed: int = 0
    rate_hz: float = 60.0
    started_at: str = DEFAULT_STARTED_AT
    latitude_deg: float = DEFAULT_LATITUDE_DEG
    height_m: float = DEFAULT_HEIGHT_M
    heading_deg: float = 0.0
    day: int = 0
    session: int = 0
    log_latency_s: tuple[float, float] = (0.002, 0.006)
    mag_rate_hz: float | None = 10.0
    sensor: sm.SensorParameters = field(default_factory=sm.SensorParameters)
    references: refs.ReferenceParameters = field(default_factory=refs.ReferenceParameters)


@dataclass(frozen=True)
class CalibrationOptions(Common):
    """Six-position calibration: ``repetitions`` x ``hold_s`` (s) per position, ``rotation_s``
    (s) to turn from one position to the next."""

    repetitions: int = 5
    hold_s: float = 60.0
    rotation_s: float = 5.0


@dataclass(frozen=True)
class DriveOptions(Common):
    """A straight drive: ``speed_kmh`` target, ``distance_m`` true total distance, ``static_s``
    initial and ``end_static_s`` final rest, ``grade_deg`` road grade (nose up positive) changing
    by ``grade_change_deg`` over the middle third, mounting ``tilt_deg``/``roll_deg``/``yaw_deg``,
    ``stops`` extra stops of ``stop_s`` each, mean ``accel``/``decel`` (m/s^2)."""

    started_at: str = DEFAULT_DRIVE_STARTED_AT
    speed_kmh: float = 40.0
    distance_m: float = 750.0
    static_s: float = 60.0
    end_static_s: float = 20.0
    grade_deg: float = 0.0
    grade_change_deg: float = 0.0
    tilt_deg: float = 0.0
    roll_deg: float = 0.0
    yaw_deg: float = 0.0
    stops: int = 0
    stop_s: float = 20.0
    accel: float = 1.2
    decel: float = 1.5


def rng(opts: Common, stream: int) -> np.random.Generator:
    """The generator of one random ``stream`` of a session: ``default_rng([seed, session, stream])``."""
    return np.random.default_rng([opts.seed, opts.session, stream])
