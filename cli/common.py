"""What every command shares: the version, and turning library errors into one line and an exit code."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any

import click

from imulog.schemas.errors import ImulogError

#: Exit code for a user error (bad file, bad port, bad option value).
EXIT_USER_ERROR = 2
#: Exit code when some inputs of a batch failed and the rest were done.
EXIT_PARTIAL = 1


def fail(message: str, code: int = EXIT_USER_ERROR) -> None:
    """Print ``imulog: error: message`` on stderr and exit with ``code``."""
    click.echo(f"imulog: error: {message}", err=True)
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
