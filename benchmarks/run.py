"""The benchmark harness: generates its own sessions with the simulator, measures side by side in
one run, and prints absolute figures, ratios and the targets of issue 6. It reports; it never fails
on a slow machine.

    python -m benchmarks            # 1 h and 10 h sessions, a folder of 16 one-hour drives
    python -m benchmarks --quick    # small sizes, to prove the harness works (CI)

Generated sessions are cached in ``benchmarks/_data`` (``--data DIR``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


@dataclass
class Result:
    """One line of the report."""

    section: str
    name: str
    value: float
    unit: str
    target: str = ""
    met: bool | None = None


@dataclass
class Sizes:
    """How much data each measurement uses (hours of 60 Hz IMU + magnetometer)."""

    read_hours: float
    long_hours: float
    folder_drives: int
    folder_hours: float
    repeats: int
    process_repeats: int  # runs of each ``imulog process`` configuration (the best one counts)


FULL = Sizes(
    read_hours=1.0,
    long_hours=10.0,
    folder_drives=16,
    folder_hours=1.0,
    repeats=3,
    process_repeats=2,
)
QUICK = Sizes(
    read_hours=0.05,
    long_hours=0.2,
    folder_drives=4,
    folder_hours=0.05,
    repeats=2,
    process_repeats=1,
)


def best_of(repeats: int, func: Callable[[], object]) -> float:
    """Best wall time (s) of ``repeats`` calls: the least disturbed by the rest of the machine."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        func()
        times.append(time.perf_counter() - t0)
    return min(times)


# --- sessions -------------------------------------------------------------------------------------
def drive_options(hours: float, seed: int):
    """A drive of about ``hours`` with the magnetometer at the IMU rate (the 432,000-message hour)."""
    from imulog.recorder.simulation.scenarios import DriveOptions

    seconds = hours * 3600.0
    stops = max(int(hours * 6), 0)
    static_s = min(120.0, seconds * 0.1)
    moving_s = seconds - static_s - 20.0 - stops * 20.0
    distance = max(moving_s * 0.85 * 60 / 3.6, 200.0)
    return DriveOptions(
        seed=seed,
        mag_rate_hz=None,
        speed_kmh=60.0,
        distance_m=distance,
        static_s=static_s,
        stops=stops,
    )


def make_drive(folder: Path, hours: float, seed: int) -> Path:
    """Simulate (once; cached by size and seed) a drive of about ``hours`` into ``folder``."""
    from imulog.recorder.simulation.output import write_simulation
    from imulog.recorder.simulation.scenarios import simulate_drive

    path = folder / f"drive_{hours:g}h_seed{seed}.mcap"
    if not path.exists():  # written atomically: a run killed half way leaves no cached drive
        write_simulation(simulate_drive(drive_options(hours, seed), name=path.stem), path)
    return path


# --- session read ---------------------------------------------------------------------------------
def reference_read(path: Path) -> dict[str, np.ndarray]:
    """The same arrays through mcap's reader and the ``mcap_ros2`` decoder, one message at a time."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    stamp, acc, gyro, mstamp, mag = [], [], [], [], []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, channel, _m, msg in reader.iter_decoded_messages(
            topics=["/imu/data_raw", "/imu/mag"]
        ):
            t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if channel.topic == "/imu/data_raw":
                a, w = msg.linear_acceleration, msg.angular_velocity
                stamp.append(t)
                acc.append((a.x, a.y, a.z))
                gyro.append((w.x, w.y, w.z))
            else:
                m = msg.magnetic_field
                mstamp.append(t)
                mag.append((m.x, m.y, m.z))
    return {
        "stamp": np.array(stamp),
        "acc": np.array(acc),
        "gyro": np.array(gyro),
        "mstamp": np.array(mstamp),
        "mag": np.array(mag),
    }


def write_arrays_parquet(path: Path, out: Path) -> None:
    """The decoded arrays of ``path`` as one Parquet file (the practical limit of a read)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from imulog.schemas import read_session

    s = read_session(path)
    imu = {"stamp_ns": s.imu.stamp_ns, "log_ns": s.imu.log_ns}
    for i, axis in enumerate("xyz"):
        imu[f"specific_force_{axis}"] = s.imu.specific_force[:, i]
        imu[f"angular_rate_{axis}"] = s.imu.angular_rate[:, i]
    pq.write_table(pa.table(imu), out.with_suffix(".imu.parquet"))
    mag = {"stamp_ns": s.mag.stamp_ns, "log_ns": s.mag.log_ns}
    for i, axis in enumerate("xyz"):
        mag[f"magnetic_field_{axis}"] = s.mag.magnetic_field[:, i]
    pq.write_table(pa.table(mag), out.with_suffix(".mag.parquet"))


def read_parquet(out: Path) -> None:
    import pyarrow.parquet as pq

    for suffix in (".imu.parquet", ".mag.parquet"):
        table = pq.read_table(out.with_suffix(suffix))
        for name in table.column_names:
            table.column(name).to_numpy()


def bench_read(path: Path, hours: float, sizes: Sizes, work: Path) -> list[Result]:
    from imulog.schemas import read_session

    session = read_session(path)
    hours = session.duration_s / 3600  # the session's own length: figures are per hour of data
    n_msgs = len(session.imu) + len(session.mag)
    ours = best_of(sizes.repeats, lambda: read_session(path))
    t0 = time.perf_counter()
    ref = reference_read(path)
    reference = time.perf_counter() - t0
    assert np.array_equal(ref["acc"], session.imu.specific_force), "reader and reference disagree"
    pq_path = work / "arrays"
    write_arrays_parquet(path, pq_path)
    parquet = best_of(sizes.repeats, lambda: read_parquet(pq_path))
    sec = "session read"
    per_h = 1.0 / hours
    return [
        Result(
            sec, f"messages ({hours:.2f} h, {path.stat().st_size / 1e6:.1f} MB)", n_msgs, "msgs"
        ),
        Result(
            sec, "imulog read_session, per hour", ours * per_h, "s", "< 0.25 s", ours * per_h < 0.25
        ),
        Result(sec, "mcap_ros2 reference decoder, per hour", reference * per_h, "s"),
        Result(sec, "pyarrow.parquet.read_table, per hour", parquet * per_h, "s"),
        Result(
            sec, "speed-up vs mcap_ros2", reference / ours, "x", ">= 50x", reference / ours >= 50
        ),
        Result(sec, "imulog / parquet", ours / parquet, "x", "<= 10x", ours / parquet <= 10),
    ]


_RSS_CHILD = """
import json, resource, sys
from imulog.schemas import read_session
def rss_kb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
base = rss_kb()
s = read_session(sys.argv[1])
arrays = sum(a.nbytes for a in (s.imu.stamp_ns, s.imu.log_ns, s.imu.specific_force,
             s.imu.angular_rate, s.mag.stamp_ns, s.mag.log_ns, s.mag.magnetic_field))
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"base_kb": base, "peak_kb": peak, "arrays_bytes": arrays}))
"""


def bench_rss(path: Path, hours: float) -> list[Result]:
    """Peak RSS of a fresh process reading ``path``, against the size of the decoded arrays."""
    out = subprocess.run(
        [sys.executable, "-c", _RSS_CHILD, str(path)], capture_output=True, text=True, check=True
    )
    r = json.loads(out.stdout)
    grown = (r["peak_kb"] - r["base_kb"]) * 1024
    ratio = grown / r["arrays_bytes"]
    sec = f"memory ({hours:g} h session)"
    return [
        Result(sec, "decoded arrays", r["arrays_bytes"] / 1e6, "MB"),
        Result(sec, "peak RSS growth while reading (over the RSS before)", grown / 1e6, "MB"),
        Result(sec, "peak RSS / arrays", ratio, "x", "<= 3x", ratio <= 3),
    ]


# --- report ---------------------------------------------------------------------------------------
def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


def print_table(results: list[Result]) -> None:
    print(f"\nmachine: {machine()}")
    section = None
    for r in results:
        if r.section != section:
            section = r.section
            print(f"\n{section}")
        value = f"{r.value:,.0f}" if r.unit == "msgs" else f"{r.value:.4g}"
        status = "" if r.met is None else ("met" if r.met else "MISSED")
        print(f"  {r.name:<48} {value:>12} {r.unit:<4} {r.target:<10} {status}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (CI): proves it runs")
    parser.add_argument("--data", type=Path, default=HERE / "_data", help="cache of sessions")
    parser.add_argument("--json", type=Path, help="also write the results as JSON here")
    args = parser.parse_args(argv)
    sizes = QUICK if args.quick else FULL
    data = args.data / ("quick" if args.quick else "full")
    work = data / "work"
    work.mkdir(parents=True, exist_ok=True)
    results: list[Result] = []
    print("generating sessions (cached) ...", flush=True)
    one = make_drive(data, sizes.read_hours, seed=1)
    results += bench_read(one, sizes.read_hours, sizes, work)
    long = make_drive(data, sizes.long_hours, seed=2)
    results += bench_rss(long, sizes.long_hours)
    from benchmarks.pipeline import bench_pipeline
    from benchmarks.recorder import bench_recorder

    results += bench_pipeline(data, sizes, work)
    results += bench_recorder(data, sizes, work)
    from benchmarks.noise import bench_noise

    results += bench_noise(data, sizes, work)
    from benchmarks.ins import bench_ins

    results += bench_ins(data, sizes, work)
    print_table(results)
    if args.quick:
        print(
            "\n--quick: sizes too small for the targets (start-up costs dominate); run "
            "python -m benchmarks to judge them."
        )
    if args.json:
        args.json.write_text(json.dumps([dataclasses.asdict(r) for r in results], indent=1))
    shutil.rmtree(work, ignore_errors=True)
