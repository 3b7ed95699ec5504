"""Benchmarks of ``imulog record``: CPU use at 60 Hz in real time, and the highest frame rate it
sustains from the emulator (a real pseudo-terminal) without a drop."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.run import Result, Sizes

_TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time (s) of a process so far, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICKS


def frames_session(n: int, seed: int):
    """``n`` frames of 60 Hz data with values in a MEMS IMU's ranges."""
    from imulog.schemas.session import ImuFrames, MagFrames, Session, SessionMetadata

    rng = np.random.default_rng(seed)
    t = 1_700_000_000_000_000_000 + np.round(np.arange(n) * 1e9 / 60).astype(np.int64)
    return Session(
        SessionMetadata(rate_hz=60.0),
        ImuFrames(t, rng.uniform(-20, 20, (n, 3)), rng.uniform(-3, 3, (n, 3))),
        MagFrames(t, rng.uniform(-6e-5, 6e-5, (n, 3))),
    )


def start(session, speedup: float, out: Path):
    """An imucsv emulator at ``speedup`` and ``imulog record`` reading it."""
    from imulog.recorder.simulation.emulator import Emulator, imu_frames

    emu = Emulator(imu_frames(session, "imucsv"), transport="pty", rate=speedup)
    emu.start_serving()
    out.unlink(missing_ok=True)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "imulog.cli",
            "record",
            "-o",
            str(out),
            "--device",
            emu.address,
            "--protocol",
            "imucsv",
            "--clock",
            "device",
            "--quiet",
            "--no-keyboard",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 30
    while not (out.exists() and out.stat().st_size > 2000):
        if time.monotonic() > deadline or proc.poll() is not None:
            raise RuntimeError(f"recorder did not start: {proc.stderr.read().decode()}")
        time.sleep(0.05)
    return emu, proc


def stop(emu, proc) -> None:
    proc.send_signal(signal.SIGINT)
    proc.wait(60)
    emu.stop()


def bench_cpu(seconds: float, work: Path) -> list[Result]:
    session = frames_session(int(60 * (seconds + 20)), seed=1)
    emu, proc = start(session, 1.0, work / "cpu.mcap")
    time.sleep(2.0)  # past start-up
    c0, t0 = cpu_seconds(proc.pid), time.monotonic()
    time.sleep(seconds)
    c1, t1 = cpu_seconds(proc.pid), time.monotonic()
    stop(emu, proc)
    share = 100 * (c1 - c0) / (t1 - t0)
    return [
        Result("recorder", f"CPU at 60 Hz over {t1 - t0:.0f} s", share, "%", "< 2 %", share < 2.0)
    ]


def sustains(speedup: float, real_seconds: float, work: Path) -> tuple[bool, int, int, float]:
    """Record ``real_seconds`` of the emulator at ``speedup`` x 60 Hz: (no drop, recorded, sent,
    the emulator's largest lag behind its schedule in s)."""
    from imulog.schemas import read_session

    n = int(60 * speedup * real_seconds)
    emu, proc = start(frames_session(n, seed=2), speedup, work / "rate.mcap")
    emu.done.wait(real_seconds * 5 + 30)
    time.sleep(1.0)
    stop(emu, proc)
    got = len(read_session(work / "rate.mcap").imu)
    return got == n and emu.max_lag_s < 0.25, got, n, emu.max_lag_s


def bench_rate(speedups: list[float], real_seconds: float, work: Path) -> list[Result]:
    best, notes = 0.0, []
    for speedup in speedups:
        ok, got, n, lag = sustains(speedup, real_seconds, work)
        notes.append(
            Result(
                "recorder",
                f"  {60 * speedup:,.0f} frames/s: {got}/{n} recorded, "
                f"emulator lag {lag * 1000:.0f} ms",
                60 * speedup,
                "f/s",
                "",
                ok,
            )
        )
        if not ok:
            break
        best = 60 * speedup
    head = Result(
        "recorder", "highest rate with no drop (tried)", best, "f/s", ">= 2000", best >= 2000
    )
    return [head, *notes]


def bench_recorder(data: Path, sizes: Sizes, work: Path) -> list[Result]:
    quick = sizes.read_hours < 1
    speedups = [10.0, 50.0] if quick else [10.0, 50.0, 100.0, 200.0, 400.0]
    return bench_cpu(5.0 if quick else 20.0, work) + bench_rate(
        speedups, 2.0 if quick else 4.0, work
    )
