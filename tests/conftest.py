"""Shared fixtures: small sessions built in memory, and where the shared data lives."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import NoReturn

import numpy as np
import pytest

from imulog.schemas import topics
from imulog.schemas.session import (
    DistanceReadings,
    Events,
    ImuFrames,
    MagFrames,
    RawByteBlocks,
    Session,
    SessionMetadata,
    SpeedReadings,
)

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "samples"
SHARED = Path(os.environ.get("IMULOG_SHARED", REPO.parent / "shared"))
CONFORMANCE = SHARED / "tools" / "mcap-conformance" / "check.sh"
T0_NS = 1_718_454_645_500_000_000  # 2024-06-15T12:30:45.5Z


def make_session(n: int = 600, rate_hz: float = 60.0, seed: int = 0) -> Session:
    """A small session with every topic filled, values drawn at random."""
    rng = np.random.default_rng(seed)
    stamp = T0_NS + np.round(np.arange(n) * 1e9 / rate_hz).astype(np.int64)
    log = stamp + rng.integers(1_000_000, 5_000_000, n)
    k = max(n // 60, 2)
    return Session(
        metadata=SessionMetadata(
            kind="drive",
            vehicle="test car",
            sensor="test",
            protocol="test",
            rate_hz=rate_hz,
            latitude_deg=56.95,
            height_m=12.0,
            started_at="2024-06-15T12:30:45.500Z",
            notes="made by a test",
        ),
        imu=ImuFrames(
            stamp, rng.normal([0.1, 0.2, 9.8], 0.05, (n, 3)), rng.normal(0, 0.01, (n, 3)), log
        ),
        mag=MagFrames(stamp, rng.normal([2e-5, 1e-6, -4.5e-5], 1e-7, (n, 3)), log),
        speed={
            topics.SPEEDOMETER: SpeedReadings(
                stamp[::60], rng.uniform(0, 30, len(stamp[::60])), 1 / 3.6, "operator", log[::60]
            ),
            topics.GPS_SPEED: SpeedReadings(
                stamp[5::30], rng.uniform(0, 30, len(stamp[5::30])), 0.0, "nmea"
            ),
        },
        distance={
            topics.ODOMETER: DistanceReadings(
                stamp[[0, -1]], [12_345_600.0, 12_346_300.0], 100.0, "operator"
            )
        },
        events=Events(
            stamp[:: n // 4][:4],
            ["phase", "phase", "note", "gap"],
            ["static", "accelerate", "", "disconnect"],
            ["", "", "text é", "1.5 s"],
        ),
        raw_bytes=RawByteBlocks(
            stamp[::k], "/dev/ttyUSB0", [rng.bytes(int(rng.integers(0, 50))) for _ in stamp[::k]]
        ),
    )


#: CI sets this (``.ci/run`` runs the README's test command with ``IMULOG_CI=1``): there a check
#: whose tool is missing fails instead of skipping, because CI has every tool.
IN_CI = os.environ.get("IMULOG_CI") == "1"


def skip_unless_ci(reason: str) -> NoReturn:
    """Skip the test (a developer's machine may lack a tool), or fail it in CI."""
    if IN_CI:
        pytest.fail(f"{reason} (IMULOG_CI=1: CI must run this check)", pytrace=False)
    pytest.skip(reason)


def conformance(paths: list[Path]) -> subprocess.CompletedProcess:
    """Run Foxglove's reader (shared/tools/mcap-conformance) on ``paths``; skip when it cannot run
    (fail in CI)."""
    if shutil.which("node") is None or shutil.which("npm") is None:
        skip_unless_ci("node/npm not installed: mcap-conformance needs them")
    if not CONFORMANCE.exists():
        skip_unless_ci(f"{CONFORMANCE} not found (shared/ is not beside the repository)")
    return subprocess.run(
        ["bash", str(CONFORMANCE), *map(str, paths)], capture_output=True, text=True, timeout=600
    )
