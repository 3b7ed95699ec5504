"""Writing outputs: an error names the output asked for, never the temporary file it is written
through, and says when a file stands where a folder must be."""

from __future__ import annotations

import os
from pathlib import Path

import pyarrow as pa
import pytest

from imulog.pipeline import parquet_io as pio
from imulog.pipeline.errors import OutputError

TABLE = pa.table({"x": [1.0, 2.0]})


@pytest.mark.parametrize(
    "write",
    [lambda p: pio.write_table(p, TABLE), lambda p: pio.atomic_write_bytes(p, b"{}")],
    ids=["parquet", "bytes"],
)
def test_error_names_the_output_not_the_temporary(tmp_path: Path, monkeypatch, write) -> None:
    """An OS error that names the temporary file (as ``str(err)`` does when it has no strerror)
    is reported against the final path."""
    target = tmp_path / "summary.parquet"

    def refuse(src: str | os.PathLike, dst: str | os.PathLike) -> None:
        raise OSError(f"cannot rename {src} to {dst}")

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(OutputError) as caught:
        write(target)
    message = str(caught.value)
    assert message.startswith(f"{target}: cannot write (")
    assert ".tmp" not in message
    assert not list(tmp_path.iterdir())  # the temporary is gone too


def test_unwritable_folder_names_the_output() -> None:
    target = Path("/sys/kernel/imulog-test.parquet")
    if not target.parent.is_dir():
        pytest.skip("needs sysfs")
    with pytest.raises(OutputError) as caught:
        pio.write_table(target, TABLE)
    assert str(caught.value).startswith(f"{target}: cannot write (") and ".tmp" not in str(
        caught.value
    )


def test_a_file_where_the_folder_must_be(tmp_path: Path) -> None:
    outfile = tmp_path / "outfile"
    outfile.write_text("mine")
    with pytest.raises(OutputError, match="outfile: is a file, not a folder$"):
        pio.ensure_folder(outfile)
    with pytest.raises(OutputError, match=r"outfile: is a file, not a folder \(the output .*"):
        pio.write_table(outfile / "drive" / "integrated.parquet", TABLE)
    assert outfile.read_text() == "mine"
    pio.ensure_folder(tmp_path / "new" / "deeper")
    assert (tmp_path / "new" / "deeper").is_dir()


def test_read_table_of_a_broken_output(tmp_path: Path) -> None:
    broken = tmp_path / "calibration_repetitions.parquet"
    broken.write_bytes(b"PAR1 not really")
    with pytest.raises(OutputError, match="cannot read the existing output"):
        pio.read_table(broken)
