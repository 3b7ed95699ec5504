"""The ``imulog`` command: one click group; each sub-command lives in its own module here."""

from __future__ import annotations

import importlib
import importlib.util
from typing import IO, Any

import click

#: Sub-command modules of ``imulog.cli``; each defines one click command (or group) under the
#: module's own name (``import_`` for ``imulog import``, as ``import`` is a keyword).
COMMAND_MODULES = (
    "info",
    "simulate",
    "process",
    "calibrate",
    "record",
    "recover",
    "reparse",
    "view",
    "import_",
    "noise",
)


def one_line(message: str, ctx: click.Context | None) -> str:
    """``imulog: error: <command>: <message> (<command path> --help)``: a click error as the one
    line every other imulog error is (the command part is left out for the group itself)."""
    text = " ".join(line.strip() for line in message.splitlines() if line.strip())
    if ctx is None:
        return f"imulog: error: {text}"
    root = ctx.find_root()
    where = ctx.command_path[len(root.command_path) :].strip()
    hint = ""
    names = ctx.command.get_help_option_names(ctx)
    if ctx.command.get_help_option(ctx) is not None and names:
        hint = f" ({ctx.command_path} {max(names, key=len)})"
    return f"imulog: error: {where + ': ' if where else ''}{text}{hint}"


class OneLineUsageError(click.UsageError):
    """A click usage error (bad option value, missing argument, unknown option or command) shown
    as one line on stderr; exit code 2, as click's own."""

    def show(self, file: IO[Any] | None = None) -> None:
        click.echo(one_line(self.format_message(), self.ctx), file=file, err=file is None)


class OneLineClickError(click.ClickException):
    """Any other click error, as one line; its exit code is the original's."""

    def __init__(self, err: click.ClickException, ctx: click.Context | None) -> None:
        super().__init__(err.format_message())
        self.exit_code = err.exit_code  # type: ignore[misc]
        self.ctx = ctx

    def show(self, file: IO[Any] | None = None) -> None:
        click.echo(one_line(self.format_message(), None), file=file, err=file is None)


def _one_line(err: click.ClickException, ctx: click.Context) -> click.ClickException:
    """``err`` as its one-line form (``err`` itself when it already is one, or when it is the
    help that a bare ``imulog`` prints)."""
    if isinstance(err, OneLineUsageError | OneLineClickError | click.exceptions.NoArgsIsHelpError):
        return err
    if isinstance(err, click.UsageError):
        return OneLineUsageError(err.format_message(), err.ctx or ctx)
    return OneLineClickError(err, ctx)


class _LazyGroup(click.Group):
    """Imports a sub-command's module only when that command runs (or help lists it), so that
    ``imulog record`` does not pay for rerun and pyarrow.

    Every click error (parsing the group's or a command's arguments, or a ``UsageError`` a
    command raises) is re-raised in its one-line form; click's ``main`` shows it and exits as it
    always does, so ``--help``, ``--version``, ``ctx.exit`` and a command's ``sys.exit`` are
    untouched, with or without ``standalone_mode``."""

    def make_context(
        self,
        info_name: str | None,
        args: list[str],
        parent: click.Context | None = None,
        **extra: Any,
    ) -> click.Context:
        try:
            return super().make_context(info_name, args, parent, **extra)
        except click.ClickException as err:
            shown = _one_line(err, click.Context(self, info_name=info_name, parent=parent))
            if shown is err:
                raise
            raise shown from err

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except click.ClickException as err:
            shown = _one_line(err, ctx)
            if shown is err:
                raise
            raise shown from err

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(_commands())

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        module = _commands().get(cmd_name)
        if module is None:
            return None
        return getattr(importlib.import_module(f"imulog.cli.{module}"), module)


def _commands() -> dict[str, str]:
    """Command name -> module name, for the modules that exist."""
    return {
        name.rstrip("_"): name
        for name in COMMAND_MODULES
        if importlib.util.find_spec(f"imulog.cli.{name}") is not None
    }


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="imulog", prog_name="imulog")
def cli() -> None:
    """Record, process and view low-cost MEMS IMU drives."""
