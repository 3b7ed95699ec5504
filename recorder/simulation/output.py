"""Writing a simulated session: the MCAP file and the truth table beside it."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from imulog.recorder.outputs import folder_error
from imulog.recorder.simulation.scenarios import TRUTH_METADATA_KEY, SimulatedSession
from imulog.schemas import files
from imulog.schemas.errors import FolderError, SessionFileError

TRUTH_SUFFIX = ".truth.parquet"


def truth_path(session_path: str | Path) -> Path:
    """``<session file>.truth.parquet``, e.g. ``drive_40kmh.mcap.truth.parquet``."""
    session_path = Path(session_path)
    return session_path.with_name(session_path.name + TRUTH_SUFFIX)


def write_simulation(sim: SimulatedSession, path: str | Path) -> tuple[Path, Path]:
    """Write ``sim.session`` to ``path`` (MCAP) and its truth to ``<path>.truth.parquet``
    (zstd). Each file is written to a temporary name and renamed when both are complete
    (:class:`imulog.schemas.files.AtomicFile`: the session first), so no half-written file is
    left under the final name. Returns both paths.

    Raises:
        SessionFileError: a file cannot be written.
    """
    from imulog.schemas.writer import write_session

    path = Path(path)
    truth = truth_path(path)
    try:
        files.make_folder(path.parent)
        with files.AtomicFile(truth) as tmp_truth, files.AtomicFile(path) as tmp_mcap:
            write_session(tmp_mcap, sim.session)
            pq.write_table(
                sim.truth,
                tmp_truth,
                compression="zstd",
                use_dictionary=["moving"],
                column_encoding=_encodings(sim.truth),
            )
    except FolderError as err:
        raise folder_error(path, err) from err
    except OSError as err:
        raise SessionFileError(path, f"cannot write: {err.strerror or err}") from err
    return path, truth


def _encodings(table: pa.Table) -> dict[str, str]:
    """Delta-encoded stamps, byte-stream-split floats: both compress well under zstd."""
    out = {f.name: "BYTE_STREAM_SPLIT" for f in table.schema if pa.types.is_floating(f.type)}
    return {**out, "stamp_ns": "DELTA_BINARY_PACKED"}


def read_truth(path: str | Path) -> tuple[pa.Table, dict]:
    """The truth table of a simulated session (``path`` is the session or the truth file) and
    its parameters (the ``imulog.truth`` JSON)."""
    path = Path(path)
    if not path.name.endswith(TRUTH_SUFFIX):
        path = truth_path(path)
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as err:
        raise SessionFileError(path, f"cannot read truth table: {err}") from err
    meta = json.loads((table.schema.metadata or {}).get(TRUTH_METADATA_KEY, b"{}"))
    return table, meta
