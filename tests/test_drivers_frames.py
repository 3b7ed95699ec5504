"""``frames_from_samples``: parsed samples -> the file's IMU and magnetometer frames."""

from __future__ import annotations

import numpy as np

from imulog.recorder.drivers import ImuSample
from imulog.recorder.drivers.frames import frames_from_samples


def test_frames_from_samples() -> None:
    """A sample without specific force is no IMU frame, one without angular rate has NaN there;
    the magnetometer frames are the samples with a field; log times are the receive times."""
    samples = [
        ImuSample(10, (0.0, 0.0, 9.8), (0.1, 0.2, 0.3), (1e-5, 2e-5, 3e-5)),
        ImuSample(20, None, None, (4e-5, 5e-5, 6e-5)),
        ImuSample(30, (1.0, 2.0, 3.0), None, None),
    ]
    imu, mag = frames_from_samples(samples, [100, 200, 300])
    np.testing.assert_array_equal(imu.stamp_ns, [100, 300])
    np.testing.assert_array_equal(imu.log_ns, [10, 30])
    np.testing.assert_array_equal(imu.specific_force, [[0.0, 0.0, 9.8], [1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(imu.angular_rate, [[0.1, 0.2, 0.3], [np.nan] * 3])
    np.testing.assert_array_equal(mag.stamp_ns, [100, 200])
    np.testing.assert_array_equal(mag.log_ns, [10, 20])
    np.testing.assert_array_equal(mag.magnetic_field, [[1e-5, 2e-5, 3e-5], [4e-5, 5e-5, 6e-5]])


def test_no_samples_no_frames() -> None:
    imu, mag = frames_from_samples([], [])
    assert (len(imu), len(mag)) == (0, 0)
    assert imu.specific_force.shape == (0, 3) and mag.magnetic_field.shape == (0, 3)
