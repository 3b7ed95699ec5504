"""The batch on a Dask cluster and on object storage (issue 16), against real parts: a
``LocalCluster`` of worker processes, and a real S3 API server on localhost (moto's server mode, a
subprocess, reached through s3fs with the credentials and endpoint in the environment as any AWS
client takes them). Outputs are held against ``imulog process -j 1`` on the same sessions: the
same files, the same tables. Without the fleet extra (``pip install -e '.[fleet,fleet-test]'``)
these tests skip, saying why; in CI (``IMULOG_CI=1``) they fail instead.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from imulog.pipeline import columns as cols
from tests.conftest import SAMPLES, skip_unless_ci

#: Four drives of about 8 minutes (a second of work each with --method ins), two vehicles.
DRIVES = 4
BAD = "bad.mcap"


def _have(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


def _process(
    folder: str | Path, out: str | Path, *args: str, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "imulog.cli", "process", str(folder), "-o", str(out), *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )


def _errors(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("imulog: error:")]


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A calibration session, four simulated drives of two vehicles, and a file that is not a
    session."""
    from imulog.recorder.simulation.output import write_simulation
    from imulog.recorder.simulation.scenarios import DriveOptions, simulate_drive

    root = tmp_path_factory.mktemp("fleet") / "in"
    root.mkdir()
    shutil.copy(SAMPLES / "calibration.mcap", root / "calibration.mcap")
    for k in range(DRIVES):
        opts = DriveOptions(
            seed=k,
            speed_kmh=60.0,
            distance_m=8000.0,
            static_s=30.0,
            stops=2,
            mag_rate_hz=None,
            started_at=f"2010-05-1{k + 1}T10:00:00Z",
        )
        sim = simulate_drive(opts, name=f"drive_{k}")
        sim.session.metadata = dataclasses.replace(
            sim.session.metadata, vehicle=("car A", "car B")[k % 2]
        )
        write_simulation(sim, root / f"car{k % 2}" / f"drive_{k}.mcap")
    (root / BAD).write_bytes(b"\x89MCAP0\r\n" + os.urandom(3000))
    return root


@pytest.fixture(scope="module")
def reference(folder: Path) -> Path:
    """``imulog process -j 1``: what every other run must equal."""
    out = folder.parent / "reference"
    proc = _process(folder, out, "-j", "1")
    assert proc.returncode == 1, proc.stderr  # the bad file
    return out


def _tables(out: Path) -> dict[str, Any]:
    return {p.relative_to(out).as_posix(): pq.read_table(p) for p in sorted(out.rglob("*.parquet"))}


def _moved(table: Any, old: str, new: str) -> Any:
    """``table`` with ``old`` replaced by ``new`` in its string columns (the sessions' place)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    for i, field in enumerate(table.schema):
        if pa.types.is_string(field.type):
            column = pc.replace_substring(table.column(i), old, new)
            table = table.set_column(i, field, column)
    return table


def _assert_same_outputs(out: Path, reference: Path, moved: tuple[str, str] | None = None) -> None:
    """Every output of ``reference`` is in ``out`` and holds the same table, key-value metadata
    included, and ``out`` has no other file and no temporary. ``moved = (url, folder)``: the
    sessions were at ``url``, not in ``folder``: the columns that name them say so, and the
    key-value metadata (which names them too) is not compared."""
    ref, got = _tables(reference), _tables(out)
    assert sorted(got) == sorted(ref)
    assert [p for p in out.rglob("*") if p.name.endswith(".tmp")] == []
    for name, table in ref.items():
        other = got[name]
        if moved is not None:
            other = _moved(other, *moved).replace_schema_metadata(None)
            table = table.replace_schema_metadata(None)
        assert other.equals(table, check_metadata=True), name


# ---- the servers ---------------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def s3_env() -> Iterator[dict[str, str] | None]:
    """A moto S3 server on localhost (``None`` without moto), and the environment any AWS client
    (s3fs, botocore) takes its endpoint and credentials from; set for this process and the
    workers it starts."""
    if not (_have("moto") and _have("flask") and _have("s3fs")):
        yield None
        return
    port = _free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    env = {
        "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}",
        "AWS_ACCESS_KEY_ID": "testing",
        "AWS_SECRET_ACCESS_KEY": "testing",
        "AWS_DEFAULT_REGION": "us-east-1",
    }
    deadline = time.monotonic() + 60
    while True:  # wait until it answers
        try:
            urllib.request.urlopen(env["AWS_ENDPOINT_URL"], timeout=1).close()
            break
        except OSError:
            if server.poll() is not None or time.monotonic() > deadline:
                server.kill()
                pytest.fail("the moto server did not start", pytrace=False)
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield env
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        server.terminate()
        server.wait(timeout=30)


@pytest.fixture(scope="module")
def cluster(s3_env: dict[str, str] | None) -> Iterator[Any]:
    """A running Dask scheduler with two worker processes (its client): the ``tcp://`` cluster a
    fleet would have. Started after the S3 environment is set, so its workers have it."""
    if not _have("distributed"):
        skip_unless_ci("distributed is not installed (pip install -e '.[fleet,fleet-test]')")
    from distributed import Client, LocalCluster

    local = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(local)
    try:
        yield client
    finally:
        client.close()
        local.close()


def _s3(s3_env: dict[str, str] | None) -> Any:
    if s3_env is None:
        skip_unless_ci(
            "moto[server] or s3fs is not installed (pip install -e '.[fleet,fleet-test]')"
        )
    import s3fs

    return s3fs.S3FileSystem(use_listings_cache=False)


# ---- a cluster -----------------------------------------------------------------------------------
def test_local_cluster_equals_one_job(folder: Path, reference: Path, tmp_path: Path) -> None:
    """``--scheduler local:2``: a LocalCluster started and stopped by the command; the same
    files and tables as ``-j 1`` (metadata included), the bad file reported in one line and the
    rest done; a re-run finds every drive up to date."""
    if not _have("distributed"):
        skip_unless_ci("distributed is not installed (pip install -e '.[fleet,fleet-test]')")
    out = tmp_path / "out"
    proc = _process(folder, out, "--scheduler", "local:2")
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    errors = _errors(proc.stderr)
    assert len(errors) == 1 and BAD in errors[0], proc.stderr
    assert f"{DRIVES} drive(s)" in proc.stdout and f"({DRIVES} processed" in proc.stdout
    _assert_same_outputs(out, reference)
    again = _process(folder, out, "--scheduler", "local:2")
    assert f"(0 processed, {DRIVES} up to date)" in again.stdout, again.stdout


def _executing(dask_worker: Any) -> list[str]:
    """The keys of the tasks a worker is running now."""
    return [str(ts.key) for ts in dask_worker.state.executing]


def test_a_worker_killed_mid_job(
    cluster: Any, folder: Path, reference: Path, tmp_path: Path
) -> None:
    """A worker process killed (SIGKILL, by its PID) while it processes a drive: Dask runs that
    job again on another worker, the run ends as if nothing happened (every output complete,
    equal to -j 1, no temporary left)."""
    out = tmp_path / "out"
    address = cluster.scheduler.address
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "imulog.cli",
            "process",
            str(folder),
            "-o",
            str(out),
            "--scheduler",
            address,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    killed = None
    deadline = time.monotonic() + 120
    try:
        while killed is None and run.poll() is None and time.monotonic() < deadline:
            for worker, keys in cluster.run(_executing).items():  # wait for a drive job to run
                jobs = [k for k in keys if k.startswith("drive_job-")]
                if jobs:
                    pid = cluster.run(os.getpid, workers=[worker])[worker]
                    os.kill(pid, signal.SIGKILL)
                    killed = (jobs[0], pid)
                    break
        stdout, stderr = run.communicate(timeout=300)
    finally:
        with contextlib.suppress(ProcessLookupError):
            run.kill()
    assert killed is not None, "no drive job was seen running"
    key, pid = killed
    assert run.returncode == 1, stderr
    errors = _errors(stderr)
    assert len(errors) == 1 and BAD in errors[0], stderr
    assert f"({DRIVES} processed, 0 up to date)" in stdout
    # the scheduler ran the killed job a second time, to the end
    story = cluster.run_on_scheduler(
        lambda dask_scheduler, key=key: [str(s[2]) for s in dask_scheduler.story(key)]
    )
    assert story.count("processing") >= 2 and "memory" in story, story
    assert pid not in cluster.run(os.getpid).values()
    _assert_same_outputs(out, reference)


def test_progress_as_each_future_completes(cluster: Any, folder: Path, tmp_path: Path) -> None:
    """The runner on the cluster's executor reports each job as it ends: counts 1..n per phase,
    each result with it, the bad file failed and named."""
    from imulog.pipeline.cluster import DaskExecutor
    from imulog.pipeline.params import Params
    from imulog.pipeline.report import FAILED
    from imulog.pipeline.runner import process_folder

    ticks: list[tuple[str, int, int, str | None]] = []
    report = process_folder(
        folder,
        tmp_path / "out",
        Params(method="zupt"),
        executor=DaskExecutor(cluster),
        progress=lambda phase, done, total, res: ticks.append(
            (phase, done, total, res and res.drive_id)
        ),
    )
    for phase, n in (("inspect", DRIVES + 2), ("calibrate", 1), ("process", DRIVES)):
        got = [t for t in ticks if t[0] == phase]
        assert [(t[1], t[2]) for t in got] == [(k, n) for k in range(1, n + 1)], ticks
    assert sorted(t[3] for t in ticks if t[0] == "process") == sorted(
        f"car{k % 2}/drive_{k}" for k in range(DRIVES)
    )
    assert [(r.drive_id, r.status) for r in report.failed] == [("bad", FAILED)]
    assert BAD in report.failed[0].reason


def test_a_job_that_kills_every_worker_is_reported(cluster: Any) -> None:
    """A job whose workers all die (here: the scheduler allows no second try) comes back as a
    worker that died, the runner's one line for it, not as Dask's exception."""
    import concurrent.futures as cf

    from imulog.pipeline.cluster import DaskExecutor
    from imulog.pipeline.runner import _reason

    allowed = cluster.run_on_scheduler(lambda dask_scheduler: dask_scheduler.allowed_failures)
    cluster.run_on_scheduler(lambda dask_scheduler: setattr(dask_scheduler, "allowed_failures", 0))
    try:
        future = DaskExecutor(cluster).submit(os._exit, 13)
        err = future.exception(timeout=120)
    finally:
        cluster.run_on_scheduler(
            lambda dask_scheduler, n=allowed: setattr(dask_scheduler, "allowed_failures", n)
        )
    assert isinstance(err, cf.BrokenExecutor), err
    assert _reason(err, "s3://b/x.mcap") == (
        "s3://b/x.mcap: worker process died (out of memory or killed?)"
    )
    cluster.wait_for_workers(2, timeout=60)  # the nanny restarted it


# ---- object storage ------------------------------------------------------------------------------
def test_s3_in_and_out_on_the_cluster(
    cluster: Any, s3_env: dict[str, str] | None, folder: Path, reference: Path, tmp_path: Path
) -> None:
    """Sessions read from and results written to s3:// (a real S3 API), on the cluster's
    workers: the same tables as -j 1 on the local folder (less the columns that name the
    session's place), no temporary key left, a stale one from a killed run removed; a re-run is
    all up to date and rewrites nothing; the bad file reported by its URL."""
    fs = _s3(s3_env)
    fs.mkdir("fleet-test")
    fs.put(str(folder) + "/", "fleet-test/in/", recursive=True)
    fs.pipe_file("fleet-test/out/car0/drive_0/.comparison.parquet.dead.tmp", b"half")
    proc = _process(
        "s3://fleet-test/in", "s3://fleet-test/out", "--scheduler", cluster.scheduler.address
    )
    assert proc.returncode == 1, proc.stderr
    errors = _errors(proc.stderr)
    assert len(errors) == 1 and f"s3://fleet-test/in/{BAD}: " in errors[0], proc.stderr
    assert "/tmp" not in errors[0]  # not the temporary copy's name
    assert f"({DRIVES} processed, 0 up to date)" in proc.stdout, proc.stdout
    keys = fs.find("fleet-test/out", detail=True)
    assert [k for k in keys if k.endswith(".tmp")] == []
    got = tmp_path / "got"
    fs.get("fleet-test/out/", str(got) + "/", recursive=True)
    _assert_same_outputs(got, reference, moved=("s3://fleet-test/in", str(folder)))
    summary = pq.read_table(got / "summary.parquet")
    assert all(
        s.startswith("s3://fleet-test/in/car") for s in summary[cols.SOURCE_FILE].to_pylist()
    )
    # again, in this process (-j 1): every drive up to date, nothing written
    again = _process("s3://fleet-test/in", "s3://fleet-test/out", "-j", "1")
    assert f"(0 processed, {DRIVES} up to date)" in again.stdout, again.stdout + again.stderr
    after = fs.find("fleet-test/out", detail=True)
    changed = [
        k
        for k in keys
        if k != "fleet-test/out/summary.parquet" and after[k]["ETag"] != keys[k]["ETag"]
    ]
    assert changed == [] and sorted(after) == sorted(keys)


def test_s3_errors_are_one_line(s3_env: dict[str, str] | None, tmp_path: Path) -> None:
    """A bucket that is not there, as input and as output, and a store without credentials:
    one line naming the URL and what is wrong, exit code 2, no traceback."""
    _s3(s3_env)
    (tmp_path / "in").mkdir()
    missing = _process("s3://no-such-bucket/drives", tmp_path / "out", "-j", "1")
    assert missing.returncode == 2 and "Traceback" not in missing.stderr
    assert _errors(missing.stderr) == [
        "imulog: error: s3://no-such-bucket/drives: no such "
        "folder (The specified bucket does not exist)"
    ], missing.stderr
    shutil.copy(SAMPLES / "drive_40kmh.mcap", tmp_path / "in" / "drive.mcap")
    nowhere = _process(tmp_path / "in", "s3://no-such-bucket/results", "-j", "1")
    assert nowhere.returncode == 2 and "Traceback" not in nowhere.stderr
    assert "s3://no-such-bucket/results: cannot write there" in nowhere.stderr, nowhere.stderr
    env = {k: v for k, v in os.environ.items() if not k.startswith("AWS_")}
    env.update(
        AWS_ENDPOINT_URL=s3_env["AWS_ENDPOINT_URL"],
        AWS_CONFIG_FILE=os.devnull,
        AWS_SHARED_CREDENTIALS_FILE=os.devnull,
    )
    anonymous = _process("s3://fleet-test/in", tmp_path / "out", "-j", "1", env=env)
    assert anonymous.returncode == 2 and "Traceback" not in anonymous.stderr
    assert len(_errors(anonymous.stderr)) == 1 and "credentials" in anonymous.stderr.lower(), (
        anonymous.stderr
    )
