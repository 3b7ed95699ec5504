"""``python -m benchmarks.timeline`` (a developer's tool) runs and accounts for every job."""

from __future__ import annotations

import subprocess
import sys

from imulog.recorder.simulation import DriveOptions, simulate_drive, write_simulation
from tests.conftest import REPO


def test_timeline_lists_every_job_of_a_parallel_run(tmp_path):
    for seed in (1, 2):
        sim = simulate_drive(
            DriveOptions(seed=seed, static_s=10.0, end_static_s=5.0, distance_m=100.0)
        )
        write_simulation(sim, tmp_path / f"drive_{seed}.mcap")
    out = subprocess.run(
        [sys.executable, "-m", "benchmarks.timeline", str(tmp_path), "-j", "2"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert [line.split()[-1] for line in lines[:-1]] == ["1/2", "2/2", "1/2", "2/2"]
    assert [line.split()[3] for line in lines[:-1]] == ["inspect"] * 2 + ["process"] * 2
    assert lines[-1].endswith("summary written, pool shut down")
    assert not list(tmp_path.glob("*/summary.parquet"))  # it wrote into a temporary folder only
