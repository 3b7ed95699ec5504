"""Atomic Parquet writes with provenance in the key-value metadata, and reading it back.

A file is written as every file of imulog is (:mod:`imulog.schemas.files`): to a temporary name in
the same folder (``.<name>.<pid>.<token>.tmp``, which no ``*.parquet`` glob matches), flushed to
disk, then renamed over the target: a reader, or a run killed at any instant, sees either the old
complete file or the new complete file.
A URL (``s3://``, ``gs://``, ``file://``) instead of a local path goes to
:mod:`imulog.pipeline.storage`, which does the same through fsspec.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import BinaryIO

import pyarrow as pa
import pyarrow.parquet as pq

from imulog.pipeline import storage
from imulog.pipeline.errors import OutputError
from imulog.schemas import files
from imulog.schemas.errors import FolderError

#: Key-value metadata keys of every output file.
KEY_VERSION = "imulog.version"
KEY_INPUT_SHA256 = "imulog.input_sha256"
KEY_INPUT_FILE = "imulog.input_file"
KEY_PARAMETERS = "imulog.parameters"
KEY_SUMMARY = "imulog.summary"
KEY_NOTES = "imulog.notes"


def parameters_json(parameters: Mapping[str, object]) -> str:
    """Canonical JSON of the parameters (sorted keys), so equal parameters give equal text."""
    return json.dumps(parameters, sort_keys=True, separators=(",", ":"))


def ensure_folder(folder: str | Path | storage.StorePath) -> None:
    """Make ``folder`` (and its parents) unless it exists.

    Raises:
        OutputError: ``folder`` or one of its parents is a file, or the folder cannot be made
            (a URL: nothing can be written below it).
    """
    if storage.is_url(folder):
        storage.check_writable(folder)
        return
    try:
        files.make_folder(storage.local_path(folder))
    except FolderError as err:
        raise OutputError(err.where, err.reason) from err


def atomic_write(path: str | Path | storage.StorePath, write: Callable[[BinaryIO], None]) -> None:
    """Call ``write(f)`` on a temporary file in ``path``'s folder, sync it, then rename it to
    ``path`` (:func:`imulog.schemas.files.write_bytes_atomically`): readers see the old file or
    the whole new one, never a part.

    Raises:
        OutputError: ``path`` cannot be written (the message names ``path``, not the temporary).
    """
    if storage.is_url(path):
        storage.atomic_write(path, write)
        return
    path = Path(storage.local_path(path))
    try:
        files.write_bytes_atomically(path, write)
    except FolderError as err:
        raise OutputError(err.where, err.reason) from err
    except OSError as err:
        raise OutputError(path, f"cannot write ({err.strerror or err})") from err


def atomic_write_bytes(path: str | Path | storage.StorePath, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""

    def write(f: BinaryIO) -> None:
        f.write(data)

    atomic_write(path, write)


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
    local = storage.local_path(path)
    try:
        return pq.read_table(local)
    except (OSError, pa.ArrowException) as err:
        raise OutputError(local, f"cannot read the existing output ({err})") from err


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
    """Delete temporary files that a killed run left in ``folder`` (locally: see
    :func:`imulog.schemas.files.remove_stale_temporaries`; in a store at a URL: every one, see
    :mod:`storage`)."""
    if storage.is_url(folder):
        storage.remove_temporaries(folder)
    else:
        files.remove_stale_temporaries(storage.local_path(folder))
