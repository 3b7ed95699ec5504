"""Multi-position calibration (pipeline/multiposition.py, Tedaldi et al. ICRA 2014) against
simulated poses of a sensor with known bias, scale and misalignment."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imulog.pipeline.multiposition import (
    MultipositionParams,
    apply_model,
    calibrate_multiposition,
    fit_poses,
    misalignment_matrix,
)

G = 9.80
BIAS = np.array([0.3, -0.2, 0.5])
SCALE = np.array([1.02, 0.97, 1.01])
ALPHA = np.array([0.01, -0.02, 0.015])  # (a_yz, a_zy, a_zx) rad
#: T of Tedaldi et al. eq. 8, [[1, -a_yz, a_zy], [0, 1, -a_zx], [0, 0, 1]], written out by hand
#: from ALPHA (not built by the code under test).
T_TRUE = np.array([[1.0, -0.01, -0.02], [0.0, 1.0, -0.015], [0.0, 0.0, 1.0]])


def raw_of(true: np.ndarray) -> np.ndarray:
    """The raw reading (n, 3) of a true specific force (n, 3): a = T K (f - b), so
    f = (T K)^-1 a + b, with K = diag(SCALE) multiplying T's columns."""
    TK = T_TRUE @ np.diag(SCALE)
    return true @ np.linalg.inv(TK).T + BIAS


def test_misalignment_matrix_is_eq_8() -> None:
    np.testing.assert_array_equal(misalignment_matrix(ALPHA), T_TRUE)


def test_model_of_a_hand_computed_reading() -> None:
    """``apply_model`` on one reading worked out by hand: f - b = (1, 2, 3) + b; K (f - b) =
    (1.02, 1.94, 3.03); T times that: x = 1.02 - 0.01 * 1.94 + (-0.02) * 3.03 = 0.94,
    y = 1.94 - 0.015 * 3.03 = 1.89455, z = 3.03."""
    got = apply_model(np.array([[1.3, 1.8, 3.5]]), BIAS, SCALE, ALPHA)
    np.testing.assert_allclose(got, [[0.94, 1.89455, 3.03]], rtol=0, atol=1e-12)


def test_fit_recovers_parameters() -> None:
    up = Rotation.random(30, random_state=4).apply([0, 0, G])
    bias, scale, alpha, residual = fit_poses(raw_of(up), G)
    np.testing.assert_allclose(bias, BIAS, atol=1e-6)
    np.testing.assert_allclose(scale, SCALE, atol=1e-6)
    np.testing.assert_allclose(alpha, ALPHA, atol=1e-6)
    assert np.abs(residual).max() < 1e-8
    np.testing.assert_allclose(
        np.linalg.norm(apply_model(raw_of(up), bias, scale, alpha), axis=1), G
    )


def test_calibrate_finds_the_poses_itself() -> None:
    rng = np.random.default_rng(5)
    rate, poses = 100, 25
    up = Rotation.random(poses, random_state=6).apply([0, 0, G])
    parts_f, parts_w = [], []
    for k in range(poses):
        hold = int((4 + 3 * rng.random()) * rate)
        parts_f.append(
            np.repeat(raw_of(up[k : k + 1]), hold, axis=0) + rng.normal(0, 0.02, (hold, 3))
        )
        parts_w.append(rng.normal(0, 0.002, (hold, 3)))
        move = 3 * rate
        parts_f.append(raw_of(up[k : k + 1]) + rng.normal(0, 2.0, (move, 3)))
        parts_w.append(rng.normal(0, 1.0, (move, 3)))
    f, w = np.vstack(parts_f), np.vstack(parts_w)
    stamp = (np.arange(len(f)) * 1e9 / rate).astype(np.int64)
    result = calibrate_multiposition(stamp, f, w, G, MultipositionParams())
    assert result.intervals.num_rows == poses
    np.testing.assert_allclose(result.bias, BIAS, atol=0.01)
    np.testing.assert_allclose(result.scale, SCALE, atol=1e-3)
    np.testing.assert_allclose(result.alpha, ALPHA, atol=1e-3)
    assert result.rms_after < 0.01 < result.rms_before
    cal = result.calibration("sim")
    # the Calibration's model out = M a + b reproduces the raw readings
    np.testing.assert_allclose(up @ cal.matrix.T + cal.matrix_bias, raw_of(up), atol=0.01)


def test_too_few_poses() -> None:
    with pytest.raises(ValueError, match="at least 9"):
        fit_poses(np.ones((5, 3)), G)
