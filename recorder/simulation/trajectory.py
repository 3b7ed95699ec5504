"""True motion: along-track acceleration profiles, their exact discrete integrals, and the
orientation, specific force and angular rate they imply.

A profile is a list of segments on a uniform sample grid. Each segment adds ``n`` samples after the
previous one: ``static``/``flat`` (zero acceleration) or a ``bump`` (a raised-cosine
``sin^2`` acceleration pulse, zero at both ends, scaled so that its cumulative-trapezoid integral
on the actual time grid is exactly the segment's ``delta_v``). Velocity and distance are the
cumulative trapezoids of the acceleration and the velocity (the paper's eq. 6, discretely), so a
consumer integrating the true acceleration with ``scipy.integrate.cumulative_trapezoid`` gets them
back to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class Segment:
    """``n`` samples of one phase; ``delta_v`` (m/s) is reached by a bump, 0 for flat/static."""

    phase: str
    n: int
    delta_v: float = 0.0
    bump: bool = False


def sample_times(n: int, rate_hz: float, start_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Uniform stamps: ``stamp_ns = start_ns + round(i * 1e9 / rate_hz)`` (int64) and the time
    since the first sample in seconds, (n,) each."""
    offsets = np.rint(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)
    return start_ns + offsets, offsets * 1e-9


def segments_length(segments: list[Segment]) -> int:
    """Number of samples of the profile: one initial sample plus each segment's ``n``."""
    return 1 + sum(s.n for s in segments)


def acceleration_profile(segments: list[Segment], t_s: np.ndarray) -> np.ndarray:
    """Along-track acceleration (m/s^2) per sample, (n,), for ``segments`` on times ``t_s`` (s).

    Each bump is ``A sin^2(pi k / n)``, k = 0..n, with ``A`` chosen so that the trapezoid integral
    of the bump over ``t_s`` equals its ``delta_v`` exactly."""
    shape, gain, _, _, _ = _bump_profile(segments, t_s)
    return shape * gain


def jerk_profile(segments: list[Segment], t_s: np.ndarray, rate_hz: float) -> np.ndarray:
    """Time derivative (m/s^3) of :func:`acceleration_profile` per sample, (n,): for a bump of
    ``n`` samples at ``rate_hz``, ``d/dt A sin^2(pi k / n) = A (pi rate / n) sin(2 pi k / n)``,
    0 at both ends (the acceleration is continuously differentiable)."""
    _, gain, k, n_of, is_bump = _bump_profile(segments, t_s)
    return np.where(is_bump, gain * np.pi * rate_hz / n_of * np.sin(2 * np.pi * k / n_of), 0.0)


def _bump_profile(
    segments: list[Segment], t_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per sample: the unit bump shape, its gain (m/s^2), the index ``k`` within its segment,
    the segment's ``n`` and whether it is inside a bump (for a segment's last sample: the
    segment it ends)."""
    ends = np.cumsum([s.n for s in segments])
    starts = ends - np.array([s.n for s in segments])
    n_total = int(ends[-1]) + 1 if len(segments) else 1
    if len(t_s) != n_total:
        raise ValueError(f"t_s has {len(t_s)} samples, the segments need {n_total}")
    index = np.arange(n_total)
    seg_of = np.clip(np.searchsorted(ends, index, side="left"), 0, len(segments) - 1)
    k = index - starts[seg_of]
    n_of = np.array([s.n for s in segments])[seg_of]
    is_bump = np.array([s.bump for s in segments])[seg_of] & (index > 0)
    shape = np.where(is_bump, np.sin(np.pi * k / n_of) ** 2, 0.0)
    shape[ends] = 0.0  # exact zeros at every segment end (sin^2(pi) is 1.5e-32)
    # Trapezoid integral of each bump over its own intervals: sum over (starts, ends].
    dt = np.diff(t_s)
    interval = 0.5 * (shape[:-1] + shape[1:]) * dt  # interval j spans samples j, j+1
    per_segment = np.add.reduceat(interval, starts) if len(interval) else np.zeros(len(segments))
    delta_v = np.array([s.delta_v for s in segments])
    gain = np.where(per_segment > 0, delta_v / np.where(per_segment > 0, per_segment, 1.0), 0.0)
    return shape, gain[seg_of], k, n_of, is_bump


def integrate(acceleration: np.ndarray, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocity (m/s) and distance (m), both starting at 0: cumulative trapezoids (eq. 6)."""
    velocity = cumulative_trapezoid(acceleration, t_s, initial=0.0)
    distance = cumulative_trapezoid(velocity, t_s, initial=0.0)
    return velocity, distance


def phase_starts(segments: list[Segment]) -> list[tuple[int, str]]:
    """(sample index, phase) where the phase changes (the first sample is a start)."""
    out: list[tuple[int, str]] = []
    index = 0
    for seg in segments:
        if not out or out[-1][1] != seg.phase:
            out.append((index, seg.phase))
        index += seg.n
    return out


def smoothstep(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``S(u) = u - sin(2 pi u) / (2 pi)`` on [0, 1] (0 outside below, 1 above) and ``dS/du``."""
    u = np.clip(u, 0.0, 1.0)
    value = u - np.sin(2 * np.pi * u) / (2 * np.pi)
    slope = np.where((u > 0) & (u < 1), 1.0 - np.cos(2 * np.pi * u), 0.0)
    return value, slope


def road_pitch(
    distance: np.ndarray,
    velocity: np.ndarray,
    total_m: float,
    grade_rad: float,
    grade_change_rad: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Road grade (rad, nose up positive) and its rate (rad/s) per sample.

    The road has grade ``grade_rad`` and changes smoothly by ``grade_change_rad`` over the middle
    third of the route (``total_m`` long): ``theta(s) = grade + change * S((s - L/3) / (L/3))``,
    so ``d theta / dt = change * S'(u) / (L/3) * v``."""
    span = total_m / 3.0
    value, slope = smoothstep((distance - span) / span)
    return grade_rad + grade_change_rad * value, grade_change_rad * slope / span * velocity


def pitch_matrices(theta: np.ndarray) -> np.ndarray:
    """(n, 3, 3) vehicle-to-level rotations for nose-up pitch ``theta`` (rad): the vehicle's x
    axis in the level frame is ``(cos theta, 0, sin theta)``."""
    c, s = np.cos(theta), np.sin(theta)
    z, o = np.zeros_like(theta), np.ones_like(theta)
    return np.stack([np.stack([c, z, -s], -1), np.stack([z, o, z], -1), np.stack([s, z, c], -1)], 1)


def mounting_rotation(roll_deg: float, tilt_deg: float, yaw_deg: float) -> np.ndarray:
    """Sensor-to-vehicle rotation (3, 3): columns are the sensor axes in the vehicle frame.

    ``tilt_deg`` raises the sensor's x axis above the vehicle's (nose up), ``roll_deg`` turns it
    about x (right-hand), ``yaw_deg`` about z (left positive): ``Rz(yaw) Ry(-tilt) Rx(roll)``."""
    return Rotation.from_euler("ZYX", [yaw_deg, -tilt_deg, roll_deg], degrees=True).as_matrix()


def vehicle_specific_force(
    acceleration: np.ndarray,
    velocity: np.ndarray,
    theta: np.ndarray,
    theta_rate: np.ndarray,
    g: float,
) -> np.ndarray:
    """True specific force (n, 3) in the vehicle frame, m/s^2: along-track acceleration plus the
    gravity reaction ``g (sin theta, 0, cos theta)`` plus the normal acceleration ``v dtheta/dt``
    of a road whose grade changes."""
    return np.stack(
        [
            acceleration + g * np.sin(theta),
            np.zeros_like(theta),
            g * np.cos(theta) + velocity * theta_rate,
        ],
        axis=-1,
    )


def vehicle_angular_rate(theta_rate: np.ndarray) -> np.ndarray:
    """(n, 3) angular rate (rad/s) in the vehicle frame (x forward, y left, z up) for a nose-up
    pitch rate: nose up is a negative rotation about the left (y) axis."""
    z = np.zeros_like(theta_rate)
    return np.stack([z, -theta_rate, z], axis=-1)


def x_axis_pitch(sensor_to_level: np.ndarray) -> np.ndarray:
    """Elevation (rad) of the sensor's x axis above the horizontal, per (n, 3, 3) rotation."""
    return np.arcsin(np.clip(sensor_to_level[:, 2, 0], -1.0, 1.0))


#: Sensor-to-level rotations of the six calibration positions (the named axis up or down).
POSITIONS: dict[str, np.ndarray] = {
    "x_up": Rotation.from_euler("y", -90, degrees=True).as_matrix(),
    "x_down": Rotation.from_euler("y", 90, degrees=True).as_matrix(),
    "y_up": Rotation.from_euler("x", 90, degrees=True).as_matrix(),
    "y_down": Rotation.from_euler("x", -90, degrees=True).as_matrix(),
    "z_up": np.eye(3),
    "z_down": Rotation.from_euler("x", 180, degrees=True).as_matrix(),
}


def rotation_between(
    start: np.ndarray, end: np.ndarray, t_s: np.ndarray, duration_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Turn from orientation ``start`` to ``end`` (sensor-to-level, 3x3) about a body-fixed axis
    with a smooth angle ``phi S(t / T)``. Returns the orientations (n, 3, 3) at ``t_s`` (s since
    the turn began) and the body-frame angular rate (n, 3), rad/s."""
    rotvec = Rotation.from_matrix(start.T @ end).as_rotvec()
    angle = float(np.linalg.norm(rotvec))
    axis = rotvec / angle if angle > 0 else np.zeros(3)
    value, slope = smoothstep(t_s / duration_s)
    orientation = start @ Rotation.from_rotvec(np.outer(angle * value, axis)).as_matrix()
    return orientation, np.outer(angle * slope / duration_s, axis)
