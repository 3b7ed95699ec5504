"""The road under a simulated drive: grade, road roll (bank) and heading as smooth functions of
the along-track distance ``s`` (m).

Every feature is a smooth shape of ``u = (s - start) / length`` on [0, 1]: a *bump*
``b(u) = sin^2(pi u)`` (0 at both ends, peak 1 in the middle) or a *step* ``S(u) = u -
sin(2 pi u) / (2 pi)`` (0 to 1; ``S'(u) = 2 b(u)``). Both have a continuous first derivative, so
the angular rates they imply are continuous and the gyro a strapdown integrator needs is
well-behaved.

- Grade (road pitch, rad, climbing positive): a constant ``grade``, a ``change`` over the middle
  third of the route (a step), hills (bumps of alternating sign laid end to end over the route)
  and grade steps (a step of ``change`` over ``length``).
- Heading (yaw, rad, left = counterclockwise seen from above positive, 0 at the start): turns,
  each a step of its angle, so the curvature ``d yaw / ds = angle S'(u) / length`` is a bump
  (peak ``2 angle / length``).
- Road roll (rad, left side up positive, right-hand about the direction of travel): a constant
  crossfall plus, in each turn, ``-sign(angle) bank b(u)``: the road leans into the turn
  (its inner side lower), with the turn's curvature.

The vehicle's rates follow from ``ds/dt = v``: ``d grade / dt = grade'(s) v``, ``yaw_rate =
curvature v`` and so on (:mod:`imulog.recorder.simulation.kinematics`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def bump(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``b(u) = sin^2(pi u)`` on [0, 1] (0 outside) and its first two derivatives in ``u``."""
    inside = (u > 0.0) & (u < 1.0)
    x = np.pi * np.clip(u, 0.0, 1.0)
    value = np.where(inside, np.sin(x) ** 2, 0.0)
    slope = np.where(inside, np.pi * np.sin(2 * x), 0.0)
    curve = np.where(inside, 2 * np.pi**2 * np.cos(2 * x), 0.0)
    return value, slope, curve


def step(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``S(u) = u - sin(2 pi u) / (2 pi)`` (0 below 0, 1 above 1) and its first two derivatives
    in ``u`` (``S' = 1 - cos(2 pi u)``, ``S'' = 2 pi sin(2 pi u)``)."""
    inside = (u > 0.0) & (u < 1.0)
    x = 2 * np.pi * np.clip(u, 0.0, 1.0)
    value = np.where(u >= 1.0, 1.0, np.where(inside, np.clip(u, 0, 1) - np.sin(x) / (2 * np.pi), 0))
    slope = np.where(inside, 1.0 - np.cos(x), 0.0)
    curve = np.where(inside, 2 * np.pi * np.sin(x), 0.0)
    return value, slope, curve


@dataclass(frozen=True)
class Features:
    """Non-overlapping features of one kind, sorted by ``start`` (m): ``length`` (m) and
    ``size`` (rad: a bump's peak, a step's change) per feature, (k,) each."""

    start: np.ndarray = field(default_factory=lambda: np.zeros(0))
    length: np.ndarray = field(default_factory=lambda: np.zeros(0))
    size: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def to_json(self) -> list[dict[str, float]]:
        """One ``{start_m, length_m, size_rad}`` per feature."""
        return [
            {"start_m": float(a), "length_m": float(b), "size_rad": float(c)}
            for a, b, c in zip(self.start, self.length, self.size, strict=True)
        ]


def _active(features: Features, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: the index of the last feature that has started (-1: none yet, then clipped to
    0 with ``u`` = -1) and ``u`` within it."""
    j = np.searchsorted(features.start, s, side="right") - 1
    jc = np.clip(j, 0, max(len(features.start) - 1, 0))
    u = np.where(j >= 0, (s - features.start[jc]) / features.length[jc], -1.0)
    return jc, u


def bumps_at(features: Features, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum of the bump features at distances ``s`` (m): value (rad) and d/ds (rad/m)."""
    if len(features.start) == 0:
        return np.zeros_like(s), np.zeros_like(s)
    j, u = _active(features, s)
    value, slope, _ = bump(u)
    return features.size[j] * value, features.size[j] * slope / features.length[j]


def steps_at(features: Features, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sum of the step features at ``s`` (m): value (rad), d/ds (rad/m) and d2/ds2 (rad/m^2);
    each completed step keeps adding its full size."""
    if len(features.start) == 0:
        return np.zeros_like(s), np.zeros_like(s), np.zeros_like(s)
    j, u = _active(features, s)
    done = np.concatenate([[0.0], np.cumsum(features.size)])[j]  # steps before the active one
    value, slope, curve = step(u)
    size, length = features.size[j], features.length[j]
    return done + size * value, size * slope / length, size * curve / length**2


@dataclass(frozen=True)
class Road:
    """The road of one route (``total_m`` long). Angles in rad, distances in m."""

    total_m: float
    grade: float = 0.0
    grade_change: float = 0.0
    hills: Features = field(default_factory=Features)
    grade_steps: Features = field(default_factory=Features)
    turns: Features = field(default_factory=Features)
    bank: float = 0.0
    crossfall: float = 0.0

    def grade_at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Road grade (rad, climbing positive) and d grade / ds (rad/m) at ``s`` (m)."""
        span = self.total_m / 3.0
        change, change_slope, _ = step((s - span) / span)
        hill, hill_slope = bumps_at(self.hills, s)
        stp, stp_slope, _ = steps_at(self.grade_steps, s)
        value = self.grade + self.grade_change * change + hill + stp
        return value, self.grade_change * change_slope / span + hill_slope + stp_slope

    def heading_at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Yaw (rad, left positive, 0 at the start, unwrapped), curvature d yaw / ds (rad/m) and
        its derivative d2 yaw / ds2 (rad/m^2) at ``s`` (m)."""
        return steps_at(self.turns, s)

    def roll_at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Road roll (rad, left side up positive) and d roll / ds (rad/m) at ``s`` (m)."""
        into = Features(self.turns.start, self.turns.length, -np.sign(self.turns.size) * self.bank)
        value, slope = bumps_at(into, s)
        return self.crossfall + value, slope

    def to_json(self) -> dict[str, object]:
        """The road's features as JSON-able values (rad, m)."""
        return {
            "total_m": self.total_m,
            "grade_rad": self.grade,
            "grade_change_rad": self.grade_change,
            "hills": self.hills.to_json(),
            "grade_steps": self.grade_steps.to_json(),
            "turns": self.turns.to_json(),
            "bank_rad": self.bank,
            "crossfall_rad": self.crossfall,
        }


def hill_chain(
    rng: np.random.Generator, total_m: float, peak_rad: float, length_m: tuple[float, float]
) -> Features:
    """Hills over the whole route: bumps of grade end to end, lengths drawn uniformly in
    ``length_m`` (m) and then scaled to fill ``total_m`` exactly (the route starts and ends
    level), peaks ``peak_rad * U(0.5, 1)`` of alternating sign (the first one's sign at random).
    """
    if peak_rad == 0.0 or total_m <= 0.0:
        return Features()
    lo, hi = length_m
    count = max(1, int(round(total_m / (0.5 * (lo + hi)))))
    lengths = rng.uniform(lo, hi, size=count)
    lengths *= total_m / lengths.sum()
    signs = np.where(np.arange(count) % 2 == 0, 1.0, -1.0) * rng.choice([-1.0, 1.0])
    sizes = peak_rad * rng.uniform(0.5, 1.0, size=count) * signs
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    return Features(starts, lengths, sizes)


def turn_set(
    rng: np.random.Generator,
    total_m: float,
    count: int,
    max_angle_rad: float,
    speed_mps: float,
    lateral_accel: float,
) -> Features:
    """``count`` turns, one in each of ``count`` equal stretches of the route (centred, +-20 % of
    a stretch at random), angles ``max_angle_rad * U(0.5, 1)`` left or right at random, each
    ``2 v^2 |angle| / lateral_accel`` long (so the peak lateral acceleration at ``speed_mps`` is
    ``lateral_accel``, m/s^2), but at most 60 % of its stretch (then it is tighter)."""
    if count <= 0 or max_angle_rad == 0.0:
        return Features()
    width = total_m / count
    angles = max_angle_rad * rng.uniform(0.5, 1.0, size=count) * rng.choice([-1.0, 1.0], count)
    lengths = np.minimum(2.0 * speed_mps**2 * np.abs(angles) / lateral_accel, 0.6 * width)
    centres = (np.arange(count) + 0.5 + rng.uniform(-0.2, 0.2, size=count)) * width
    return Features(centres - lengths / 2, lengths, angles)


def grade_step_in(cruise_m: tuple[float, float], change_rad: float, length_m: float) -> Features:
    """One grade step of ``change_rad`` over ``length_m`` (m), centred in the stretch
    ``cruise_m`` (start, end in m along the route)."""
    if change_rad == 0.0:
        return Features()
    middle = 0.5 * (cruise_m[0] + cruise_m[1])
    length = min(length_m, 0.8 * (cruise_m[1] - cruise_m[0]))
    return Features(np.array([middle - length / 2]), np.array([length]), np.array([change_rad]))
