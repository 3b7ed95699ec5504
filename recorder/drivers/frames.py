"""Parsed samples -> the session file's IMU and magnetometer frames (numpy arrays).

Apart from the parsers (which need no numpy), so that importing a driver stays light.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from imulog.schemas.session import ImuFrames, MagFrames

from .base import ImuSample


def frames_from_samples(
    samples: Sequence[ImuSample], stamp_ns: Sequence[int]
) -> tuple[ImuFrames, MagFrames]:
    """The IMU and magnetometer frames of ``samples`` stamped ``stamp_ns`` (ns, one per sample).

    IMU frames: the samples with a specific force (angular rate NaN where a sample lacks it);
    magnetometer frames: those with a magnetic field. ``log_ns`` is each sample's ``host_ns``.
    """
    imu = [(s, t) for s, t in zip(samples, stamp_ns, strict=True) if s.specific_force is not None]
    mag = [(s, t) for s, t in zip(samples, stamp_ns, strict=True) if s.magnetic_field is not None]
    no_rate = (math.nan,) * 3
    return (
        ImuFrames(
            np.array([t for _, t in imu], dtype=np.int64),
            np.array([s.specific_force for s, _ in imu], dtype=np.float64).reshape(-1, 3),
            np.array(
                [no_rate if s.angular_rate is None else s.angular_rate for s, _ in imu],
                dtype=np.float64,
            ).reshape(-1, 3),
            np.array([s.host_ns for s, _ in imu], dtype=np.int64),
        ),
        MagFrames(
            np.array([t for _, t in mag], dtype=np.int64),
            np.array([s.magnetic_field for s, _ in mag], dtype=np.float64).reshape(-1, 3),
            np.array([s.host_ns for s, _ in mag], dtype=np.int64),
        ),
    )
