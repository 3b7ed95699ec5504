"""Benchmarks of the pipeline: one drive through all stages, the stages alone, and
``imulog process`` over a folder with ``-j 1``, ``-j 2`` and an unchanged re-run."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.run import Result, Sizes, best_of, make_drive


def bench_stages(path: Path, hours: float, sizes: Sizes) -> list[Result]:
    from imulog.pipeline.calibration import Calibration
    from imulog.pipeline.compare import compare
    from imulog.pipeline.correct import correct
    from imulog.pipeline.drive import process_drive, reference_interval
    from imulog.pipeline.integrate import integrate
    from imulog.pipeline.params import ZUPT, Params
    from imulog.pipeline.static import detect_static, interval_mask
    from imulog.schemas import gravity, read_session

    read = best_of(sizes.repeats, lambda: read_session(path))
    s = read_session(path)
    hours = s.duration_s / 3600  # the session's own length: figures are per hour of data
    imu, n = s.imu, len(s.imu)
    cal = Calibration.none()
    g = float(gravity(s.metadata.latitude_deg or 56.95, s.metadata.height_m or 0.0))
    whole = best_of(sizes.repeats, lambda: process_drive(s, cal, Params(method=ZUPT)))

    intervals = detect_static(imu.stamp_ns, imu.specific_force, imu.angular_rate)
    static = interval_mask(n, intervals)
    reference = reference_interval(intervals, n)
    corr = correct(imu.stamp_ns, imu.specific_force, imu.angular_rate, static, reference, cal, g)
    acc = corr.table.column(0).to_numpy()
    integ = integrate(imu.stamp_ns, acc, static)
    v, d = (integ.column(i).to_numpy() for i in (1, 2))
    speeds = {t: s.speed[t] for t in s.speed_topics()}
    stage_calls = {
        "static intervals": lambda: detect_static(
            imu.stamp_ns, imu.specific_force, imu.angular_rate
        ),
        "correct": lambda: correct(
            imu.stamp_ns, imu.specific_force, imu.angular_rate, static, reference, cal, g
        ),
        "integrate (zupt)": lambda: integrate(imu.stamp_ns, acc, static),
        "compare": lambda: compare(imu.stamp_ns, v, d, speeds, dict(s.distance)),
    }
    sec = "pipeline (one drive, zupt; ins: below)"
    per_h = 1.0 / hours
    out = [
        Result(sec, "read_session, per hour", read * per_h, "s"),
        Result(sec, "all stages with zupt (process_drive), per hour", whole * per_h, "s"),
        Result(sec, "zupt stages / read", whole / read, "x", "<= 1x", whole <= read),
    ]
    for name, call in stage_calls.items():
        out.append(Result(sec, f"  {name}, per hour", best_of(sizes.repeats, call) * per_h, "s"))
    assert np.isfinite(d[-1])
    return out


#: ``imulog process`` with the reader's unpacking thread off (its jobs read with
#: ``reader_threads=False``, as in a worker pool): ``-j 1`` on one core only, to show how much of
#: the ``-j 1`` figure is that thread's work on the second core.
_ONE_CORE = """
import sys
from imulog.pipeline import runner
process_folder = runner.process_folder
runner.process_folder = lambda *a, **kw: process_folder(*a, **{**kw, "reader_threads": False})
from imulog.cli.main import cli
cli(sys.argv[1:])
"""


def run_process(folder: Path, out: Path, jobs: int, unpack_thread: bool = True) -> float:
    """Wall time (s) of ``imulog process FOLDER -o OUT -j JOBS`` as a user runs it (a new
    interpreter, start-up included)."""
    command = ["-m", "imulog.cli"] if unpack_thread else ["-c", _ONE_CORE]
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, *command, "process", str(folder), "-o", str(out), "-j", str(jobs)],
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - t0


def bench_process(data: Path, sizes: Sizes, work: Path) -> list[Result]:
    folder = data / f"folder_{sizes.folder_drives}x{sizes.folder_hours:g}h"
    for k in range(sizes.folder_drives):
        make_drive(folder, sizes.folder_hours, seed=100 + k)
    for leftover in folder.glob(".*"):
        leftover.unlink()
    out = work / "out"

    def first_run(jobs: int, unpack_thread: bool = True) -> float:
        """Best wall time of ``sizes.process_repeats`` runs, each into an empty folder."""
        times = []
        for _ in range(sizes.process_repeats):
            shutil.rmtree(out, ignore_errors=True)
            times.append(run_process(folder, out, jobs, unpack_thread))
        return min(times)

    j1 = first_run(1)
    one_core = first_run(1, unpack_thread=False)
    j2 = first_run(2)
    again = min(run_process(folder, out, 2) for _ in range(sizes.process_repeats))
    sec = f"imulog process ({sizes.folder_drives} drives x {sizes.folder_hours:g} h)"
    return [
        Result(sec, "-j 1", j1, "s"),
        Result(sec, "-j 2", j2, "s"),
        Result(sec, "speed-up -j 2 / -j 1", j1 / j2, "x", ">= 1.7x", j1 / j2 >= 1.7),
        Result(sec, "  -j 1 without the reader's unpacking thread", one_core, "s"),
        Result(sec, "  -j 2 / that (the worker pool's own scaling)", one_core / j2, "x"),
        Result(sec, "unchanged re-run (-j 2)", again, "s"),
        Result(sec, "re-run / first run", again / j2, "x", "<= 0.05", again / j2 <= 0.05),
    ]


def bench_pipeline(data: Path, sizes: Sizes, work: Path) -> list[Result]:
    one = make_drive(data, sizes.read_hours, seed=1)
    return bench_stages(one, sizes.read_hours, sizes) + bench_process(data, sizes, work)
