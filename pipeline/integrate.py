"""Integrate stage: forward acceleration to velocity and distance.

``paper`` (the paper's eq. 6): ``v(t) = int_0^t a dt`` and ``s(t) = int_0^t v dt`` by the
cumulative trapezoid rule, with ``v(0) = s(0) = 0``.

``zupt`` (zero-velocity update, the default): the same integral ``v_raw``, then a drift
``c(t)`` is removed, where ``c = v_raw`` at every static sample (so the velocity is zero there) and
``c`` is linear in time between the last sample of one static interval and the first of the next,
i.e. the velocity error accumulated over a movement between two stops is spread evenly over it. A
constant residual bias ``db`` makes ``v_raw`` drift by ``db t``, which this removes exactly. Before
the first and after the last static interval ``c`` is held constant (nothing is known there). The
distance is the cumulative trapezoid of the corrected velocity.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
from scipy.integrate import cumulative_trapezoid

from imulog.pipeline import columns as cols

PAPER = "paper"
ZUPT = "zupt"
METHODS = (PAPER, ZUPT)


def cumulative(values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Cumulative trapezoid integral of ``values`` (n,) over ``t`` (n,) s, starting at 0."""
    if len(values) == 0:
        return np.zeros(0)
    return cumulative_trapezoid(values, t, initial=0.0)


def zero_velocity_drift(t: np.ndarray, velocity: np.ndarray, zero: np.ndarray) -> np.ndarray:
    """The drift ``c`` (n,) m/s of ``velocity`` (n,) m/s at times ``t`` (n,) s given the samples
    ``zero`` (n,) bool known to be at rest (see the module docstring); zeros when none are."""
    zero = np.asarray(zero, dtype=bool)
    if not zero.any():
        return np.zeros_like(velocity)
    return np.interp(t, t[zero], velocity[zero])


def integrate(
    stamp_ns: np.ndarray,
    acceleration: np.ndarray,
    static: np.ndarray,
    method: str = ZUPT,
) -> pa.Table:
    """Velocity and distance (``integrated`` table).

    ``stamp_ns`` int64 (n,) ns; ``acceleration`` (n,) m/s^2 forward (corrected ``acc_x``);
    ``static`` bool (n,) samples at rest (used by ``zupt`` only); ``method`` ``paper`` or ``zupt``.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    a = np.asarray(acceleration, dtype=np.float64)
    t = (stamp_ns - stamp_ns[0]) / 1e9 if len(stamp_ns) else np.zeros(0)
    v_raw = cumulative(a, t)
    if method == ZUPT:
        zero = np.asarray(static, dtype=bool)
        v = v_raw - zero_velocity_drift(t, v_raw, zero)
        v[zero] = 0.0
    else:
        zero = np.zeros(len(a), dtype=bool)
        v = v_raw
    return cols.INTEGRATED.table({
        cols.STAMP_NS: stamp_ns, cols.TIME_S: t, cols.ACCELERATION: a, cols.VELOCITY: v,
        cols.DISTANCE: cumulative(v, t), cols.ZERO_VELOCITY: zero, cols.VELOCITY_UNCORRECTED: v_raw,
    })  # fmt: skip
