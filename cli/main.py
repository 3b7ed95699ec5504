"""The ``imulog`` command: one click group; each sub-command lives in its own module here."""

from __future__ import annotations

import importlib
import importlib.util

import click

from imulog.cli.common import version

#: Sub-command modules of ``imulog.cli``; each defines one click command (or group) under the
#: module's own name (``import_`` for ``imulog import``, as ``import`` is a keyword).
COMMAND_MODULES = (
    "info", "simulate", "process", "calibrate", "record", "recover", "view", "import_",
)  # fmt: skip


class _LazyGroup(click.Group):
    """Imports a sub-command's module only when that command runs (or help lists it), so that
    ``imulog record`` does not pay for rerun and pyarrow."""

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
@click.version_option(version(), prog_name="imulog")
def cli() -> None:
    """Record, process and view low-cost MEMS IMU drives."""
