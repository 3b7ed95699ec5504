"""The noise model of an IMU: the white noise and bias drift of its accelerometer and gyro.

Plain data (no numpy), in SI units and in the key names of Kalibr's ``imu.yaml`` where Kalibr has
one, so that one model serves the ``ins`` method (its process and measurement noise) and a Kalibr
user alike. A figure that is not known is NaN.

- ``accelerometer_noise_density``: white noise of the specific force, m/s^2/sqrt(Hz) (the
  velocity random walk, m/s/sqrt(s)); Kalibr's key.
- ``accelerometer_random_walk``: random walk of the accelerometer bias, m/s^3/sqrt(Hz)
  (m/s^2/sqrt(s)); Kalibr's key.
- ``accelerometer_bias_instability``: the flat minimum of the Allan deviation / 0.664, m/s^2.
- ``gyroscope_noise_density``: white noise of the angular rate, rad/s/sqrt(Hz) (the angle random
  walk, rad/sqrt(s)); Kalibr's key.
- ``gyroscope_random_walk``: random walk of the gyro bias, rad/s^2/sqrt(Hz) (rad/s/sqrt(s));
  Kalibr's key.
- ``gyroscope_bias_instability``: rad/s.
- ``source``: where the figures come from (a calibration session, a file, the drive itself).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class NoiseModel:
    """One IMU's noise figures (see the module docstring for units); NaN where unknown."""

    accelerometer_noise_density: float = math.nan
    accelerometer_random_walk: float = math.nan
    accelerometer_bias_instability: float = math.nan
    gyroscope_noise_density: float = math.nan
    gyroscope_random_walk: float = math.nan
    gyroscope_bias_instability: float = math.nan
    source: str = ""
