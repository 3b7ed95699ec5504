"""What every command shares: the version, and turning library errors into one line and an exit code."""

from __future__ import annotations

import contextlib
import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from imulog.schemas.errors import ImulogError, InputError, one_line

#: Exit code for a user error (bad file, bad port, bad option value).
EXIT_USER_ERROR = 2
#: Exit code when some inputs of a batch failed and the rest were done.
EXIT_PARTIAL = 1


def fail(message: str, code: int = EXIT_USER_ERROR) -> None:
    """Print ``imulog: error: message`` on stderr (as one line: control characters, a newline
    in a file name say, are escaped) and exit with ``code``."""
    click.echo(f"imulog: error: {one_line(message)}", err=True)
    sys.exit(code)


def reports_errors(func: Callable[..., Any]) -> Callable[..., Any]:
    """Decorator for click commands: an ``ImulogError`` becomes one line on stderr and exit code 2."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except ImulogError as err:
            fail(str(err))
        except KeyboardInterrupt:
            fail("interrupted", 130)

    return wrapper


def check_output_folder(folder: Path, output: Path) -> None:
    """``imulog process FOLDER -o OUTPUT``: OUTPUT may be inside FOLDER (its files are not taken
    as input), but not FOLDER itself nor a folder that holds it (the summary and every drive's
    outputs would be written among the sessions, and the sessions skipped as outputs).

    Raises:
        InputError: OUTPUT is FOLDER or holds it.
    """
    inside = folder.resolve() if folder.is_dir() else folder.resolve().parent
    out = output.resolve()
    if out == inside or out in inside.parents:
        what = "the input folder" if out == inside else f"a folder that holds {folder}"
        raise InputError(
            f"-o {output}", f"is {what}: give a separate output folder (e.g. -o results)"
        )


def exit_with_parent(parent_pid: int, period_s: float = 0.25) -> None:
    """End this (worker) process as soon as ``parent_pid`` is gone: the kernel kills it when its
    own parent dies (Linux ``PR_SET_PDEATHSIG``, through ctypes), and a daemon thread checks
    ``parent_pid`` every ``period_s`` seconds (a worker of a fork server has the fork server, not
    the command, as its parent)."""
    import ctypes
    import os
    import signal
    import threading
    import time

    from imulog.schemas.files import process_alive

    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    first_ppid = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(period_s)
            if os.getppid() != first_ppid or not process_alive(parent_pid):
                os._exit(EXIT_KILLED)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


#: Exit code of a worker that ends because its command is gone.
EXIT_KILLED = 137
