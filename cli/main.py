"""The ``imulog`` command: one click group; each sub-command lives in its own module here."""

from __future__ import annotations

import importlib
import importlib.util

import click
from imulog.cli.common import version

#: Sub-command modules of ``imulog.cli``; each defines one click command named like the module
#: (without a trailing underscore).
COMMAND_MODULES = (
    "info", "simulate", "process", "calibrate", "record", "recover", "view", "import_",
)  # fmt: skip


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(version(), prog_name="imulog")
def cli() -> None:
    """Record, process and view low-cost MEMS IMU drives."""


for _name in COMMAND_MODULES:
    if importlib.util.find_spec(f"imulog.cli.{_name}") is None:
        continue  # not written yet
    _module = importlib.import_module(f"imulog.cli.{_name}")
    cli.add_command(getattr(_module, _name.rstrip("_")))
