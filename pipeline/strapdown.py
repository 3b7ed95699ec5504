"""Strapdown building blocks: rotations and the IMU increments of each filter epoch.

Frames: the sensor frame ``s`` (as recorded), a local-level navigation frame ``n`` (z up, heading
arbitrary; the Earth's rotation is ignored: 7.3e-5 rad/s is below a low-cost gyro's bias).
``C`` is the attitude ``C_s^n`` (sensor to navigation), updated as ``C <- C Exp(dtheta)``.

The filter of :mod:`imulog.pipeline.ins` runs at one epoch of ``epoch_s`` (many IMU samples); the
samples inside an epoch are pre-integrated here, once and vectorised, in the sensor frame at the
epoch's start (Savage's strapdown algorithm to second order):

- ``dtheta = sum(w_i dt_i) + 1/2 sum(theta_i x w_i dt_i)`` (rotation vector with the coning
  term), ``theta_i`` the rotation accumulated before interval ``i``;
- ``dv = sum(R(theta_i + w_i dt_i / 2) f_i dt_i)`` (velocity increment, rotation and sculling
  to second order);

with ``w_i``, ``f_i`` the means of the two samples that bound interval ``i`` (trapezoid rule).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``[v x]`` (3, 3) of ``v`` (3,): ``skew(a) @ b == cross(a, b)``."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` of two vectors (3,) (``np.cross`` costs ten times as much for one pair)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def exp_so3(phi: np.ndarray) -> np.ndarray:
    """The rotation matrix (3, 3) of the rotation vector ``phi`` (3,) rad (Rodrigues)."""
    x, y, z = float(phi[0]), float(phi[1]), float(phi[2])
    a2 = x * x + y * y + z * z
    if a2 < 1e-16:  # series to second order: exact to rounding there
        s, c = 1.0, 0.5
    else:
        a = math.sqrt(a2)
        s, c = math.sin(a) / a, (1.0 - math.cos(a)) / a2
    return np.array(
        [
            [1.0 - c * (y * y + z * z), c * x * y - s * z, c * x * z + s * y],
            [c * x * y + s * z, 1.0 - c * (x * x + z * z), c * y * z - s * x],
            [c * x * z - s * y, c * y * z + s * x, 1.0 - c * (x * x + y * y)],
        ]
    )


def rotate(rotvec: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Each row of ``vectors`` (m, 3) turned by the rotation vector in the same row of ``rotvec``
    (m, 3) rad (Rodrigues, vectorised)."""
    a2 = np.einsum("ij,ij->i", rotvec, rotvec)
    small = a2 < 1e-16
    a = np.sqrt(np.where(small, 1.0, a2))
    s = np.where(small, 1.0 - a2 / 6.0, np.sin(a) / a)[:, None]
    c = np.where(small, 0.5 - a2 / 24.0, (1.0 - np.cos(a)) / np.where(small, 1.0, a2))[:, None]
    cross = np.cross(rotvec, vectors)
    return vectors + s * cross + c * np.cross(rotvec, cross)


def epoch_edges(n: int, samples_per_epoch: int) -> np.ndarray:
    """Sample indices ``e`` (K + 1,) of the epoch boundaries: epoch ``k`` spans samples
    ``e[k] .. e[k + 1]`` (both ends included: the intervals between them). The last epoch takes
    what is left (at least half an epoch; a shorter rest joins the one before)."""
    if n < 2:
        raise ValueError(f"need at least two samples, got {n}")
    step = max(int(samples_per_epoch), 1)
    edges = np.arange(0, n - 1, step)
    if len(edges) > 1 and (n - 1) - edges[-1] < step / 2:
        edges = edges[:-1]
    return np.append(edges, n - 1)


@dataclass
class Increments:
    """The pre-integrated IMU of each epoch (K epochs), in the sensor frame at the epoch's start:
    ``dtheta`` (K, 3) rad, ``dv`` (K, 3) m/s, ``duration`` (K,) s, the epoch's mean angular rate
    ``mean_rate`` (K, 3) rad/s (the zero-rate update's measurement), and ``dv_by_rate_bias``
    (K, 3) m s: ``F = sum(tau_i f_i dt_i)`` (``tau_i`` the time since the epoch's start), so
    that a gyro bias ``db`` (rad/s) more than the one removed before pre-integrating changes the
    velocity increment by ``F x db`` (to first order; the rotation increment by ``-db T``)."""

    dtheta: np.ndarray
    dv: np.ndarray
    duration: np.ndarray
    mean_rate: np.ndarray
    dv_by_rate_bias: np.ndarray


#: Epochs pre-integrated at once (bounds the memory of the per-sample temporaries).
BLOCK_EPOCHS = 2048


def preintegrate(
    t_s: np.ndarray,
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    edges: np.ndarray,
    rate_bias: np.ndarray | None = None,
) -> Increments:
    """The :class:`Increments` of the epochs ``edges`` (from :func:`epoch_edges`) of samples at
    ``t_s`` (n,) s: ``specific_force`` (n, 3) m/s^2 and ``angular_rate`` (n, 3) rad/s, sensor
    frame, less ``rate_bias`` (3,) rad/s (see the module docstring for the formulas). Done
    :data:`BLOCK_EPOCHS` at a time."""
    bias = np.zeros(3) if rate_bias is None else np.asarray(rate_bias, dtype=np.float64)
    parts = [
        _preintegrate_block(
            t_s, specific_force, angular_rate, edges[j : j + BLOCK_EPOCHS + 1], bias
        )
        for j in range(0, len(edges) - 1, BLOCK_EPOCHS)
    ]
    return Increments(
        *(
            np.concatenate(field)
            for field in zip(
                *((p.dtheta, p.dv, p.duration, p.mean_rate, p.dv_by_rate_bias) for p in parts),
                strict=True,
            )
        )
    )


def _preintegrate_block(
    t_s: np.ndarray,
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    edges: np.ndarray,
    bias: np.ndarray,
) -> Increments:
    lo, hi = int(edges[0]), int(edges[-1])
    t = np.asarray(t_s[lo : hi + 1], dtype=np.float64)
    f = np.asarray(specific_force[lo : hi + 1], dtype=np.float64)
    w = np.asarray(angular_rate[lo : hi + 1], dtype=np.float64) - bias
    dt = np.diff(t)
    wd = 0.5 * (w[:-1] + w[1:]) * dt[:, None]  # rotation of each interval
    fd = 0.5 * (f[:-1] + f[1:]) * dt[:, None]  # velocity increment of each
    starts = edges[:-1] - lo
    epoch_of = np.repeat(np.arange(len(starts)), np.diff(edges))
    cum = np.cumsum(wd, axis=0)
    before = cum - wd  # rotation accumulated up to each interval, from the block's start
    before -= np.concatenate([np.zeros((1, 3)), cum[starts[1:] - 1]])[epoch_of]
    coning = 0.5 * np.cross(before, wd)
    dtheta = np.add.reduceat(wd + coning, starts, axis=0)
    dv = np.add.reduceat(rotate(before + 0.5 * wd, fd), starts, axis=0)
    duration = np.add.reduceat(dt, starts)
    mean_rate = np.add.reduceat(w[:-1], starts, axis=0) / np.diff(edges)[:, None]
    elapsed = np.cumsum(dt) - dt - np.concatenate(([0.0], np.cumsum(dt)[starts[1:] - 1]))[epoch_of]
    by_bias = np.add.reduceat((elapsed + 0.5 * dt)[:, None] * fd, starts, axis=0)
    return Increments(dtheta, dv, duration, mean_rate, by_bias)
