"""Sessions and results at URLs (issue 16) through fsspec's ``file://`` store (the same code path
as ``s3://`` and ``gs://``, less the network: tests/test_fleet.py has a real S3 API), and the
one-line errors when the fleet extra, or a store's package, is missing (simulated by making its
import fail in a fresh interpreter: these run with or without the extra)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from imulog.pipeline import storage
from tests.conftest import SAMPLES, skip_unless_ci


def _imulog(*args: str, block: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    """``imulog ARGS`` in a new interpreter in which importing each of ``block`` fails."""
    code = (
        "import sys\n"
        + "".join(f"sys.modules[{m!r}] = None\n" for m in block)
        + "from imulog.cli.main import cli\ncli()\n"
    )
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120
    )


@pytest.fixture()
def day(tmp_path: Path) -> Path:
    root = tmp_path / "in"
    root.mkdir()
    for name in ("calibration.mcap", "drive_40kmh.mcap", "drive_60kmh.mcap"):
        shutil.copy(SAMPLES / name, root / name)
    (root / "bad.mcap").write_bytes(b"not a session")
    return root


def test_file_urls_equal_local_paths(day: Path, tmp_path: Path) -> None:
    """``file://`` in and out, two jobs: the same outputs as -j 1 on the local paths (the
    columns naming a session say its URL), the bad file reported by its URL, no temporary left;
    a re-run is all up to date."""
    try:
        import fsspec  # noqa: F401
    except ImportError:
        skip_unless_ci("fsspec is not installed (pip install -e '.[fleet]')")
    local, remote = tmp_path / "local", tmp_path / "remote"
    first = _imulog("process", str(day), "-o", str(local), "-j", "1", "--method", "zupt")
    assert first.returncode == 1, first.stderr
    url = f"file://{day}"
    got = _imulog("process", url, "-o", f"file://{remote}", "-j", "2", "--method", "zupt")
    assert got.returncode == 1, got.stderr
    errors = [x for x in got.stderr.splitlines() if x.startswith("imulog: error:")]
    assert len(errors) == 1 and errors[0].startswith(f"imulog: error: {url}/bad.mcap: "), errors
    names = sorted(p.relative_to(local).as_posix() for p in local.rglob("*.parquet"))
    assert sorted(p.relative_to(remote).as_posix() for p in remote.rglob("*.parquet")) == names
    assert not [p for p in remote.rglob("*") if p.name.endswith(".tmp")]
    for name in names:
        ref = pq.read_table(local / name).replace_schema_metadata(None).to_pylist()
        out = pq.read_table(remote / name).replace_schema_metadata(None).to_pylist()
        moved = [
            {k: v.replace(url, str(day)) if isinstance(v, str) else v for k, v in r.items()}
            for r in out
        ]
        assert moved == ref, name
    again = _imulog("process", url, "-o", f"file://{remote}", "-j", "1", "--method", "zupt")
    assert "0 processed, 2 up to date" in again.stdout, again.stdout + again.stderr


def test_missing_packages_are_one_line(day: Path, tmp_path: Path) -> None:
    """Without distributed, fsspec or a store's package: one line naming the option or URL and
    what to install, exit code 2."""
    cases = [
        (
            ("process", str(day), "-o", str(tmp_path / "o"), "--scheduler", "local:2"),
            ("distributed",),
            "imulog: error: --scheduler local:2: needs the distributed package: pip install "
            "'imulog[fleet]'",
        ),
        (
            ("process", "s3://bucket/drives", "-o", str(tmp_path / "o")),
            ("fsspec",),
            "imulog: error: s3://bucket/drives: reading or writing URLs needs fsspec: pip install "
            "'imulog[fleet]'",
        ),
        (
            ("process", str(day), "-o", "s3://bucket/results"),
            ("s3fs",),
            "imulog: error: s3://bucket/results: s3:// URLs need s3fs: pip install 'imulog[fleet]'",
        ),
        (
            ("process", "gs://bucket/drives", "-o", str(tmp_path / "o")),
            ("gcsfs",),
            "imulog: error: gs://bucket/drives: gs:// URLs need gcsfs: pip install gcsfs",
        ),
    ]
    try:
        import fsspec  # noqa: F401
    except ImportError:  # then every URL says that first
        cases = [
            (
                args,
                block,
                line
                if block != ("s3fs",) and block != ("gcsfs",)
                else f"{': '.join(line.split(': ')[:3])}: reading or writing URLs needs "
                "fsspec: pip install 'imulog[fleet]'",
            )
            for args, block, line in cases
        ]
    for args, block, line in cases:
        proc = _imulog(*args, block=block)
        assert proc.returncode == 2, (args, proc.stdout, proc.stderr)
        assert proc.stderr.strip() == line, proc.stderr


def test_bad_scheduler_options(day: Path, tmp_path: Path) -> None:
    """A malformed address, -j with --scheduler, a calibration at a URL: one line each."""
    for args, text in (
        (("--scheduler", "somewhere"), "--scheduler somewhere: give tcp://HOST:PORT"),
        (("--scheduler", "local:0"), "--scheduler local:0: give tcp://HOST:PORT"),
        (("--scheduler", "local:2", "-j", "2"), "-j: give -j N (processes here) or --scheduler"),
        (
            ("--calibration", "s3://bucket/cal.mcap"),
            "--calibration s3://bucket/cal.mcap: give a local file",
        ),
    ):
        proc = _imulog("process", str(day), "-o", str(tmp_path / "o"), *args)
        assert proc.returncode == 2 and proc.stderr.startswith(f"imulog: error: {text}"), (
            proc.stderr
        )
        assert len(proc.stderr.strip().splitlines()) == 1


def test_store_paths() -> None:
    """URLs join and split as the runner needs; a local path is never taken for one."""
    p = storage.StorePath("s3://bucket/out/") / "day1/drive_a" / "comparison.parquet"
    assert str(p) == "s3://bucket/out/day1/drive_a/comparison.parquet"
    assert (p.name, p.suffix, p.stem) == ("comparison.parquet", ".parquet", "comparison")
    assert str(p.parent) == "s3://bucket/out/day1/drive_a"
    assert str(p.with_name("x.parquet")) == "s3://bucket/out/day1/drive_a/x.parquet"
    assert str(storage.StorePath("file:///tmp/out") / "a") == "file:///tmp/out/a"
    assert storage.is_url("gs://b/x") and storage.is_url(p)
    assert not storage.is_url(Path("s3://b/x")) and not storage.is_url("results/s3:x")
    assert isinstance(storage.as_path("results"), Path)
