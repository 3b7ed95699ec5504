"""Atomic Parquet writes with provenance in the key-value metadata, and reading it back.

A file is written to a temporary name in the same folder (``.<name>.<pid>.tmp``, which no
``*.parquet`` glob matches), flushed to disk, then renamed over the target with ``os.replace``: a
reader, or a run killed at any instant, sees either the old complete file or the new complete file.
A URL (``s3://``, ``gs://``, ``file://``) instead of a local path goes to
:mod:`imulog.pipeline.storage`, which does the same through fsspec.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import BinaryIO

import pyarrow as pa
import pyarrow.parquet as pq

from imulog.pipeline import storage
from imulog.pipeline.errors import OutputError

#: Key-value metadata keys of every output file.
KEY_VERSION = "imulog.version"
KEY_INPUT_SHA256 = "imulog.input_sha256"
KEY_INPUT_FILE = "imulog.input_file"
KEY_PARAMETERS = "imulog.parameters"
KEY_SUMMARY = "imulog.summary"
KEY_NOTES = "imulog.notes"
TMP_SUFFIX = ".tmp"


def sha256_file(path: str | Path | storage.StorePath, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file (or an object at a URL), read in chunks."""
    if storage.is_url(path):
        return storage.sha256(str(path))
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def parameters_json(parameters: Mapping[str, object]) -> str:
    """Canonical JSON of the parameters (sorted keys), so equal parameters give equal text."""
    return json.dumps(parameters, sort_keys=True, separators=(",", ":"))


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}{TMP_SUFFIX}")


def _why(err: OSError, tmp: Path | None = None, path: Path | None = None) -> str:
    """What is wrong, as the OS says it, never naming the temporary file (``path`` instead)."""
    text = err.strerror or str(err)
    if tmp is not None and path is not None:
        text = text.replace(str(tmp), str(path))
    return text


def ensure_folder(folder: str | Path | storage.StorePath) -> None:
    """Make ``folder`` (and its parents) unless it exists.

    Raises:
        OutputError: ``folder`` or one of its parents is a file, or the folder cannot be made
            (a URL: nothing can be written below it).
    """
    if storage.is_url(folder):
        storage.check_writable(folder)
        return
    folder = Path(folder)
    for p in (folder, *folder.parents):
        if p.exists():
            if not p.is_dir():
                inside = "" if p == folder else f" (the output {folder} would be inside it)"
                raise OutputError(p, f"is a file, not a folder{inside}")
            break
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(folder, f"cannot create the folder ({_why(err)})") from err


def atomic_write(path: str | Path | storage.StorePath, write: Callable[[BinaryIO], None]) -> None:
    """Call ``write(f)`` on a temporary file in ``path``'s folder, sync it, then rename it to
    ``path``: readers see the old file or the whole new one, never a part.

    Raises:
        OutputError: ``path`` cannot be written (the message names ``path``, not the temporary).
    """
    if storage.is_url(path):
        storage.atomic_write(path, write)
        return
    path = Path(path)
    ensure_folder(path.parent)
    tmp = _tmp_path(path)
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as err:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise OutputError(path, f"cannot write ({_why(err, tmp, path)})") from err


def atomic_write_bytes(path: str | Path | storage.StorePath, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""
    atomic_write(path, lambda f: f.write(data))


def write_table(
    path: str | Path | storage.StorePath, table: pa.Table, metadata: Mapping[str, str] | None = None
) -> None:
    """Write ``table`` to ``path`` as Parquet (zstd), atomically, adding ``metadata`` to the
    schema's key-value metadata (the field metadata - units, descriptions - is kept).

    Raises:
        OutputError: ``path`` cannot be written (the message names ``path``, not the temporary).
    """
    if metadata:
        merged = {
            **(table.schema.metadata or {}),
            **{k.encode(): v.encode() for k, v in metadata.items()},
        }
        table = table.replace_schema_metadata(merged)
    atomic_write(
        path, lambda f: pq.write_table(table, f, compression="zstd", **_encodings(table.schema))
    )


def _encodings(schema: pa.Schema) -> dict[str, object]:
    """Column encodings: dictionaries for strings only (measured floats are all distinct: trying
    a dictionary for them costs 5x the write time), byte-stream-split for floats (zstd then
    compresses them 10-20 % smaller, and faster)."""
    floats = [f.name for f in schema if pa.types.is_floating(f.type)]
    strings = [
        f.name for f in schema if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)
    ]
    return {"use_dictionary": strings or False, "use_byte_stream_split": floats or False}


def read_table(path: str | Path | storage.StorePath) -> pa.Table:
    """An existing output, read back.

    Raises:
        OutputError: it is missing or not readable Parquet.
    """
    if storage.is_url(path):
        return storage.read_table(path)
    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowException) as err:
        raise OutputError(path, f"cannot read the existing output ({err})") from err


def read_metadata(path: str | Path | storage.StorePath) -> dict[str, str] | None:
    """The key-value metadata of a Parquet file (its footer only), or ``None`` when the file is
    missing or not readable Parquet."""
    if storage.is_url(path):
        return storage.read_metadata(path)
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowException):
        return None
    return {k.decode(): v.decode() for k, v in (schema.metadata or {}).items()}


def remove_stale_temporaries(folder: str | Path | storage.StorePath) -> None:
    """Delete temporary files that a killed run left in ``folder`` (those whose writer process,
    named in the file name, is gone; in a store at a URL: every one, see :mod:`storage`)."""
    if storage.is_url(folder):
        storage.remove_temporaries(folder)
        return
    folder = Path(folder)
    if not folder.is_dir():
        return
    for tmp in folder.glob(f".*{TMP_SUFFIX}"):
        pid = tmp.name[: -len(TMP_SUFFIX)].rsplit(".", 1)[-1]
        if pid.isdigit() and storage.process_alive(int(pid)):
            continue
        with contextlib.suppress(OSError):
            tmp.unlink()
