"""The batch on a Dask cluster: ``imulog process --scheduler tcp://host:8786`` (a running
scheduler) or ``--scheduler local:N`` (a ``LocalCluster`` of N worker processes, one thread each,
started and stopped by the command).

:func:`dask_executor` gives a ``concurrent.futures.Executor`` (:class:`DaskExecutor`, on top of
``Client.get_executor()``) that :func:`imulog.pipeline.runner.process_folder` runs its jobs on, as
it does on a process pool: the same jobs, the same outputs, the same skip rule, progress as each
future completes. What happens when something goes wrong:

- a job whose file is bad (an :class:`ImulogError`) comes back as a failure of that file, not
  retried (it would fail again), and the other jobs go on;
- a worker that dies mid-job (killed, out of memory): the scheduler runs its jobs again on the
  other workers (Dask's ``distributed.scheduler.allowed-failures``, 3 by default: a job whose
  workers died more often than that is reported failed, "worker process died", so that one
  file that kills every worker cannot take the cluster down); the job it was doing had written
  nothing but temporaries (every output is written atomically), which the rerun removes;
- any other exception in a job (a store that did not answer) is retried by Dask up to
  :data:`RETRIES` times, on any worker, before the file is reported failed.

``distributed`` is the ``fleet`` extra (``pip install 'imulog[fleet]'``); without it
:func:`dask_executor` says so in one line. On a remote cluster the workers need imulog (with the
extra) installed, and the sessions and ``OUT`` must be at URLs every worker can reach (or on a
shared file system).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import os
import re
import uuid
from collections.abc import Callable, Iterator
from typing import Any

from imulog.pipeline.errors import PipelineError
from imulog.schemas.errors import ImulogError

try:
    import dask
    from distributed import Client, LocalCluster, WorkerPlugin
    from distributed.scheduler import KilledWorker
except ImportError:  # the fleet extra is not installed: dask_executor says so
    Client = LocalCluster = KilledWorker = None  # type: ignore[assignment,misc]
    WorkerPlugin = object  # type: ignore[assignment,misc]

#: Retries of a job that raised something other than an ImulogError (a worker's death is not
#: counted here: the scheduler reschedules those jobs itself).
RETRIES = 2
#: Seconds to wait for a remote scheduler to answer.
CONNECT_TIMEOUT_S = 30
_LOCAL = re.compile(r"^local:(\d+)$")
_SPAWN_ENVIRON = "distributed.nanny.pre-spawn-environ"


def _worker_environ() -> dict[str, Any]:
    """The environment of the ``local:N`` workers: Dask's, less ``MALLOC_TRIM_THRESHOLD_``. Dask
    sets it so that workers holding many small results give memory back; it also turns off
    glibc's adaptive mmap threshold, so that every large array of a drive is a fresh mmap (its
    pages faulted in anew): measured on 16 one-hour drives, 4.5 s of system time instead of 2.2 s.
    A drive job holds one drive and returns a few kB."""
    environ = dict(dask.config.get(_SPAWN_ENVIRON, default={}) or {})
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    return environ


class ClusterError(PipelineError):
    """A ``--scheduler`` that cannot be used: names it and what is wrong."""


def check_address(address: str) -> str:
    """``address`` when it is ``local:N`` (N >= 1) or ``scheme://host:port``.

    Raises:
        ClusterError: it is neither.
    """
    m = _LOCAL.match(address)
    if (m and int(m.group(1)) >= 1) or re.match(r"^[a-z][a-z0-9+.\-]*://\S+$", address):
        return address
    raise ClusterError(
        f"--scheduler {address}",
        "give tcp://HOST:PORT (a running Dask "
        "scheduler) or local:N (N worker processes on this machine)",
    )


def _call(fn: Callable[..., Any], *args: Any) -> tuple[bool, Any]:
    """Run a job on a worker: ``(True, result)``; ``(False, message)`` when the file is bad (an
    ImulogError, which no retry would mend). Any other exception goes to Dask (retried)."""
    try:
        return True, fn(*args)
    except ImulogError as err:
        return False, str(err)


def _settle(inner: cf.Future, outer: cf.Future) -> None:
    """Pass the outcome of a Dask job on to the future the runner waits on."""
    from imulog.pipeline.errors import JobError

    if inner.cancelled():
        outer.cancel()
        outer.set_running_or_notify_cancel()
        return
    err = inner.exception()
    if err is not None:
        if KilledWorker is not None and isinstance(err, KilledWorker):
            err = cf.BrokenExecutor(str(err))  # reported as a worker that died
        outer.set_exception(err)
        return
    ok, value = inner.result()
    if ok:
        outer.set_result(value)
    else:
        outer.set_exception(JobError(value))


class DaskExecutor(cf.Executor):
    """A ``concurrent.futures.Executor`` on a Dask client: each call is one task (named after
    the job, ``drive_job-<token>``), not retried for a bad file (see the module docstring)."""

    def __init__(self, client: Any, retries: int = RETRIES) -> None:
        self.client = client
        self._inner = client.get_executor(pure=False, retries=retries)

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> cf.Future:
        if kwargs:
            raise TypeError("DaskExecutor.submit takes positional arguments only")
        job = args[0] if args and callable(args[0]) and fn.__name__.startswith("_") else fn
        key = f"{getattr(job, '__name__', 'job')}-{uuid.uuid4().hex}"
        outer: cf.Future = cf.Future()
        inner = self._inner.submit(_call, fn, *args, key=key)
        inner.add_done_callback(lambda f: _settle(f, outer))
        return outer

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._inner.shutdown(wait=wait and not cancel_futures)


class _WorkerSetup(WorkerPlugin):
    """On each worker (those that join later too): the pipeline imported before the first job;
    for ``local:N``, the worker ends when the command that started it is gone."""

    def __init__(self, parent_pid: int | None = None) -> None:
        self.parent_pid = parent_pid

    def setup(self, worker: Any) -> None:
        import imulog.pipeline.runner  # noqa: F401 - the import, once, before the first job

        if self.parent_pid is not None:
            from imulog.cli.common import exit_with_parent

            exit_with_parent(self.parent_pid)


@contextlib.contextmanager
def dask_executor(address: str) -> Iterator[DaskExecutor]:
    """A :class:`DaskExecutor` on the scheduler at ``address`` (``tcp://host:port``), or on a
    ``LocalCluster`` of N worker processes for ``local:N``, closed (and the cluster stopped) when
    the block ends.

    Raises:
        ClusterError: distributed is not installed, the address is malformed, or no scheduler
            answers there.
    """
    where = f"--scheduler {address}"
    check_address(address)
    if Client is None:
        raise ClusterError(where, "needs the distributed package: pip install 'imulog[fleet]'")
    cluster = None
    m = _LOCAL.match(address)
    try:
        if m:
            with dask.config.set({_SPAWN_ENVIRON: _worker_environ()}):
                cluster = LocalCluster(
                    n_workers=int(m.group(1)),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            client = Client(cluster)
        else:
            client = Client(address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as err:
        if cluster is not None:
            cluster.close()
        raise ClusterError(where, f"no Dask scheduler answers ({err})") from None
    try:
        client.register_plugin(_WorkerSetup(os.getpid() if m else None), name="imulog-setup")
        yield DaskExecutor(client)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
