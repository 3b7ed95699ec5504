"""Mounting alignment (pipeline/alignment.py) against a simulated drive with a known mount."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imulog.pipeline.alignment import (
    PRINCIPAL_DIRECTION,
    SPEED_REFERENCE,
    angle_deg,
    estimate_alignment,
    euler_zyx_deg,
    rotation_from_axes,
)

G = 9.81
RATE = 100.0


def simulated_drive(mount: np.ndarray, seed: int = 0):
    """Stop, accelerate, cruise with a turn, brake, stop; twice. Returns stamps, sensor specific
    force and rate, the static mask, and OBD-like speed readings (integer km/h, 2.5 Hz)."""
    rng = np.random.default_rng(seed)
    phases = [(10, 0.0, 0.0), (8, 1.2, 0.0), (10, 0.0, 0.1), (8, -1.2, 0.0), (10, 0.0, 0.0)] * 2
    a = np.concatenate([np.full(int(d * RATE), acc) for d, acc, _ in phases])
    yaw = np.concatenate([np.full(int(d * RATE), r) for d, _, r in phases])
    static = np.concatenate(
        [
            np.full(int(d * RATE), acc == 0 and r == 0 and k % 5 in (0, 4))
            for k, (d, acc, r) in enumerate(phases)
        ]
    )
    n = len(a)
    t = np.arange(n) / RATE
    v = np.cumsum(a) / RATE
    f_vehicle = np.column_stack([a, yaw * v, np.full(n, G)])  # centripetal acceleration to the left
    w_vehicle = np.column_stack([np.zeros(n), np.zeros(n), yaw])
    f = f_vehicle @ mount + rng.normal(0, 0.1, (n, 3))  # mount: vehicle from sensor, f_s = R^T f_v
    w = w_vehicle @ mount + rng.normal(0, 0.002, (n, 3))
    stamp = (t * 1e9).astype(np.int64)
    ts = np.arange(0, t[-1], 0.4)
    speed = np.round(np.interp(ts, t, v) * 3.6) / 3.6
    return stamp, f, w, static, (ts * 1e9).astype(np.int64), speed


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_recovers_a_known_mount(seed: int) -> None:
    mount = Rotation.random(random_state=seed).as_matrix()
    stamp, f, w, static, ts, speed = simulated_drive(mount, seed)
    a = estimate_alignment(stamp, f, w, static, ts, speed, "obd")
    assert a.method == SPEED_REFERENCE
    np.testing.assert_allclose(a.up, mount[2], atol=2e-3)
    assert angle_deg(a.forward, mount[0]) < 1.0
    assert np.allclose(a.rotation @ a.rotation.T, np.eye(3))
    b = estimate_alignment(stamp, f, w, static)
    assert b.method == PRINCIPAL_DIRECTION
    assert angle_deg(b.forward, mount[0]) < 2.0  # the sense comes out right without a reference


def test_euler_angles() -> None:
    R = Rotation.from_euler("ZYX", [30, -10, 5], degrees=True).as_matrix()
    roll, pitch, yaw = euler_zyx_deg(R)
    assert (roll, pitch, yaw) == pytest.approx((5, -10, 30))
    np.testing.assert_allclose(rotation_from_axes(R[0], R[2]), R, atol=1e-12)
