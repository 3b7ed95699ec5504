"""Integrate stage, ``ins`` method: an IMU-only strapdown error-state Kalman filter with a
Rauch-Tung-Striebel smoother over the whole drive, for a car.

Nominal state (closed loop: each correction is put into it and the error state reset): velocity
``v`` (navigation frame, z up, m/s), attitude ``C = C_s^n``, accelerometer bias ``b_a`` (m/s^2)
and gyro bias ``b_g`` (rad/s) in the sensor frame, mounting ``M = C_s^v`` (sensor to vehicle: x
forward, y left, z up), road pitch ``r`` (rad) and along-track distance ``s`` (m).

Error state (16): ``dv`` (3), ``phi`` (3; ``C = (I + [phi x]) C_hat``), ``db_a`` (3), ``db_g``
(3), mount pitch and yaw ``dmu`` (2; ``M = (I + [(0, dmu) x]) M_hat``, vehicle frame), ``dr``,
``ds``. Over one epoch of duration ``T`` with velocity increment ``dV = C dv_body``
(:mod:`imulog.pipeline.strapdown`)::

    dv  <- dv - [dV x] phi - C T db_a + 1/2 T [dV x] C db_g
    phi <- phi - C T db_g
    ds  <- ds + T (d forward speed) at the middle of the epoch

and the biases, mount and road pitch are random walks (the road's rate from
:func:`imulog.pipeline.ins_setup.road_pitch_rate`). White noise of the accelerometer and gyro
(:class:`~imulog.pipeline.ins_setup.NoiseLevels`) drives velocity, attitude and distance.

Measurements at the end of each epoch, all in one update (Joseph form):

- at a stop: zero velocity (``v = 0``, sigma ``zupt_sigma``) and zero angular rate (the epoch's
  mean gyro reading equals ``b_g``). A stop whose first zero-velocity innovation is too large
  (normalised squared innovation over ``zupt_gate`` while the predicted speed is over
  ``zupt_gate_speed``) is refused as a whole: an IMU-only test against false stops;
- while moving, the non-holonomic constraint: no sideways and no vertical velocity in the vehicle
  frame (sigma ``nhc_sigma``; sideways also ``yaw rate * nhc_lever_m``, the sensor is not on the
  rear axle). In a turn the sideways acceleration is speed times yaw rate: this is what makes the
  speed, the biases and the mount observable between stops;
- the vehicle's pitch (elevation of its x axis) equals the road pitch within
  ``body_pitch_sigma_deg`` (``road_state``).

The smoother runs backwards over the stored filter results: ``A_k = P_k Phi_k^T P_{k+1|k}^-1``,
``e_k = A_k (e_{k+1} + dx_{k+1})`` with ``dx`` the corrections made at each epoch, and
``P_k^s = P_k + A_k (P_{k+1}^s - P_{k+1|k}) A_k^T``. The distance is in the state, so its
standard deviation is the smoothed one; the standard deviation of a segment's distance
``s_b - s_a`` uses the smoothed cross-covariance ``Cov(x_a, x_b) = A_a ... A_{b-1} P_b^s``.

The per-sample outputs are the epoch values with the sample-rate detail of the forward
acceleration ``m . (f - b_a) - g sin(pitch)`` put back between them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from imulog.pipeline.ins_setup import (
    CoarseAlignment,
    NoiseLevels,
    body_pitch_gain,
    coarse_alignment,
    noise_levels,
    nose_up_angle,
    road_pitch_rate,
)
from imulog.pipeline.integrate import cumulative, zero_velocity_drift
from imulog.pipeline.noise_model import NoiseModel
from imulog.pipeline.params import InsParams
from imulog.pipeline.rts import Smoothed, smooth
from imulog.pipeline.static import moving_mean, runs, sample_rate
from imulog.pipeline.strapdown import (
    Increments,
    cross,
    epoch_edges,
    exp_so3,
    preintegrate,
    rotate,
    skew,
)

# error-state layout
V, PHI, BA, BG, MU, RD, S, GS = (
    slice(0, 3),
    slice(3, 6),
    slice(6, 9),
    slice(9, 12),
    slice(12, 14),
    14,
    15,
    16,
)
N_STATE = 17
_I3, _I17 = np.eye(3), np.eye(N_STATE)
_DIAG = np.arange(N_STATE)
#: The car's acceleration for its body pitch: the specific force along it over this long (s).
BODY_FORCE_WINDOW_S = 0.1
#: The largest body pitch per m/s^2 of acceleration believed (deg; cars: about 0.3-1).
BODY_PITCH_LIMIT_DEG = 2.0
#: Random walk of the gyro's scale factor (1/sqrt(s)): constant over a drive, but not exactly.
GYRO_SCALE_RW = 1e-6
#: The constraints' sigmas hold for one update per this interval (s); at other epoch lengths
#: their variance scales with it, so that the information per second does not depend on the
#: epoch (their errors are not white: more frequent updates would only count them more often).
CONSTRAINT_INTERVAL_S = 0.2
#: Starting speed uncertainty (m/s) of a drive that starts on the move at an unknown speed.
UNKNOWN_SPEED_SIGMA = 10.0
#: Starting tilt uncertainty (deg) when levelled from the whole drive's mean specific force.
DRIVE_MEAN_TILT_SIGMA_DEG = 2.0
_EZ = np.array([0.0, 0.0, 1.0])


@dataclass
class InsStart:
    """Where the filter starts: attitude ``C`` (3, 3) sensor to navigation, mounting ``mount``
    (3, 3) sensor to vehicle, gyro bias (3,) rad/s, forward speed (m/s) and its standard
    deviation, tilt standard deviation (rad), whether a calibration was applied."""

    attitude: np.ndarray
    mount: np.ndarray
    gyro_bias: np.ndarray
    speed: float = 0.0
    speed_sigma: float = 0.01
    tilt_sigma: float = math.radians(1.0)
    calibrated: bool = False


@dataclass
class Segment:
    """A drive between two stops (or before the first / after the last): sample indices
    ``[start, end]`` and the smoothed distance over it with its standard deviation (m)."""

    start: int
    end: int
    distance: float
    distance_std: float


@dataclass
class InsResult:
    """The smoothed estimate. Per sample (n,): ``velocity`` forward m/s, ``velocity_std`` m/s,
    ``acceleration`` forward m/s^2 (gravity removed), ``distance`` m (cumulative trapezoid of
    ``velocity``), ``distance_std`` m, ``road_pitch`` rad, ``zero_velocity`` bool (inside an
    accepted stop). Estimates: ``mount`` (3, 3), accelerometer and gyro biases (3,) and the
    gyro's scale factor about the car's vertical, with their standard deviations (time means
    over the drive), the stops accepted and refused (sample
    index ranges ``[start, end)``), the ``segments`` between stops, and counts of updates."""

    velocity: np.ndarray
    velocity_std: np.ndarray
    acceleration: np.ndarray
    distance: np.ndarray
    distance_std: np.ndarray
    road_pitch: np.ndarray
    zero_velocity: np.ndarray
    mount: np.ndarray
    acc_bias: np.ndarray
    acc_bias_std: np.ndarray
    gyro_bias: np.ndarray
    gyro_bias_std: np.ndarray
    gyro_scale_factor: float
    gyro_scale_factor_std: float
    stops: list[tuple[int, int]]
    refused: list[tuple[int, int]]
    segments: list[Segment] = field(default_factory=list)
    updates: dict[str, int] = field(default_factory=dict)
    noise: NoiseLevels | None = None
    alignment: CoarseAlignment | None = None
    body_pitch_gain: float = math.nan


def run_ins(
    stamp_ns: np.ndarray,
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    static: np.ndarray,
    g: float,
    params: InsParams = InsParams(),  # noqa: B008 - frozen dataclass
    noise: NoiseModel | None = None,
    starts_at_rest: bool | None = None,
    initial_speed: float | None = None,
    initial_speed_sigma: float = 0.5,
    calibrated: bool = False,
) -> InsResult:
    """The ``ins`` estimate of one drive (see the module docstring).

    ``stamp_ns`` (n,) int64 ns; ``specific_force`` (n, 3) m/s^2 in the sensor frame (calibrated
    when ``calibrated``) and ``angular_rate`` (n, 3) rad/s, raw; ``static`` (n,) bool: the
    candidate stops (the detector's, after any reference veto); ``g`` local gravity (m/s^2);
    ``noise``: the sensor's noise model (``None``: measured from the drive); ``starts_at_rest``:
    the drive starts in its first stop (``None``: when its first sample is static);
    ``initial_speed`` (m/s): the forward speed at the first sample of a drive that starts on the
    move, known within ``initial_speed_sigma`` (``None``: at rest, or nothing is known).

    Raises:
        ValueError: fewer than two samples, or too little straight driving to find forward.
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    f = np.asarray(specific_force, dtype=np.float64)
    w = np.asarray(angular_rate, dtype=np.float64)
    static = np.asarray(static, dtype=bool)
    n = len(stamp_ns)
    t = (stamp_ns - stamp_ns[0]) / 1e9
    rate = sample_rate(stamp_ns)
    edges = epoch_edges(n, round(params.epoch_s * rate))
    counted = np.concatenate(([0], np.cumsum(static)))
    static_epoch = counted[edges[1:] + 1] - counted[edges[:-1]] == np.diff(edges) + 1
    at_rest = bool(static[0]) if starts_at_rest is None else bool(starts_at_rest)
    levels = noise_levels(f, w, static, rate, noise, params.acc_bias_rw, params.gyro_bias_rw)
    coarse = coarse_alignment(stamp_ns, f, w, static, rate, at_rest)
    inc = preintegrate(t, f, w, edges, coarse.gyro_bias)  # the mean rate too: bias removed
    moving_start = initial_speed is not None or not at_rest
    start = InsStart(
        attitude=coarse.mount.copy(),  # the navigation frame: level, heading the car's at t0
        mount=coarse.mount,
        gyro_bias=coarse.gyro_bias,
        speed=float(initial_speed or 0.0),
        speed_sigma=(initial_speed_sigma if initial_speed is not None else UNKNOWN_SPEED_SIGMA)
        if moving_start
        else params.zupt_sigma,
        tilt_sigma=math.radians(params.tilt_sigma0_deg if at_rest else DRIVE_MEAN_TILT_SIGMA_DEG),
        calibrated=calibrated,
    )
    noise_q = ProcessNoise(levels.accelerometer**2, levels.gyroscope**2, _walks(levels, params))
    moving = ~static_epoch
    angle = nose_up_angle(inc.dtheta @ start.mount[1], inc.duration, moving)
    force = (inc.dv @ start.mount[0]) / inc.duration
    mid_angle = angle - 0.5 * np.where(moving, -inc.dtheta @ start.mount[1], 0.0)  # mid-epoch
    body_gain = body_pitch_gain(
        mid_angle,
        force,
        moving,
        inc.duration,
        params.road_window_s,
        math.radians(BODY_PITCH_LIMIT_DEG),
    )
    road_angle = angle - body_gain * (force - g * angle)  # what the body's pitch does not explain
    q_road = road_pitch_rate(
        road_angle,
        inc.duration,
        moving,
        levels.gyroscope,
        params.road_window_s,
        params.road_threshold,
        params.road_rate_floor,
    )
    window = max(int(round(BODY_FORCE_WINDOW_S * rate)), 1)
    boundary_force = moving_mean(f @ start.mount[0], window)[edges[1:]]  # along the car, (K,)
    rec = _filter(inc, static_epoch, g, noise_q, start, params, q_road, body_gain, boundary_force)

    def transitions(lo: int, hi: int) -> tuple[np.ndarray, np.ndarray]:
        e = slice(lo, hi)
        yaw = np.einsum("kj,kj->k", inc.dtheta[e], rec.M[e, 2])
        before = slice(lo - 1, hi - 1) if lo else slice(0, hi - 1)  # the rows the filter used
        h0 = forward_speed_jacobians(rec.v_pred[before], rec.C_pred[before], rec.M[before])
        if not lo:
            h0 = np.vstack([forward_speed_jacobians(rec.v[:1], rec.C[:1], rec.M[:1]), h0])
        return propagation(
            rec.C[e],
            rec.C_pred[e],
            rec.v[e],
            rec.v_pred[e],
            rec.dvn[e],
            inc.dv_by_rate_bias[e],
            yaw,
            rec.M[e],
            inc.duration[e],
            noise_q,
            q_road[e],
            h0,
        )

    spans = [(int(a), int(b)) for a, b in zip(*runs(~rec.zupt), strict=True)]
    smoothed = smooth(
        lambda k: rec.P[k],
        transitions,
        rec.dx,
        forward_speed_jacobians(rec.v, rec.C, rec.M),
        spans,
        S,
    )
    result = _per_sample(t, f, edges, g, rec, smoothed, spans)
    result.noise, result.alignment, result.body_pitch_gain = levels, coarse, body_gain
    return result


def _walks(levels: NoiseLevels, p: InsParams) -> np.ndarray:
    walks = np.zeros(N_STATE)
    walks[BA] = levels.accelerometer_bias_rw**2
    walks[BG] = levels.gyroscope_bias_rw**2
    walks[MU] = p.mount_rw**2
    walks[GS] = GYRO_SCALE_RW**2
    return walks


def _apply(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A_k @ x_k`` for each row: ``A`` (n, 3, 3), ``x`` (n, 3) -> (n, 3)."""
    return (A @ x[:, :, None])[:, :, 0]


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a_k x b_k`` for rows (n, 3) (``np.cross`` costs several times more on small arrays)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def forward_speed_jacobians(v: np.ndarray, C: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Rows (n, 17): the derivative of the forward speed ``(C m) . v`` by the error state for
    each row of ``v`` (n, 3), ``C``, ``M`` (n, 3, 3)."""
    fwd = _apply(C, M[:, 0])
    vv = _apply(M, _apply(C.transpose(0, 2, 1), v))
    h = np.zeros((len(v), N_STATE))
    h[:, V] = fwd
    h[:, PHI] = _cross_rows(fwd, v)  # d/dphi of ((I + [phi x]) C m) . v
    h[:, 12] = vv[:, 2]
    h[:, 13] = -vv[:, 1]
    return h


def _batch_exp(rotvecs: np.ndarray) -> np.ndarray:
    """Rotation matrices (m, 3, 3) of rotation vectors (m, 3)."""
    eye = np.broadcast_to(np.eye(3), (len(rotvecs), 3, 3))
    return np.stack([rotate(rotvecs, eye[:, :, j]) for j in range(3)], axis=-1)


def _per_sample(
    t: np.ndarray,
    f: np.ndarray,
    edges: np.ndarray,
    g: float,
    rec: FilterRecord,
    sm: Smoothed,
    spans: list[tuple[int, int]],
) -> InsResult:
    """The smoothed epoch values as per-sample outputs (see the module docstring)."""
    K = len(rec.zupt)
    err = sm.err
    vs = rec.v + err[:, V]
    zeros = np.zeros(K + 1)
    mount = np.einsum("kij,kjl->kil", _batch_exp(np.column_stack([zeros, err[:, MU]])), rec.M)
    fwd_n = rotate(err[:, PHI], np.einsum("kij,kj->ki", rec.C, mount[:, 0]))
    speed = np.einsum("ki,ki->k", fwd_n, vs)
    pitch = np.arcsin(np.clip(fwd_n[:, 2], -1.0, 1.0))
    ba, bg = rec.ba + err[:, BA], rec.bg + err[:, BG]
    n = len(t)
    epoch_of = np.clip(np.searchsorted(edges, np.arange(n), side="right") - 1, 0, K - 1)
    te = t[edges]
    fwd = mount[:, 0]  # the forward axis in sensor axes per epoch
    acc = -g * np.sin(np.interp(t, te, pitch)) - np.einsum("kj,kj->k", ba, fwd)[epoch_of]
    for j in range(3):  # one axis at a time: no (n, 3) temporaries
        acc += f[:, j] * fwd[epoch_of, j]
    raw = cumulative(acc, t)
    anchors = np.zeros(n, dtype=bool)
    anchors[edges] = True  # the smoothed speed at each epoch boundary, the detail in between
    velocity = raw - zero_velocity_drift(t, raw - np.interp(t, te, speed), anchors)
    zero = np.zeros(n, dtype=bool)
    stops: list[tuple[int, int]] = []
    refused: list[tuple[int, int]] = []
    for sid, (a, b) in enumerate(zip(*runs(rec.stop_id >= 0), strict=True)):
        span = (int(edges[a]), int(edges[b]) + 1)
        (refused if sid in rec.refused else stops).append(span)
    for a, b in zip(*runs(rec.zupt), strict=True):
        zero[edges[a] : edges[b] + 1] = True
    velocity[zero] = 0.0
    distance = cumulative(velocity, t)
    segments = []
    for (a, b), v in zip(spans, sm.span_var, strict=True):
        ia, ib = int(edges[a]), int(edges[b])
        segments.append(Segment(ia, ib, float(distance[ib] - distance[ia]), math.sqrt(v)))
    counts = {"zero_velocity": int(rec.zupt.sum()), "refused_stops": len(rec.refused)}
    return InsResult(
        velocity=velocity,
        velocity_std=np.sqrt(np.maximum(np.interp(t, te, sm.var_h), 0.0)),
        acceleration=acc,
        distance=distance,
        distance_std=np.sqrt(np.maximum(np.interp(t, te, sm.var[:, S]), 0.0)),
        road_pitch=np.interp(t, te, rec.road + err[:, RD]),
        zero_velocity=zero,
        mount=mount[0],
        acc_bias=ba.mean(axis=0),
        acc_bias_std=np.sqrt(sm.var[:, BA].mean(axis=0)),
        gyro_bias=bg.mean(axis=0),
        gyro_bias_std=np.sqrt(sm.var[:, BG].mean(axis=0)),
        gyro_scale_factor=float(np.mean(rec.ks + err[:, GS])),
        gyro_scale_factor_std=float(np.sqrt(np.mean(sm.var[:, GS]))),
        stops=stops,
        refused=refused,
        segments=segments,
        updates=counts,
    )


def _mount_rotation(dmu: np.ndarray) -> np.ndarray:
    """``I + [(0, dmu) x]`` as a rotation: the mount correction, vehicle frame (rad)."""
    return exp_so3(np.array([0.0, dmu[0], dmu[1]]))


def _initial_covariance(p: InsParams, start: InsStart) -> np.ndarray:
    diag = np.zeros(N_STATE)
    diag[V] = start.speed_sigma**2
    diag[PHI] = (start.tilt_sigma**2, start.tilt_sigma**2, math.radians(1.0) ** 2)
    diag[BA] = (p.acc_bias_sigma0_calibrated if start.calibrated else p.acc_bias_sigma0) ** 2
    diag[BG] = p.gyro_bias_sigma0**2
    diag[MU] = math.radians(p.mount_sigma0_deg) ** 2
    diag[RD] = math.radians(p.body_pitch_sigma_deg) ** 2
    diag[S] = 1e-6
    diag[GS] = p.gyro_scale_sigma0**2
    return np.diag(diag)


def stop_ids(static_epoch: np.ndarray) -> np.ndarray:
    """Index (K,) of the stop (run of static epochs) each epoch belongs to, -1 when moving."""
    ids = np.full(len(static_epoch), -1)
    for k, (a, b) in enumerate(zip(*runs(static_epoch), strict=True)):
        ids[a:b] = k
    return ids


@dataclass
class FilterRecord:
    """What the forward filter leaves for the smoother, per epoch boundary ``k = 0..K``: the
    nominal state after that boundary's update (``v`` (K+1, 3), ``C`` and ``M`` (K+1, 3, 3),
    ``ba``, ``bg`` (K+1, 3), ``road``, ``s``, the gyro's scale factor about the vertical ``ks``
    (K+1,)), the predicted attitude and velocity at the end of each epoch and its velocity
    increment (``C_pred`` (K, 3, 3), ``v_pred``, ``dvn`` (K, 3)), the covariance after the update
    (``P`` (K+1, 17, 17)) and the correction made there (``dx`` (K+1, 17)); per epoch the road-pitch rate ``q_road`` (K,) and whether a zero-velocity update was
    made (``zupt`` (K,)), the stop it belongs to (``stop_id`` (K,), -1 moving) and the stops
    refused (``refused``). The transition of each epoch is computed again from these by
    :func:`propagation` (cheaper in memory than storing it: 2.7 kB per epoch in all, 200 MB
    for a 10-hour drive)."""

    v: np.ndarray
    C: np.ndarray
    M: np.ndarray
    ba: np.ndarray
    bg: np.ndarray
    road: np.ndarray
    s: np.ndarray
    P: np.ndarray
    dx: np.ndarray
    ks: np.ndarray
    C_pred: np.ndarray
    v_pred: np.ndarray
    dvn: np.ndarray
    q_road: np.ndarray
    zupt: np.ndarray
    stop_id: np.ndarray
    refused: list[int] = field(default_factory=list)


@dataclass(frozen=True)
class ProcessNoise:
    """White-noise variances of the filter: accelerometer (m/s^2)^2/Hz, gyro (rad/s)^2/Hz, and
    the random-walk rates of the biases, the mount and the gyro scale factor (per second) as a
    (17,) diagonal."""

    acc: float
    gyro: float
    walks: np.ndarray
    _white: dict[float, np.ndarray] = field(default_factory=dict, compare=False, repr=False)

    def white(self, T: float) -> np.ndarray:
        """A new (17, 17) process noise of one epoch of ``T`` s without the terms that depend
        on the epoch's motion: the random walks, the white noise into velocity, attitude and
        distance (built once per ``T``: the epochs of a drive mostly share one)."""
        base = self._white.get(T)
        if base is None:
            base = np.diag(self.walks * T)
            base[V, V] += self.acc * T * _I3
            base[PHI, PHI] += self.gyro * T * _I3
            base[S, S] = self.acc * T**3 / 3.0
            if len(self._white) < 64:
                self._white[T] = base
        return base.copy()


def predict(
    C: np.ndarray,
    v: np.ndarray,
    ba: np.ndarray,
    dbg: np.ndarray,
    scale: float,
    up: np.ndarray,
    inc: Increments,
    k: int,
    gn: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nominal attitude and velocity at the end of epoch ``k`` from those at its start, and
    the epoch's velocity increment in the navigation frame ``dV`` (m/s). ``dbg``: the gyro bias
    estimate less the one removed before pre-integrating (rad/s); ``scale``: the gyro's scale
    factor about the car's vertical ``up`` (sensor axes): the rate about it reads ``1 + scale``
    times the true one."""
    T = float(inc.duration[k])
    dth = inc.dtheta[k]
    rate_error = dbg + (scale * float(dth @ up) / T) * up
    dvn = C @ (inc.dv[k] + cross(inc.dv_by_rate_bias[k], rate_error) - ba * T)
    return C @ exp_so3(dth - rate_error * T), v + dvn + gn * T, dvn


def _skews(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices (n, 3, 3) of the rows of ``v`` (n, 3)."""
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return out


def propagation_one(
    C0: np.ndarray,
    C1: np.ndarray,
    v0: np.ndarray,
    v1: np.ndarray,
    dvn: np.ndarray,
    by_bias: np.ndarray,
    yaw: float,
    M: np.ndarray,
    T: float,
    noise: ProcessNoise,
    q_road: float,
    h0: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`propagation` of one epoch (the same formulas for single arrays: the forward
    filter's path, three times faster than the batch one for a single epoch; the tests hold the
    two equal), and the forward-speed row at the epoch's end (the next epoch's ``h0``)."""
    Cm = 0.5 * (C0 + C1)
    Sdv = skew(dvn)
    Phi = _I17.copy()
    Phi[V, PHI] = -Sdv
    Phi[V, BA] = C0 * -T
    Phi[V, BG] = vb = C0 @ skew(by_bias)
    Phi[PHI, BG] = pb = Cm * -T
    per_yaw = M[2] * (yaw / T)
    Phi[V, GS] = vb @ per_yaw
    Phi[PHI, GS] = pb @ per_yaw
    h1 = _speed_row(C1, v1, M)
    Phi[S] += (0.5 * T) * (h0 + h1 @ Phi)
    Q = noise.white(T)
    qg = noise.gyro * T
    Q[V, V] += (qg / 3.0) * (Sdv @ Sdv.T)
    Q[V, PHI] = Sdv * (-0.5 * qg)
    Q[PHI, V] = Sdv * (0.5 * qg)
    Q[RD, RD] = q_road * T
    Q[V, S] = Q[S, V] = (0.5 * noise.acc * T * T) * (Cm @ M[0])
    return Phi, Q, h1


def _speed_row(C: np.ndarray, v: np.ndarray, M: np.ndarray) -> np.ndarray:
    """:func:`forward_speed_jacobians` of one state."""
    fwd, vv = C @ M[0], M @ (v @ C)
    h = np.zeros(N_STATE)
    h[V], h[PHI] = fwd, cross(fwd, v)
    h[12], h[13] = vv[2], -vv[1]
    return h


def propagation(
    C0: np.ndarray,
    C1: np.ndarray,
    v0: np.ndarray,
    v1: np.ndarray,
    dvn: np.ndarray,
    by_bias: np.ndarray,
    yaw: np.ndarray,
    M: np.ndarray,
    T: np.ndarray,
    noise: ProcessNoise,
    q_road: np.ndarray,
    h0: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The error-state transitions ``Phi`` (n, 17, 17) and process noises ``Q`` (n, 17, 17) of
    ``n`` epochs (see the module docstring), each of ``T`` (n,) s from attitude ``C0`` to ``C1``
    (n, 3, 3) and velocity ``v0`` to ``v1`` (n, 3): ``dvn`` (n, 3) their velocity increments,
    ``by_bias`` (n, 3) their ``dv_by_rate_bias``, ``yaw`` (n,) their rotation about the car's
    vertical (rad), ``M`` (n, 3, 3) the mount, ``q_road`` (n,) the road's random-walk rate,
    ``h0`` (n, 17) the forward speed's rows at the epochs' starts: the filter takes the one the
    prediction ended the epoch before with (the update's correction changes it to second order
    only), which saves computing it again. The forward filter calls :func:`propagation_one`, the
    smoother this, for many epochs at once."""
    n = len(T)
    Tc = T[:, None, None]
    Cm = 0.5 * (C0 + C1)
    Sdv = _skews(dvn)
    Phi = np.zeros((n, N_STATE, N_STATE))
    Phi[:, _DIAG, _DIAG] = 1.0
    Phi[:, V, PHI] = -Sdv
    Phi[:, V, BA] = C0 * -Tc
    Phi[:, V, BG] = C0 @ _skews(by_bias)
    Phi[:, PHI, BG] = Cm * -Tc
    per_yaw = M[:, 2] * (yaw / T)[:, None]  # a scale error acts as this rate bias
    Phi[:, V, GS] = _apply(Phi[:, V, BG], per_yaw)
    Phi[:, PHI, GS] = _apply(Phi[:, PHI, BG], per_yaw)
    # the distance: s1 = s0 + T/2 (u(C0, v0) + u(C1, v1)), u the forward speed
    h1 = forward_speed_jacobians(v1, C1, M)
    Phi[:, S] += (0.5 * T)[:, None] * (h0 + (h1[:, None, :] @ Phi)[:, 0])
    Q = np.zeros((n, N_STATE, N_STATE))
    Q[:, _DIAG, _DIAG] = noise.walks * T[:, None]
    qa, qg = (noise.acc * T)[:, None, None], (noise.gyro * T)[:, None, None]
    Q[:, V, V] += qa * _I3 + (qg / 3.0) * (Sdv @ Sdv.transpose(0, 2, 1))
    Q[:, V, PHI] = Sdv * (-0.5 * qg)
    Q[:, PHI, V] = Sdv * (0.5 * qg)
    Q[:, PHI, PHI] += qg * _I3
    Q[:, RD, RD] = q_road * T
    fm = _apply(Cm, M[:, 0])  # forward axis, navigation frame, mid-epoch
    Q[:, S, S] = noise.acc * T**3 / 3.0
    Q[:, V, S] = Q[:, S, V] = (0.5 * noise.acc * T**2)[:, None] * fm
    return Phi, Q


def _scalar_update(P: np.ndarray, dx: np.ndarray, h: np.ndarray, z: float, r: float) -> None:
    """One scalar measurement ``z = h . x + noise (variance r)`` into ``P`` and the correction
    ``dx`` accumulated so far (both in place): measurements with a diagonal noise covariance are
    processed one at a time, which needs no matrix inverse."""
    ph = P @ h
    gain = ph / (h @ ph + r)
    dx += gain * (z - h @ dx)
    P -= gain[:, None] * ph


_ZERO_VELOCITY_ROWS = np.eye(N_STATE)[[0, 1, 2, 9, 10, 11]]  # velocity, then gyro bias


def _zero_velocity(
    P: np.ndarray, dx: np.ndarray, v: np.ndarray, rate: np.ndarray, velocity_r: float, rate_r: float
) -> None:
    """A stop into ``P`` and ``dx``: the velocity ``v`` is zero (variance ``velocity_r``, (m/s)^2)
    and the epoch's mean angular ``rate`` (bias removed) is the gyro bias error (``rate_r``,
    (rad/s)^2)."""
    for i in range(3):
        _scalar_update(P, dx, _ZERO_VELOCITY_ROWS[i], -float(v[i]), velocity_r)
    for i in range(3):
        _scalar_update(P, dx, _ZERO_VELOCITY_ROWS[3 + i], float(rate[i]), rate_r)


def _false_stop(
    P: np.ndarray,
    v: np.ndarray,
    C: np.ndarray,
    M: np.ndarray,
    rec: FilterRecord,
    k: int,
    p: InsParams,
) -> bool:
    """Whether the stop that begins at epoch ``k`` is a false one: its zero-velocity
    innovation is too large for the filter's covariance (NIS over ``zupt_gate``, 3 degrees of
    freedom) at a speed over ``zupt_gate_speed``, and the IMU saw no braking to it (the forward
    speed fell by less than ``brake_share`` of the highest of the last ``brake_window_s``). The
    braking test keeps a real stop that the filter reaches with a drifted speed: a car cruising
    where the detector saw rest did not slow down first."""
    nis = float(v @ np.linalg.solve(P[V, V] + p.zupt_sigma**2 * _I3, v))
    if nis <= p.zupt_gate or float(np.linalg.norm(v)) <= p.zupt_gate_speed:
        return False
    first = max(0, k + 1 - max(int(round(p.brake_window_s / p.epoch_s)), 1))
    recent = np.einsum(
        "kij,kj,ki->k", rec.C[first : k + 1], rec.M[first : k + 1, 0], rec.v[first : k + 1]
    )
    speed = float((C @ M[0]) @ v)
    highest = float(recent.max()) if len(recent) else speed
    return highest - speed < p.brake_share * max(abs(highest), abs(speed))


def non_holonomic_rows(
    axes: np.ndarray, v: np.ndarray, body: float
) -> list[tuple[np.ndarray, float]]:
    """The non-holonomic constraint as two scalar measurements ``(h, innovation)``: the velocity
    ``v`` (navigation frame) along the car's left and up (``axes`` (3, 3), columns forward, left,
    up in the navigation frame) is zero, except ``-u body`` upwards when the body pitches by
    ``body`` (rad) against the road tangent at forward speed ``u``. ``h`` (17,): the derivative
    of that velocity component by the error state."""
    vv = v @ axes  # the velocity in the vehicle frame
    vx_v = skew(v)
    rows = []
    for axis, expected in ((1, 0.0), (2, -float(vv[0]) * body)):
        h = np.zeros(N_STATE)
        h[V], h[PHI] = axes[:, axis], axes[:, axis] @ vx_v
        if axis == 1:
            h[13] = vv[0]  # -[vv x] (0, pitch, yaw): the mount's yaw turns speed sideways
        else:
            h[12] = -vv[0]  # and its pitch turns it upwards
        rows.append((h, expected - float(vv[axis])))
    return rows


def road_pitch_row(axes: np.ndarray, expected: float) -> tuple[np.ndarray, float]:
    """The car's pitch (the elevation of its forward axis, ``axes`` column 0) less the road-pitch
    state as a scalar measurement ``(h, innovation)``: the pitch is ``expected`` (the road-pitch
    state plus the body pitch, rad)."""
    xn = axes[:, 0]
    pitch = math.asin(max(-1.0, min(1.0, float(xn[2]))))
    cp = max(math.cos(pitch), 1e-6)
    h = np.zeros(N_STATE)
    h[PHI] = (xn[1] / cp, -xn[0] / cp, 0.0)  # (xn x e_z) / cos(pitch)
    h[12], h[13] = float(axes[2, 2]) / cp, -float(axes[2, 1]) / cp
    h[RD] = -1.0
    return h, expected - pitch


def _filter(
    inc: Increments,
    static_epoch: np.ndarray,
    g: float,
    noise: ProcessNoise,
    start: InsStart,
    p: InsParams,
    q_road: np.ndarray,
    body_gain: float,
    boundary_force: np.ndarray,
) -> FilterRecord:
    """The forward pass: propagate, update and record every epoch (see the module docstring).
    ``body_gain``: the body's pitch per m/s^2 of acceleration (rad s^2/m)."""
    K = len(inc.duration)
    gn = np.array([0.0, 0.0, -g])
    stop_id = stop_ids(static_epoch)
    refused: set[int] = set()
    zupt_r, nhc_r = p.zupt_sigma**2, p.nhc_sigma**2
    body_r0 = math.radians(p.body_pitch_sigma_deg) ** 2
    body_pitch_allowance = math.radians(p.body_pitch_per_accel_deg)
    v = start.attitude @ start.mount[0] * start.speed
    C, M = start.attitude.copy(), start.mount.copy()
    ba, bg = np.zeros(3), np.asarray(start.gyro_bias, dtype=np.float64).copy()
    ks = 0.0
    road, s = math.asin(max(-1.0, min(1.0, float((C @ M[0])[2])))), 0.0
    P = _initial_covariance(p, start)
    rec = FilterRecord(
        np.empty((K + 1, 3)),
        np.empty((K + 1, 3, 3)),
        np.empty((K + 1, 3, 3)),
        np.empty((K + 1, 3)),
        np.empty((K + 1, 3)),
        np.empty(K + 1),
        np.empty(K + 1),
        np.empty((K + 1, N_STATE, N_STATE)),
        np.zeros((K + 1, N_STATE)),
        np.empty(K + 1),
        np.empty((K, 3, 3)),
        np.empty((K, 3)),
        np.empty((K, 3)),
        q_road,
        np.zeros(K, dtype=bool),
        stop_id,
    )

    bg0 = np.asarray(start.gyro_bias, dtype=np.float64)
    dtheta, by_bias, mean_rate, duration = (
        inc.dtheta,
        inc.dv_by_rate_bias,
        inc.mean_rate,
        inc.duration,
    )
    rec.v[0], rec.C[0], rec.M[0], rec.ba[0], rec.bg[0], rec.ks[0] = v, C, M, ba, bg, ks
    rec.road[0], rec.s[0], rec.P[0] = road, s, P
    h_speed = _speed_row(C, v, M)  # the forward speed's row at the epoch's start
    for k in range(K):
        T = float(duration[k])
        fwd0 = C @ M[0]
        C1, v1, dvn = predict(C, v, ba, bg - bg0, ks, M[2], inc, k, gn)
        Phi, Q, h_speed = propagation_one(
            C,
            C1,
            v,
            v1,
            dvn,
            by_bias[k],
            float(dtheta[k] @ M[2]),
            M,
            T,
            noise,
            float(q_road[k]),
            h_speed,
        )
        P = Phi @ P @ Phi.T + Q
        rec.C_pred[k], rec.v_pred[k], rec.dvn[k] = C1, v1, dvn
        axes = C1 @ M.T  # the car's forward, left and up (columns), navigation frame
        s += 0.5 * T * (float(fwd0 @ v) + float(axes[:, 0] @ v1))
        # the car's acceleration at the epoch's end: the specific force along it there (a mean
        # over one epoch), less the estimated bias and gravity
        accel = float(boundary_force[k] - ba @ M[0] - g * axes[2, 0])
        C, v = C1, v1
        dx = np.zeros(N_STATE)
        sid = stop_id[k]
        rate = mean_rate[k] - (bg - bg0)  # the epoch's mean angular rate, bias removed
        if static_epoch[k] and sid not in refused:
            if (k == 0 or stop_id[k - 1] != sid) and _false_stop(P, v, C, M, rec, k, p):
                refused.add(int(sid))
            if sid not in refused:
                _zero_velocity(P, dx, v, rate, zupt_r, noise.gyro / T)
                rec.zupt[k] = True
        scale = CONSTRAINT_INTERVAL_S / T
        body = body_gain * accel  # squat and dive: the body's pitch against the road (rad)
        body_r = body_r0 + (body_pitch_allowance * accel) ** 2
        if not rec.zupt[k]:
            yaw_rate = float(rate @ M[2]) / (1.0 + ks)
            lateral_r = nhc_r + (yaw_rate * p.nhc_lever_m) ** 2  # the sensor is not on the axle
            vertical_r = nhc_r + float(axes[:, 0] @ v) ** 2 * (body_r - body_r0)
            for (h, innovation), r in zip(
                non_holonomic_rows(axes, v, body), (lateral_r, vertical_r), strict=True
            ):
                _scalar_update(P, dx, h, innovation, r * scale)
        if p.road_state:
            h, innovation = road_pitch_row(axes, road + body)
            _scalar_update(P, dx, h, innovation, body_r * scale)
        P += P.T
        P *= 0.5
        v = v + dx[V]
        C = exp_so3(dx[PHI]) @ C
        ba, bg, ks = ba + dx[BA], bg + dx[BG], ks + float(dx[GS])
        M = _mount_rotation(dx[MU]) @ M
        road += float(dx[RD])
        s += float(dx[S])
        i = k + 1
        rec.dx[i] = dx
        rec.v[i], rec.C[i], rec.M[i], rec.ba[i], rec.bg[i], rec.ks[i] = v, C, M, ba, bg, ks
        rec.road[i], rec.s[i], rec.P[i] = road, s, P
    rec.refused = sorted(refused)
    return rec
