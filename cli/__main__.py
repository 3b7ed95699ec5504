"""``python -m imulog.cli``: the same as the ``imulog`` command."""

from imulog.cli.main import cli

cli()
