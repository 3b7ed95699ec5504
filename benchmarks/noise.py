"""Benchmark of the noise characterisation (``imulog noise``, issue 15): a long static session
at 100 Hz (10 h; ``--quick``: 0.2 h) characterised - Allan deviation of six axes with noise
identification, EDF and confidence intervals, then the term fits - next to ``allantools.oadev``
alone on the same six arrays."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from benchmarks.run import Result, Sizes, best_of

RATE_HZ = 100.0


def bench_noise(data: Path, sizes: Sizes, work: Path) -> list[Result]:
    import allantools

    from imulog.pipeline import noise as nz
    from imulog.pipeline.noise_session import characterise_session
    from imulog.recorder.simulation.static_session import StaticOptions, simulate_static

    hours = sizes.long_hours
    session = simulate_static(
        StaticOptions(static_s=hours * 3600.0, rate_hz=RATE_HZ, seed=3), name="bench_static"
    ).session
    f, w = session.imu.specific_force, session.imu.angular_rate
    columns = [np.ascontiguousarray(a[:, i]) for a in (f, w) for i in range(3)]

    def oadev_only() -> None:
        for y in columns:
            allantools.oadev(y, rate=RATE_HZ, data_type="freq", taus="octave")

    nz.characterise(f[:1000], w[:1000], RATE_HZ)  # imports allantools and scipy.stats
    ours = best_of(sizes.repeats, lambda: nz.characterise(f, w, RATE_HZ))
    serial = best_of(sizes.repeats, lambda: nz.characterise(f, w, RATE_HZ, threads=1))
    bare = best_of(sizes.repeats, oadev_only)
    whole = best_of(sizes.repeats, lambda: characterise_session(session, "bench"))
    sec = f"noise ({hours:g} h static session at {RATE_HZ:g} Hz)"
    goal, met = ("< 5 s", ours < 5.0) if hours >= 10.0 else ("", None)  # the target: 10 h
    return [
        Result(sec, "IMU samples", len(session.imu), "msgs"),
        Result(sec, "characterise, 6 axes (threads: all cores)", ours, "s", goal, met),
        Result(sec, "characterise, 6 axes, one thread", serial, "s"),
        Result(sec, "allantools.oadev alone, 6 axes", bare, "s"),
        Result(sec, "one thread / allantools.oadev alone", serial / bare, "x"),
        Result(sec, "characterise_session (detector + characterise)", whole, "s"),
    ]
