"""Where the time of ``imulog process -j N`` goes: when each phase ends and each drive is done.

    python -m benchmarks.timeline [FOLDER] [-j N]

Runs :func:`imulog.pipeline.runner.process_folder` on FOLDER (default: the benchmark's folder of
16 one-hour drives, made by ``python -m benchmarks``) into a temporary folder, with the worker pool
the command line uses, and prints the time of every job's end from the progress callback, so
start-up, the inspect phase (hashing), the rounds of drives and the summary can be told apart.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import imulog.cli  # noqa: F401 - sets OPENBLAS_NUM_THREADS as the command does
from benchmarks.run import HERE
from imulog.cli.process import worker_pool
from imulog.pipeline.runner import process_folder


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "folder", nargs="?", type=Path, default=HERE / "_data" / "full" / "folder_16x1h"
    )
    parser.add_argument("-j", "--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    marks: list[tuple[float, str]] = []

    def progress(phase: str, done: int, total: int, result: object) -> None:
        marks.append((time.perf_counter() - t0, f"{phase} {done}/{total}"))

    executor = worker_pool(args.jobs) if args.jobs > 1 else None
    with tempfile.TemporaryDirectory() as out:
        try:
            process_folder(args.folder, out, executor=executor, progress=progress)
        finally:
            if executor is not None:
                executor.shutdown()
        end = time.perf_counter() - t0
    previous = 0.0
    for at, what in marks:
        print(f"{at:7.3f} s  (+{at - previous:.3f})  {what}")
        previous = at
    print(f"{end:7.3f} s  (+{end - previous:.3f})  summary written, pool shut down")


if __name__ == "__main__":
    main()
