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
# Streams of the road features and the extra speed references (issue 12). They start at 21, so
# that error terms added to the sensor model can take 11-20 without touching these.
ROAD, OBD_SPEED, GPS_SPEED = 21, 22, 23
# Streams of the bias drift terms (issue 15): flicker of the accelerometer and gyro bias, gyro
# bias random walk.
BIAS_FLICKER, GYRO_FLICKER, GYRO_BIAS_WALK = 11, 12, 13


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
    """A drive: ``speed_kmh`` target, ``distance_m`` true total distance, ``static_s``
    initial and ``end_static_s`` final rest, ``grade_deg`` road grade (nose up positive) changing
    by ``grade_change_deg`` over the middle third, mounting ``tilt_deg``/``roll_deg``/``yaw_deg``
    (:func:`~imulog.recorder.simulation.trajectory.mounting_rotation`), ``stops`` extra stops of
    ``stop_s`` each, mean ``accel``/``decel`` (m/s^2).

    Real roads (all off by default; a drive with all of them off is the straight drive of the
    paper, made exactly as before): ``turns`` turns of ``turn_deg/2 .. turn_deg`` each (left or
    right at random), each as long as a peak lateral acceleration of ``turn_lateral_accel``
    (m/s^2) at the cruise speed needs; ``hills_deg`` peak grade of a chain of smooth hills (grade
    bumps of alternating sign, ``hill_length_m`` long each); ``grade_step_deg`` a change of grade
    over ``grade_step_m`` in the middle of the longest cruise; ``bank_deg`` road roll into each
    turn (peak, with the turn's curvature), ``crossfall_deg`` a constant road roll (left side up
    positive); ``body_pitch_deg_per_mps2`` nose up per m/s^2 of along-track acceleration (squat,
    dive when braking); ``body_roll_deg_per_mps2`` body roll out of the turn per m/s^2 of lateral
    acceleration. ``duration_s``: the session's length (s); when given, ``distance_m`` is solved
    for it. ``obd_rate_hz``/``gps_rate_hz``: OBD-II and GPS speed references (0: none);
    ``odometer_at_stops``: an odometer reading at every stop too. ``road_truth``: the truth table
    gets the road columns and segments (``None``: unless the drive is the plain straight one)."""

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
    turns: int = 0
    turn_deg: float = 90.0
    turn_lateral_accel: float = 2.0
    hills_deg: float = 0.0
    hill_length_m: tuple[float, float] = (200.0, 600.0)
    grade_step_deg: float = 0.0
    grade_step_m: float = 30.0
    bank_deg: float = 0.0
    crossfall_deg: float = 0.0
    body_pitch_deg_per_mps2: float = 0.0
    body_roll_deg_per_mps2: float = 0.0
    duration_s: float | None = None
    obd_rate_hz: float = 0.0
    gps_rate_hz: float = 0.0
    odometer_at_stops: bool = False
    road_truth: bool | None = None


#: Fields of :class:`DriveOptions` added for real roads (issue 12). In the truth metadata they are
#: written only when they differ from their defaults, so sessions made before them keep their
#: metadata byte for byte.
ROAD_FIELDS = (
    "turns",
    "turn_deg",
    "turn_lateral_accel",
    "hills_deg",
    "hill_length_m",
    "grade_step_deg",
    "grade_step_m",
    "bank_deg",
    "crossfall_deg",
    "body_pitch_deg_per_mps2",
    "body_roll_deg_per_mps2",
    "duration_s",
    "obd_rate_hz",
    "gps_rate_hz",
    "odometer_at_stops",
    "road_truth",
)
#: Road features that need the 3-D kinematics (the others keep the straight-drive model).
KINEMATIC_FIELDS = (
    "turns",
    "hills_deg",
    "grade_step_deg",
    "bank_deg",
    "crossfall_deg",
    "body_pitch_deg_per_mps2",
    "body_roll_deg_per_mps2",
)


def rng(opts: Common, stream: int) -> np.random.Generator:
    """The generator of one random ``stream`` of a session: ``default_rng([seed, session, stream])``."""
    return np.random.default_rng([opts.seed, opts.session, stream])
