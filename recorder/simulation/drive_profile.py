"""The drive's speed profile: gear shifts, cruise speed changes, stops, and a cruise length solved
for the requested distance."""

from __future__ import annotations

import dataclasses

import numpy as np

from imulog.recorder.simulation import trajectory as tr
from imulog.recorder.simulation.options import PROFILE, DriveOptions
from imulog.recorder.simulation.options import rng as stream_rng
from imulog.schemas.errors import InputError
from imulog.schemas.events import ACCELERATE_PHASE, BRAKE_PHASE, CRUISE_PHASE, STATIC_PHASE
from imulog.schemas.units import MPS_PER_KMH


def _bump_samples(delta_v: float, mean_accel: float, rate: float) -> int:
    return max(2, int(round(abs(delta_v) / mean_accel * rate)))


def _accelerate(rng: np.random.Generator, v: float, opts: DriveOptions) -> list[tr.Segment]:
    """Bumps from rest to ``v`` (m/s), with a short gear-shift dip at each shift speed below it."""
    rate = opts.rate_hz
    shifts = [
        s * MPS_PER_KMH for s in (20.0, 38.0, 57.0, 78.0) if s * MPS_PER_KMH < v - 5 * MPS_PER_KMH
    ]
    edges = [0.0, *shifts, v]
    out: list[tr.Segment] = []
    carry = 0.0
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        gain = hi - lo + carry
        out.append(tr.Segment(ACCELERATE_PHASE, _bump_samples(gain, opts.accel, rate), gain, True))
        if hi < v:
            dip = rng.uniform(0.3, 0.8) * MPS_PER_KMH
            out.append(
                tr.Segment(
                    ACCELERATE_PHASE, max(2, int(round(rng.uniform(0.5, 0.9) * rate))), -dip, True
                )
            )
            carry = dip
    return out


def _cruise_changes(rng: np.random.Generator, count: int, rate: float) -> list[list[tr.Segment]]:
    """``count`` small speed changes: slow by 1-3 km/h, hold 0-2 s, regain the speed."""
    changes = []
    for _ in range(count):
        dv = rng.uniform(1.0, 3.0) * MPS_PER_KMH
        changes.append(
            [
                tr.Segment(
                    CRUISE_PHASE, max(2, int(round(rng.uniform(1.5, 3.0) * rate))), -dv, True
                ),
                tr.Segment(CRUISE_PHASE, max(1, int(round(rng.uniform(0.0, 2.0) * rate)))),
                tr.Segment(
                    CRUISE_PHASE, max(2, int(round(rng.uniform(2.0, 4.0) * rate))), dv, True
                ),
            ]
        )
    return changes


def _drive_segments(opts: DriveOptions, fills: list[list[int]], plan: dict) -> list[tr.Segment]:
    """The drive's segments, with ``fills[c][k]`` flat samples before change k of cruise c."""
    rate, v = opts.rate_hz, opts.speed_kmh * MPS_PER_KMH
    segs = [tr.Segment(STATIC_PHASE, max(1, int(round(opts.static_s * rate))))]
    for c in range(opts.stops + 1):
        if c > 0:
            segs.append(tr.Segment(STATIC_PHASE, max(1, int(round(opts.stop_s * rate)))))
        segs += plan["accelerate"][c]
        for k, fill in enumerate(fills[c]):
            segs.append(tr.Segment(CRUISE_PHASE, fill))
            if k < len(plan["changes"][c]):
                segs += plan["changes"][c][k]
        segs.append(tr.Segment(BRAKE_PHASE, _bump_samples(v, opts.decel, rate), -v, True))
    segs.append(tr.Segment(STATIC_PHASE, max(1, int(round(opts.end_static_s * rate)))))
    return [s for s in segs if s.n > 0]


def _profile_distance(segments: list[tr.Segment], rate: float) -> float:
    _, t_s = tr.sample_times(tr.segments_length(segments), rate, 0)
    _, distance = tr.integrate(tr.acceleration_profile(segments, t_s), t_s)
    return float(distance[-1])


def _split(total: int, weights: np.ndarray) -> list[int]:
    """``total`` samples split by ``weights``, summing exactly to ``total``."""
    edges = np.rint(np.cumsum(np.concatenate([[0.0], weights])) / weights.sum() * total).astype(int)
    return np.diff(edges).tolist()


def drive_profile(opts: DriveOptions) -> tuple[list[tr.Segment], float]:
    """Segments of the drive and the factor the acceleration is scaled by so that the true
    distance is exactly ``distance_m`` (the cruise length is solved for it to one sample, then the
    whole profile is scaled by ``1 +- v dt / distance``, a change of the speed of < 0.1 %)."""
    rate, v = opts.rate_hz, opts.speed_kmh * MPS_PER_KMH
    if not v > 0 or not opts.distance_m > 0 or opts.stops < 0:
        raise InputError("drive", "speed and distance must be positive and stops >= 0")
    rng = stream_rng(opts, PROFILE)
    legs = opts.stops + 1
    plan: dict = {
        "accelerate": [_accelerate(rng, v, opts) for _ in range(legs)],
        "changes": [[]] * legs,
    }
    minimum = _profile_distance(_drive_segments(opts, [[0]] * legs, plan), rate)
    if minimum >= opts.distance_m:
        raise InputError(
            "drive",
            f"{opts.distance_m:g} m is too short to reach {opts.speed_kmh:g} km/h and stop "
            f"{legs} time(s): needs more than {minimum:.0f} m",
        )
    cruise_s = (opts.distance_m - minimum) / v / legs
    plan["changes"] = [_cruise_changes(rng, int(cruise_s // 25.0), rate) for _ in range(legs)]
    weights = [rng.uniform(0.6, 1.4, size=len(ch) + 1) for ch in plan["changes"]]
    base = _profile_distance(_drive_segments(opts, [[0] * len(w) for w in weights], plan), rate)
    extra = int(np.floor((opts.distance_m - base) / (v / rate)))
    if extra < legs:
        raise InputError(
            "drive", f"{opts.distance_m:g} m leaves no room to cruise at {opts.speed_kmh:g} km/h"
        )
    per_leg = _split(extra, np.ones(legs))
    segments = _drive_segments(opts, [_split(per_leg[c], w) for c, w in enumerate(weights)], plan)
    return segments, opts.distance_m / _profile_distance(segments, rate)


def profile_duration_s(segments: list[tr.Segment], rate_hz: float) -> float:
    """Length (s) of a profile: from its first to its last sample at ``rate_hz``."""
    return (tr.segments_length(segments) - 1) / rate_hz


def with_duration(opts: DriveOptions) -> DriveOptions:
    """``opts`` with ``distance_m`` solved so that the session lasts ``duration_s`` (s; unchanged
    when ``duration_s`` is None): the shortest drive (no cruise) plus cruise at ``speed_kmh`` for
    the rest, then corrected twice by the duration the profile actually has (the cruise's small
    speed changes make it longer). The result is within a sample or two of ``duration_s``.

    Raises:
        InputError: ``duration_s`` is too short for the rests, stops, accelerating and braking.
    """
    if opts.duration_s is None:
        return opts
    v, rate = opts.speed_kmh * MPS_PER_KMH, opts.rate_hz
    if not v > 0:
        raise InputError("drive", "speed must be positive")
    legs = opts.stops + 1
    plan = {"accelerate": [_accelerate(stream_rng(opts, PROFILE), v, opts)] * legs}
    plan["changes"] = [[]] * legs
    shortest = _drive_segments(opts, [[0]] * legs, plan)
    spare_s = opts.duration_s - profile_duration_s(shortest, rate)
    if spare_s <= 2.0 * legs:
        raise InputError(
            "drive",
            f"{opts.duration_s:g} s is too short for the rests, {opts.stops} stop(s), "
            f"accelerating to {opts.speed_kmh:g} km/h and braking",
        )
    distance = _profile_distance(shortest, rate) + v * spare_s
    for _ in range(2):
        segments, _ = drive_profile(dataclasses.replace(opts, distance_m=distance))
        distance += v * (opts.duration_s - profile_duration_s(segments, rate))
    return dataclasses.replace(opts, distance_m=float(distance))


def legs(segments: list[tr.Segment]) -> list[tuple[int, int]]:
    """Sample indices ``(start, end)`` of each drive between two rests: ``start`` is the rest's
    last sample (still at rest), ``end`` the first sample at rest again (the brake's last)."""
    out: list[tuple[int, int]] = []
    index, start = 0, None
    for seg in segments:
        if seg.phase == STATIC_PHASE:
            if start is not None:
                out.append((start, index))
            start = None
        elif start is None:
            start = index
        index += seg.n
    if start is not None:
        out.append((start, index))
    return out


def phase_runs(segments: list[tr.Segment], phase: str) -> list[tuple[int, int]]:
    """Sample indices ``(first, last)`` of each run of consecutive segments of ``phase``."""
    out: list[tuple[int, int]] = []
    index = 0
    for seg in segments:
        if seg.phase == phase and out and out[-1][1] == index:
            out[-1] = (out[-1][0], index + seg.n)
        elif seg.phase == phase:
            out.append((index, index + seg.n))
        index += seg.n
    return out
