"""The processing parameters: the static detector's settings, the integration method and the
mounting alignment. Plain data with no numeric imports, so the command line and the record of the
last run (:mod:`imulog.pipeline.freshness`) use them without loading numpy or pyarrow."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

#: Integration methods (:mod:`imulog.pipeline.integrate`).
PAPER = "paper"
ZUPT = "zupt"
INS = "ins"
METHODS = (PAPER, ZUPT, INS)

#: ``Params.align`` values: no alignment, levelling only, the full mounting alignment.
ALIGN_NONE, ALIGN_LEVEL, ALIGN_MOUNT = "none", "level", "mount"
ALIGN_CHOICES = (ALIGN_NONE, ALIGN_LEVEL, ALIGN_MOUNT)


@dataclass(frozen=True)
class StaticParams:
    """Static-interval detector settings (:mod:`imulog.pipeline.static`). ``window_s``:
    moving-variance window (s); ``factor``: threshold over the noise floor; ``quantile``: which low
    quantile of the moving variance is the noise floor; ``min_duration_s``: shortest interval kept
    (s; 3 s keeps a short real stop, e.g. the last one of the VehSense trip, and makes no false
    stop on the simulated drives); ``max_rest_speed``: a speed reference reading above this (m/s,
    or above its resolution if that is coarser) rules rest out; ``reference_gap_s``: a reading
    speaks for the samples within this many seconds of it."""

    window_s: float = 2.0
    factor: float = 2.0
    quantile: float = 0.05
    min_duration_s: float = 3.0
    max_rest_speed: float = 0.5
    reference_gap_s: float = 3.0

    def __post_init__(self) -> None:
        if (
            self.window_s <= 0
            or self.factor <= 1
            or not 0 < self.quantile < 1
            or not self.max_rest_speed >= 0
            or not self.reference_gap_s >= 0
        ):
            raise ValueError(f"invalid static-detector parameters: {self}")


@dataclass(frozen=True)
class InsParams:
    """Settings of the ``ins`` method (:mod:`imulog.pipeline.ins`). Units: m/s, rad, s.

    ``epoch_s``: filter epoch (the IMU samples inside one are pre-integrated);
    ``zupt_sigma``: zero-velocity update (m/s); ``nhc_sigma``: no sideways, no vertical velocity
    in the vehicle frame while moving (m/s each); ``nhc_lever_m``: the sensor's distance from the
    rear axle the lateral constraint allows for in turns (lateral velocity ``yaw rate * lever``);
    ``zupt_gate``: a stop whose first zero-velocity innovation has a normalised squared size
    (NIS, 3 degrees of freedom) above this while the predicted speed exceeds ``zupt_gate_speed``
    (m/s) is refused as a false stop, unless the speed fell by ``brake_share`` of its highest over
    the ``brake_window_s`` before it (the car braked: a real stop reached with a drifted speed); ``acc_bias_rw`` (m/s^2/sqrt(s)), ``gyro_bias_rw``
    (rad/s/sqrt(s)), ``mount_rw`` (rad/sqrt(s)): random walks used when the noise model does not
    give them; ``acc_bias_sigma0`` (m/s^2; ``acc_bias_sigma0_calibrated`` after a calibration),
    ``gyro_bias_sigma0`` (rad/s), ``gyro_scale_sigma0`` (the gyro's scale factor about the car's
    vertical: what turns the speed in a turn), ``mount_sigma0_deg``, ``tilt_sigma0_deg``: starting standard
    deviations; ``road_state``: the road pitch in the state, tied to the vehicle's pitch within
    ``body_pitch_sigma_deg`` around the body pitch of acceleration and braking (squat and dive,
    fitted to the drive; the vertical constraint expects it too) with ``body_pitch_per_accel_deg``
    per m/s^2 of acceleration more for the fit's error, following the road where the gyro sees more pitch change than its
    noise explains (over ``road_window_s`` windows, by more than ``road_threshold`` sigma), and
    changing by no more than the random walk ``road_rate_floor`` (rad^2/s) elsewhere.
    """

    epoch_s: float = 0.5
    zupt_sigma: float = 0.02
    nhc_sigma: float = 0.1
    nhc_lever_m: float = 1.5
    zupt_gate: float = 50.0
    zupt_gate_speed: float = 1.0
    brake_window_s: float = 20.0
    brake_share: float = 0.5
    acc_bias_rw: float = 3e-5
    gyro_bias_rw: float = 3e-6
    mount_rw: float = 1e-5
    acc_bias_sigma0: float = 0.1
    acc_bias_sigma0_calibrated: float = 0.02
    gyro_bias_sigma0: float = 2e-3
    gyro_scale_sigma0: float = 0.005
    mount_sigma0_deg: float = 5.0
    tilt_sigma0_deg: float = 1.0
    road_state: bool = True
    body_pitch_sigma_deg: float = 0.1
    body_pitch_per_accel_deg: float = 0.2
    road_window_s: float = 10.0
    road_threshold: float = 3.0
    road_rate_floor: float = 1e-10

    def __post_init__(self) -> None:
        positive = (
            "epoch_s",
            "zupt_sigma",
            "nhc_sigma",
            "zupt_gate",
            "acc_bias_rw",
            "gyro_bias_rw",
            "mount_rw",
            "acc_bias_sigma0",
            "acc_bias_sigma0_calibrated",
            "gyro_bias_sigma0",
            "gyro_scale_sigma0",
            "mount_sigma0_deg",
            "tilt_sigma0_deg",
            "body_pitch_sigma_deg",
            "road_window_s",
            "road_threshold",
            "road_rate_floor",
        )
        bad = [name for name in positive if not getattr(self, name) > 0]
        if bad or not self.nhc_lever_m >= 0 or not self.zupt_gate_speed >= 0:
            raise ValueError(f"invalid ins parameters ({', '.join(bad) or 'lever/gate speed'})")


@dataclass(frozen=True)
class Params:
    """Processing parameters (all of them go into the outputs' provenance).

    ``method``: ``ins`` (the default), ``zupt`` or ``paper`` (``ins`` finds the mounting
    itself: ``align`` does not apply to it); ``align``: ``none``, ``level`` (level the sensor with the
    gravity of the first static interval; the default, and the paper's set-up of a sensor fixed
    along the car) or ``mount`` (the full sensor-to-vehicle rotation of
    :mod:`imulog.pipeline.alignment`, for a sensor turned in the car); ``True`` / ``False`` are
    taken as ``level`` / ``none``; ``use_matrix``: apply the full 3x3 calibration instead of
    per-axis bias and SF (a multi-position calibration always uses its matrix);
    ``use_events``: let ``phase`` events restrict where a drive may be static; ``static``: the
    static-interval detector's settings; ``ins``: the ``ins`` method's.
    """

    method: str = INS
    align: str = ALIGN_LEVEL
    use_matrix: bool = False
    use_events: bool = True
    static: StaticParams = field(default_factory=StaticParams)
    ins: InsParams = field(default_factory=InsParams)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if isinstance(self.align, bool):  # the former --align/--no-align flag
            object.__setattr__(self, "align", ALIGN_LEVEL if self.align else ALIGN_NONE)
        if self.align not in ALIGN_CHOICES:
            raise ValueError(f"align must be one of {ALIGN_CHOICES}, got {self.align!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
