"""The batch on a Dask cluster next to the local process pool (issue 16), and what a fleet would
take.

    python -m benchmarks.fleet              # 64 one-hour drives: -j 2 and --scheduler local:2
    python -m benchmarks.fleet --quick      # 4 drives of 3 minutes: proves the harness runs
    python -m benchmarks.fleet --drives 16 --hours 0.5 --fleet 10000 --workers 8 64 512
    python -m benchmarks.fleet --demo DIR   # the small fleet of docs/fleet.md (measures nothing)

It runs ``imulog process FOLDER -o OUT`` as a user does (a new interpreter each time, start-up
included) with ``-j 2`` (the fork-server process pool) and with ``--scheduler local:2`` (a Dask
``LocalCluster`` of two worker processes started and stopped by the command), each into an empty
folder, and checks that both wrote the same tables. The difference is the engine's overhead, in
seconds and in % of the ``-j 2`` run. Then, on a LocalCluster of its own, it measures what the
scheduler costs per task (no-op tasks through the same executor the runner uses), and from the
measured cost of a drive estimates the wall time of a ``--fleet``-drive batch on N workers:

    T(N) = T_start + max(n * c / N, n * k * o)

with ``c`` the worker-seconds of one drive (all its jobs, from the ``-j 2`` run), ``k`` the tasks
per drive (2: inspect, process), ``o`` the scheduler's seconds per task (it handles them one at a
time: with many workers it is the limit) and ``T_start`` the fixed cost of a run (the
``local:2`` run on a folder of one 1-minute drive). What it leaves out, and says so: moving each session from the
store to its worker (for S3, bandwidth per worker), the client's footer reads on a re-run, and
workers of another speed than this machine's cores.

Sessions are generated once (the simulator, as ``benchmarks.run`` makes them) and cached in
``benchmarks/_data``. It reports; it never fails on a slow machine, nor when ``distributed`` is
not installed (it says so and measures nothing).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.run import HERE, Result, make_drive, print_table

#: Tasks per drive in the model: the inspection (hash, head) and the processing.
TASKS_PER_DRIVE = 2
#: The fleet of docs/fleet.md: (vehicle, sensor, drift of the sensor's z bias in m/s^2 per week).
DEMO_VEHICLES = (("van-01", "MN-101", 0.0), ("van-02", "MN-102", 0.0), ("car-03", "MN-103", 0.004))
DEMO_WEEKS = 8
#: ... and a sensor swapped without a new calibration: (vehicle, from week, the new sensor).
DEMO_SWAP = ("van-02", 6, "MN-104")


def demo_fleet(folder: Path, weeks: int = DEMO_WEEKS) -> list[Path]:
    """The small fleet that docs/fleet.md queries: per vehicle of :data:`DEMO_VEHICLES` a
    calibration session of its sensor on 2024-03-01, then one drive a week for ``weeks`` weeks
    (4 km at 50 km/h, two stops, three turns), the sensor's bias as calibrated plus its drift
    times the weeks since (no day-to-day turn-on offset: the drift is all there is to see); in
    :data:`DEMO_SWAP`'s vehicle another sensor from its week on, which no session calibrated."""
    import dataclasses
    from datetime import UTC, datetime, timedelta

    from imulog.recorder.simulation.options import CalibrationOptions, DriveOptions
    from imulog.recorder.simulation.output import write_simulation
    from imulog.recorder.simulation.scenarios import simulate_calibration, simulate_drive
    from imulog.recorder.simulation.sensor_model import SensorParameters

    paths = []
    start = datetime(2024, 3, 4, 8, 0, tzinfo=UTC)
    for v, (vehicle, sensor, drift) in enumerate(DEMO_VEHICLES):
        base = SensorParameters(turn_on_bias_sigma=(0.0, 0.0, 0.0))
        sims = [
            (
                "calibration",
                sensor,
                simulate_calibration(
                    CalibrationOptions(
                        seed=v,
                        sensor=base,
                        started_at="2024-03-01T08:00:00Z",
                        repetitions=2,
                        hold_s=20.0,
                    )
                ),
            )
        ]
        for w in range(weeks):
            bias = (base.bias[0], base.bias[1], base.bias[2] + drift * w)
            when = (start + timedelta(days=7 * w, hours=v)).strftime("%Y-%m-%dT%H:%M:%SZ")
            opts = DriveOptions(
                seed=100 * v + w,
                sensor=dataclasses.replace(base, bias=bias),
                started_at=when,
                speed_kmh=50.0,
                distance_m=4000.0,
                static_s=30.0,
                stops=2,
                turns=3,
                mag_rate_hz=None,
            )
            swapped = vehicle == DEMO_SWAP[0] and w >= DEMO_SWAP[1]
            sims.append(
                (
                    f"{when[:10]}",
                    DEMO_SWAP[2] if swapped else sensor,
                    simulate_drive(opts, name=vehicle),
                )
            )
        for name, which, sim in sims:
            sim.session.metadata = dataclasses.replace(
                sim.session.metadata, vehicle=vehicle, sensor=which
            )
            path = folder / vehicle / f"{name}.mcap"
            write_simulation(sim, path)
            paths.append(path)
    return paths


def _generate(folder: Path, drives: int, hours: float) -> list[Path]:
    """``drives`` simulated drives of ``hours`` each in ``folder`` (made once, two at a time)."""
    with cf.ProcessPoolExecutor(2) as pool:
        paths = list(
            pool.map(
                make_drive, [folder] * drives, [hours] * drives, [1000 + k for k in range(drives)]
            )
        )
    for leftover in folder.glob(".*"):
        leftover.unlink()
    return paths


def run_process(folder: Path, out: Path, *engine: str) -> float:
    """Wall time (s) of ``imulog process FOLDER -o OUT ENGINE...`` into an empty ``OUT``."""
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "imulog.cli", "process", str(folder), "-o", str(out), *engine],
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - t0


def same_tables(a: Path, b: Path) -> bool:
    """Whether two output folders hold the same Parquet files with the same tables."""
    import pyarrow.parquet as pq

    names = sorted(p.relative_to(a) for p in a.rglob("*.parquet"))
    if names != sorted(p.relative_to(b) for p in b.rglob("*.parquet")):
        return False
    return all(pq.read_table(a / n).equals(pq.read_table(b / n)) for n in names)


def _noop() -> None:
    return None


def task_overhead(tasks: int) -> tuple[float, float]:
    """Seconds per no-op task on a LocalCluster of two worker processes: through
    :class:`imulog.pipeline.cluster.DaskExecutor` and ``concurrent.futures.as_completed`` (what
    the runner does), and through ``client.map`` (Dask's own fastest path)."""
    from distributed import Client, LocalCluster, wait

    from imulog.pipeline.cluster import DaskExecutor

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        executor = DaskExecutor(client)
        list(cf.as_completed([executor.submit(_noop) for _ in range(50)]))  # warm up
        t0 = time.perf_counter()
        list(cf.as_completed([executor.submit(_noop) for _ in range(tasks)]))
        ours = (time.perf_counter() - t0) / tasks
        t0 = time.perf_counter()
        wait(client.map(lambda k: k, range(tasks), pure=False))
        raw = (time.perf_counter() - t0) / tasks
    return ours, raw


def bench_fleet(
    drives: int,
    hours: float,
    data: Path,
    fleet: int,
    workers: list[int],
    tasks: int,
    repeats: int = 1,
) -> list[Result]:
    folder = data / f"fleet_{drives}x{hours:g}h"
    print(f"sessions: {drives} drives of {hours:g} h in {folder} ...", file=sys.stderr)
    _generate(folder, drives, hours)
    size = sum(p.stat().st_size for p in folder.glob("*.mcap")) / 1e9
    work = Path(tempfile.mkdtemp(prefix="imulog-fleet-bench-"))
    try:
        tiny = work / "tiny"  # the fixed cost: a folder of one 1-minute sample drive
        tiny.mkdir()
        shutil.copy(HERE.parent / "samples" / "drive_40kmh.mcap", tiny / "drive.mcap")
        j2s, local2s = [], []
        for k in range(repeats):  # in turn, so that a busy spell of the machine hits both
            print(f"imulog process -j 2 ({k + 1}/{repeats}) ...", file=sys.stderr)
            j2s.append(run_process(folder, work / "j2", "-j", "2"))
            print(f"imulog process --scheduler local:2 ({k + 1}/{repeats}) ...", file=sys.stderr)
            local2s.append(run_process(folder, work / "local2", "--scheduler", "local:2"))
        j2, local2 = min(j2s), min(local2s)  # the least disturbed run of each
        same = same_tables(work / "j2", work / "local2")
        start_j2 = run_process(tiny, work / "t1", "-j", "2")
        start_local2 = run_process(tiny, work / "t2", "--scheduler", "local:2")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"scheduler overhead ({tasks} no-op tasks) ...", file=sys.stderr)
    ours, raw = task_overhead(tasks)
    per_drive = (j2 - start_j2) * 2 / drives  # worker-seconds of one drive (two workers)
    sec = (
        f"imulog process, {drives} drives x {hours:g} h ({size:.2f} GB), this machine, "
        f"best of {repeats}"
    )
    results = [
        Result(sec, "-j 2 (process pool)", j2, "s"),
        Result(sec, "--scheduler local:2 (Dask LocalCluster)", local2, "s"),
        Result(sec, "  the slowest run of -j 2", max(j2s), "s"),
        Result(sec, "  the slowest run of local:2", max(local2s), "s"),
        Result(sec, "engine overhead, local:2 - (-j 2)", local2 - j2, "s"),
        Result(sec, "engine overhead, in % of the -j 2 run", 100 * (local2 - j2) / j2, "%"),
        Result(sec, "same tables from both", float(same), "bool", "== 1", same),
        Result(sec, "fixed cost of a run, -j 2 (one 1-min drive)", start_j2, "s"),
        Result(sec, "fixed cost of a run, local:2 (one 1-min drive)", start_local2, "s"),
        Result(sec, "one drive, worker-seconds (from -j 2)", per_drive, "s"),
        Result(sec, "  per hour of data", per_drive / hours, "s"),
    ]
    sec = "Dask scheduler, per task (LocalCluster, 2 workers)"
    results += [
        Result(sec, "through DaskExecutor + as_completed", ours * 1e3, "ms"),
        Result(sec, "through client.map (Dask alone)", raw * 1e3, "ms"),
        Result(sec, "tasks per drive (inspect, process)", TASKS_PER_DRIVE, ""),
    ]
    sec = (
        f"estimate: {fleet:,} drives of {hours:g} h, T = {start_local2:.1f} s + max(n c / N, n k o)"
    )
    for n_workers in workers:
        compute = fleet * per_drive / n_workers
        scheduler = fleet * TASKS_PER_DRIVE * ours
        total = start_local2 + max(compute, scheduler)
        bound = "scheduler-bound" if scheduler > compute else "worker-bound"
        results.append(Result(sec, f"N = {n_workers} workers ({bound})", total / 3600, "h"))
    saturate = per_drive / (TASKS_PER_DRIVE * ours)
    results.append(Result(sec, "workers at which the scheduler is the limit", saturate, ""))
    return results


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 drives of 3 minutes")
    parser.add_argument("--drives", type=int, default=None, help="drives (default 64)")
    parser.add_argument("--hours", type=float, default=None, help="hours each (default 1)")
    parser.add_argument("--fleet", type=int, default=10_000, help="drives of the estimate")
    parser.add_argument(
        "--workers",
        type=int,
        nargs="+",
        default=[2, 8, 32, 128, 512, 2048],
        help="worker counts of the estimate",
    )
    parser.add_argument("--data", type=Path, default=HERE / "_data", help="session cache")
    parser.add_argument(
        "--repeats",
        type=int,
        default=None,
        help="runs of each (the best counts; default 2, --quick 1)",
    )
    parser.add_argument(
        "--demo",
        type=Path,
        metavar="DIR",
        help="write the fleet of docs/fleet.md into DIR and stop",
    )
    args = parser.parse_args(argv)
    if args.demo is not None:
        print(f"{len(demo_fleet(args.demo))} sessions in {args.demo}")
        return
    try:
        import distributed  # noqa: F401
    except ImportError:
        print("distributed is not installed (pip install 'imulog[fleet]'): nothing measured")
        return
    drives = args.drives or (4 if args.quick else 64)
    hours = args.hours or (0.05 if args.quick else 1.0)
    results = bench_fleet(
        drives,
        hours,
        args.data,
        args.fleet,
        args.workers,
        tasks=200 if args.quick else 2000,
        repeats=args.repeats or (1 if args.quick else 2),
    )
    print_table(results)


if __name__ == "__main__":
    main()
