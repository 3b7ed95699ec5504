"""Named road cases: the simulated drives issue 12 holds the ``ins`` method to.

``ROAD_CASES[name]`` is a :class:`DriveOptions`; pick a seed with :func:`road_case` (or
``dataclasses.replace(ROAD_CASES[name], seed=s)``) and call ``simulate_drive`` on it. Every case
has ``road_truth`` on (the truth table's road columns, ``segments`` and ``rests`` in its
metadata), a speedometer and an odometer as every drive, OBD speed at 5 Hz (integer km/h) and GPS
speed at 1 Hz, and an odometer reading at every stop. The sensor is the default (the paper's
Table 1 accelerometer errors, gyro bias about 0.01 rad/s), uncalibrated unless a calibration
session is simulated beside it.

| name | what |
|---|---|
| ``grade_1``, ``grade_3`` | the issue's ``imulog simulate drive --grade-change 1`` (3): 40 km/h, 750 m, the grade rises by 1 (3) deg over the middle third |
| ``hills`` | 60 km/h, 6 km, one stop: hills of +-3 deg (200-600 m each), 8 turns with 3 deg bank into them, body pitch 0.5 and roll 0.5 deg per m/s^2 |
| ``twenty_minutes`` | 50 km/h for 20 minutes with two 30 s stops (three drives of about 6 minutes), 12 turns, hills +-2 deg, bank 2 deg, body pitch and roll |
| ``phone_mount`` | a phone in a holder: tilted 45 deg, turned 90 deg (yaw), gyro scale error +0.5 % on every axis; 50 km/h, 3 km, one stop, 4 turns, hills +-1 deg |
| ``grade_step_1``, ``grade_step_3`` | 60 km/h, 3 km without a stop: the grade changes by 1 (3) deg over 30 m in the middle of the cruise |
"""

from __future__ import annotations

import dataclasses

from imulog.recorder.simulation.options import DriveOptions
from imulog.recorder.simulation.sensor_model import SensorParameters

_REFERENCES = {
    "obd_rate_hz": 5.0,
    "gps_rate_hz": 1.0,
    "odometer_at_stops": True,
    "road_truth": True,
}
_BODY = {"body_pitch_deg_per_mps2": 0.5, "body_roll_deg_per_mps2": 0.5}

#: The named cases (see the module docstring); seed 0.
ROAD_CASES: dict[str, DriveOptions] = {
    "grade_1": DriveOptions(grade_change_deg=1.0, **_REFERENCES),
    "grade_3": DriveOptions(grade_change_deg=3.0, **_REFERENCES),
    "hills": DriveOptions(
        speed_kmh=60.0,
        distance_m=6000.0,
        stops=1,
        stop_s=30.0,
        hills_deg=3.0,
        turns=8,
        bank_deg=3.0,
        **_BODY,
        **_REFERENCES,
    ),
    "twenty_minutes": DriveOptions(
        speed_kmh=50.0,
        duration_s=1200.0,
        stops=2,
        stop_s=30.0,
        turns=12,
        hills_deg=2.0,
        bank_deg=2.0,
        **_BODY,
        **_REFERENCES,
    ),
    "phone_mount": DriveOptions(
        speed_kmh=50.0,
        distance_m=3000.0,
        stops=1,
        tilt_deg=45.0,
        yaw_deg=90.0,
        turns=4,
        hills_deg=1.0,
        sensor=SensorParameters(gyro_scale_factor=(0.005, 0.005, 0.005)),
        **_BODY,
        **_REFERENCES,
    ),
    "grade_step_1": DriveOptions(
        speed_kmh=60.0, distance_m=3000.0, grade_step_deg=1.0, **_BODY, **_REFERENCES
    ),
    "grade_step_3": DriveOptions(
        speed_kmh=60.0, distance_m=3000.0, grade_step_deg=3.0, **_BODY, **_REFERENCES
    ),
}


def road_case(name: str, seed: int = 0, **changes: object) -> DriveOptions:
    """``ROAD_CASES[name]`` with ``seed`` and any other field changed.

    Raises:
        KeyError: no such case (the message lists the names).
    """
    if name not in ROAD_CASES:
        raise KeyError(f"no road case {name!r}; choose one of {', '.join(ROAD_CASES)}")
    return dataclasses.replace(ROAD_CASES[name], seed=seed, **changes)  # type: ignore[arg-type]
