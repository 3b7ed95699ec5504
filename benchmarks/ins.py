"""Benchmark of the ``ins`` method (issue 12): the strapdown smoother per hour of 60 Hz data next
to ``zupt`` and the session read (one process, the same drive), and the peak memory of a 10-hour
drive (``--quick``: 0.2 h) against its decoded arrays, measured in a fresh process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from benchmarks.run import Result, Sizes, make_drive

#: The child measures peak RSS growth during each step: /proc/self/clear_refs "5" resets the
#: peak (Linux), so the read's own peak does not hide the step's.
_MEMORY_CHILD = """
import json, sys
import numpy as np
from imulog.schemas import read_session
from imulog.pipeline.drive import process_drive
from imulog.pipeline.ins import run_ins
from imulog.pipeline.params import INS, ZUPT, Params
from imulog.pipeline.static import long_runs, runs_mask, sample_rate, static_mask

def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) * 1024

def growth(step):
    open("/proc/self/clear_refs", "w").write("5")
    before = status("VmRSS:")
    result = step()
    return status("VmHWM:") - before, result

s = read_session(sys.argv[1])
imu = s.imu
arrays = sum(a.nbytes for a in (s.imu.stamp_ns, s.imu.log_ns, s.imu.specific_force,
             s.imu.angular_rate, s.mag.stamp_ns, s.mag.log_ns, s.mag.magnetic_field))
mask = static_mask(imu.specific_force, imu.angular_rate, sample_rate(imu.stamp_ns))
rest = runs_mask(len(mask), *long_runs(imu.stamp_ns, mask, 3.0))
ins_alone, _ = growth(lambda: run_ins(imu.stamp_ns, imu.specific_force, imu.angular_rate, rest,
                                      9.8167))
drive_ins, _ = growth(lambda: process_drive(s, None, Params(method=INS)))
drive_zupt, _ = growth(lambda: process_drive(s, None, Params(method=ZUPT)))
print(json.dumps({"arrays": arrays, "ins": ins_alone, "drive_ins": drive_ins,
                  "drive_zupt": drive_zupt}))
"""


#: The child times the filter on one core: OpenBLAS and OpenMP held to one thread before numpy
#: loads (as ``imulog process`` does), best of ``repeats`` by process CPU time and wall time.
_TIME_CHILD = """
import json, sys, time
from imulog.schemas import read_session
from imulog.pipeline.drive import process_drive
from imulog.pipeline.ins import run_ins
from imulog.pipeline.params import INS, ZUPT, Params
from imulog.pipeline.static import long_runs, runs_mask, sample_rate, static_mask

path, repeats = sys.argv[1], int(sys.argv[2])
s = read_session(path)
imu = s.imu
mask = static_mask(imu.specific_force, imu.angular_rate, sample_rate(imu.stamp_ns))
rest = runs_mask(len(mask), *long_runs(imu.stamp_ns, mask, 3.0))

def best(step):
    cpu = wall = 1e9
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        step()
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - w0)
    return cpu, wall

out = {"hours": s.duration_s / 3600.0}
out["read"] = best(lambda: read_session(path))
out["ins"] = best(lambda: run_ins(imu.stamp_ns, imu.specific_force, imu.angular_rate, rest,
                                  9.8167))
out["drive_ins"] = best(lambda: process_drive(s, None, Params(method=INS)))
out["drive_zupt"] = best(lambda: process_drive(s, None, Params(method=ZUPT)))
print(json.dumps(out))
"""


def bench_ins(data: Path, sizes: Sizes, work: Path) -> list[Result]:  # noqa: ARG001
    path = make_drive(data, sizes.read_hours, seed=1)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    child = subprocess.run(
        [sys.executable, "-c", _TIME_CHILD, str(path), str(sizes.repeats)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    )
    t = json.loads(child.stdout)
    per_h = 1.0 / t["hours"]
    sec = f"ins method ({t['hours']:.2f} h drive, 60 Hz, one core: CPU / wall time)"
    full = sizes.read_hours >= 1.0
    cpu = t["ins"][0] * per_h
    out = [
        Result(sec, "read_session, per hour (wall)", t["read"][1] * per_h, "s"),
        Result(
            sec,
            "ins filter + smoother (run_ins), CPU per hour",
            cpu,
            "s",
            "<= 1 s" if full else "",
            cpu <= 1.0 if full else None,
        ),
        Result(sec, "  the same, wall time per hour", t["ins"][1] * per_h, "s"),
        Result(
            sec, "all stages with ins (process_drive), CPU per hour", t["drive_ins"][0] * per_h, "s"
        ),
        Result(
            sec,
            "all stages with zupt (process_drive), CPU per hour",
            t["drive_zupt"][0] * per_h,
            "s",
        ),
        Result(sec, "ins stages / zupt stages", t["drive_ins"][0] / t["drive_zupt"][0], "x"),
        Result(sec, "ins stages / read", t["drive_ins"][0] / t["read"][0], "x"),
    ]
    long = make_drive(data, sizes.long_hours, seed=2)
    child = subprocess.run(
        [sys.executable, "-c", _MEMORY_CHILD, str(long)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    )
    m = json.loads(child.stdout)
    sec = f"ins memory ({sizes.long_hours:g} h drive, peak RSS growth during each step)"
    ratio = m["ins"] / m["arrays"]
    return out + [
        Result(sec, "decoded arrays", m["arrays"] / 1e6, "MB"),
        Result(sec, "run_ins", m["ins"] / 1e6, "MB"),
        Result(sec, "run_ins / arrays", ratio, "x", "<= 3x", ratio <= 3.0),
        Result(sec, "process_drive with ins", m["drive_ins"] / 1e6, "MB"),
        Result(sec, "process_drive with zupt", m["drive_zupt"] / 1e6, "MB"),
    ]
