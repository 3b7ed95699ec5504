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

A drive that does not start at rest (recording began on the move) can start from a known speed
``v0`` (a speed reference at the first sample): then ``v_raw(t) = v0 + int_0^t a dt``, and for
``zupt`` the first sample is one more anchor with ``c = 0`` (its velocity is known), so the drift
before the first static interval is spread linearly from it instead of held constant.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from imulog.pipeline import columns as cols
from imulog.pipeline.params import PAPER, ZUPT


def trapezoid_steps(values: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """The trapezoid rule's increments (n-1,) over ``values`` (n,): each interval ``dt`` (n-1,)
    times the mean of the values at its ends (in the unit of ``values`` times that of ``dt``).
    One step for the batch (:func:`cumulative`) and the live view, which carries it on."""
    return dt * (values[1:] + values[:-1]) / 2.0


def cumulative(values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Cumulative trapezoid integral of ``values`` (n,) over ``t`` (n,) s, starting at 0 (the
    paper's eq. 6; the same sums as ``scipy.integrate.cumulative_trapezoid(..., initial=0)``)."""
    if len(values) == 0:
        return np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(trapezoid_steps(values, np.diff(t)))])


def zero_velocity_drift(
    t: np.ndarray, velocity: np.ndarray, zero: np.ndarray, known_start: bool = False
) -> np.ndarray:
    """The drift ``c`` (n,) m/s of ``velocity`` (n,) m/s at times ``t`` (n,) s given the samples
    ``zero`` (n,) bool known to be at rest (see the module docstring); zeros when none are.
    ``known_start``: the first sample's velocity is known (``c = 0`` there)."""
    zero = np.asarray(zero, dtype=bool)
    if not zero.any():
        return np.zeros_like(velocity)
    anchor_t, anchor_c = t[zero], velocity[zero]
    if known_start and not zero[0]:
        anchor_t = np.concatenate(([t[0]], anchor_t))
        anchor_c = np.concatenate(([0.0], anchor_c))
    return np.interp(t, anchor_t, anchor_c)


def zupt_velocity(
    t: np.ndarray,
    acceleration: np.ndarray,
    static: np.ndarray,
    initial_velocity: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``zupt`` velocity (n,) m/s and the plain integral it corrects (n,) m/s of the forward
    ``acceleration`` (n,) m/s^2 at times ``t`` (n,) s, zero at the ``static`` (n,) samples (see
    the module docstring); ``initial_velocity`` (m/s) as for :func:`integrate`."""
    known = initial_velocity is not None
    v_raw = cumulative(np.asarray(acceleration, dtype=np.float64), t) + (
        float(initial_velocity) if known else 0.0  # type: ignore[arg-type]
    )
    zero = np.asarray(static, dtype=bool)
    v = v_raw - zero_velocity_drift(t, v_raw, zero, known)
    v[zero] = 0.0
    return v, v_raw


def integrate(
    stamp_ns: np.ndarray,
    acceleration: np.ndarray,
    static: np.ndarray,
    method: str = ZUPT,
    initial_velocity: float | None = None,
) -> pa.Table:
    """Velocity and distance (``integrated`` table).

    ``stamp_ns`` int64 (n,) ns; ``acceleration`` (n,) m/s^2 forward (corrected ``acc_x``);
    ``static`` bool (n,) samples at rest (used by ``zupt`` only); ``method`` ``paper`` or ``zupt``;
    ``initial_velocity`` (m/s): the known velocity at the first sample (``None``: 0, assumed).
    """
    if method not in (PAPER, ZUPT):
        raise ValueError(f"method must be {PAPER!r} or {ZUPT!r}, got {method!r}")
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    a = np.asarray(acceleration, dtype=np.float64)
    t = (stamp_ns - stamp_ns[0]) / 1e9 if len(stamp_ns) else np.zeros(0)
    if method == ZUPT:
        zero = np.asarray(static, dtype=bool)
        v, v_raw = zupt_velocity(t, a, zero, initial_velocity)
    else:
        zero = np.zeros(len(a), dtype=bool)
        v = v_raw = cumulative(a, t) + (initial_velocity or 0.0)
    unknown = np.full(len(a), np.nan)  # the trapezoid methods give no uncertainty, no road
    return cols.INTEGRATED.table(
        {
            cols.STAMP_NS: stamp_ns,
            cols.TIME_S: t,
            cols.ACCELERATION: a,
            cols.VELOCITY: v,
            cols.DISTANCE: cumulative(v, t),
            cols.ZERO_VELOCITY: zero,
            cols.VELOCITY_UNCORRECTED: v_raw,
            cols.VELOCITY_STD: unknown,
            cols.DISTANCE_STD: unknown,
            cols.ROAD_PITCH: unknown,
        }
    )
