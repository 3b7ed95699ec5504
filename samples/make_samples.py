"""Regenerate the committed samples: the paper's sessions, static initialisation shortened.

    python samples/make_samples.py [OUT_DIR]      (default: this folder)

Same as ``imulog simulate paper -o samples --static-time 60 --seed 0``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from imulog.recorder.simulation import simulate_paper, write_simulation

#: Seed of the samples.
SEED = 0
#: Static initialisation of each drive (s): 60 s instead of the paper's 15 min, to keep the files
#: small; a minute at 60 Hz (3600 samples) still fixes the in-run bias to ~3e-4 m/s^2.
STATIC_S = 60.0


def make_samples(out_dir: str | Path) -> list[Path]:
    """Write the sample sessions and their truth tables into ``out_dir``; return the .mcap paths."""
    out_dir = Path(out_dir)
    written = []
    for sim in simulate_paper(seed=SEED, static_s=STATIC_S):
        path, _ = write_simulation(sim, out_dir / f"{sim.name}.mcap")
        written.append(path)
    return written


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent
    for written in make_samples(target):
        print(f"{written} ({written.stat().st_size / 1e6:.1f} MB)")
