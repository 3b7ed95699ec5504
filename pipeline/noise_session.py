"""Noise characterisation of a recorded session: which samples, and the files it leaves.

:func:`characterise_session` picks the record in a session - the whole session when it is
static throughout, else its longest static interval (``imulog.pipeline.static``'s detector,
within the ``static`` phases when the session marks phases and where its speed reference does
not say the car moves), or every static interval pooled, or a span given in seconds - and runs
:func:`imulog.pipeline.noise.characterise` on it. :func:`noise_from_holds` does the same over the
static holds of a calibration session (what ``imulog process`` uses: every hold is a record of
its own and they are pooled, term by term, so no difference straddles two holds and each hold's
mean, gravity included, drops out by itself). :func:`write_noise` writes
``OUT/<session>/allan.parquet`` (the curves; the document in its metadata) and ``noise.json``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from imulog.pipeline import columns as cols
from imulog.pipeline import noise as nz
from imulog.pipeline import parquet_io as pio
from imulog.pipeline.errors import PipelineError
from imulog.pipeline.noise_model import NoiseModel, NoiseModelError
from imulog.pipeline.params import StaticParams
from imulog.pipeline.static import (
    long_runs,
    phase_mask,
    reference_rest_mask,
    sample_rate,
    static_mask,
)
from imulog.schemas import files, topics
from imulog.schemas.reader import read_session
from imulog.schemas.session import Session
from imulog.schemas.version import imulog_version

#: Output file names in ``OUT/<session>/``.
ALLAN_FILE = nz.ALLAN.file_name
NOISE_FILE = "noise.json"
#: How the record was chosen (``record["kind"]``).
WHOLE, LONGEST, ALL_INTERVALS, GIVEN, HOLDS = (
    "whole session",
    "longest static interval",
    "every static interval",
    "interval given",
    "calibration holds",
)


@dataclass
class NoiseRun:
    """A characterisation and the record it was made on: ``record`` (JSON-able) has ``session``,
    ``kind`` (one of the constants above), ``start_s``/``end_s`` (of the span, s since the first
    IMU sample), ``duration_s`` (of the samples used, summed), ``records``, ``samples`` and
    ``rate_hz``; ``notes`` what the user should know."""

    result: nz.Characterisation
    record: dict[str, object]
    notes: list[str]

    @property
    def model(self) -> NoiseModel:
        return self.result.model

    def document(self) -> dict:
        doc = nz.noise_document(self.result, self.record)
        doc["notes"] = self.notes
        return doc

    def describe(self) -> str:
        """One line: where the figures come from."""
        r = self.record
        span = f"{r['start_s']:.1f}-{r['end_s']:.1f} s"
        many = f", {r['records']} records pooled" if int(r["records"]) > 1 else ""  # type: ignore[call-overload]
        return (
            f"{r['session']}: {r['kind']}, {span} ({r['duration_s']:.4g} s{many}, "
            f"{r['samples']} samples at {r['rate_hz']:.4g} Hz)"
        )


def static_spans(session: Session, params: StaticParams = StaticParams()) -> np.ndarray:  # noqa: B008
    """The ``[start, end)`` sample ranges (k, 2) the detector finds static in ``session``, within
    its ``static`` phases and where its speed reference does not say the car moves, at least
    ``params.min_duration_s`` long."""
    imu = session.imu
    allowed = phase_mask(imu.stamp_ns, session.events)
    topic = topics.preferred_speed_topic(session.speed_topics())
    if topic is not None:
        ref = session.speed[topic]
        rest = reference_rest_mask(imu.stamp_ns, ref.stamp_ns, ref.speed, ref.resolution, params)
        allowed = rest if allowed is None else allowed & rest
    rate = sample_rate(imu.stamp_ns)
    mask = static_mask(imu.specific_force, imu.angular_rate, rate, params, allowed)
    start, end = long_runs(imu.stamp_ns, mask, params.min_duration_s)
    return np.column_stack([start, end]).astype(np.int64) if len(start) else np.zeros((0, 2), int)


def characterise_session(
    session: Session,
    where: str = "",
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    all_intervals: bool = False,
    params: StaticParams = StaticParams(),  # noqa: B008
    confidence: float = nz.CONFIDENCE,
) -> NoiseRun:
    """The noise characterisation of ``session`` (``where`` names it in messages and in the
    model's ``source``): over ``[start_s, end_s]`` (s since its first IMU sample) when either
    is given, else over every static interval pooled (``all_intervals``), else over the longest
    static interval (the whole session when it is static throughout: the interval reaches
    within one detector window of both ends).

    Raises:
        PipelineError: too few samples, no static interval, or a span outside the session.
    """
    where = where or str(session.path or "session")
    imu = session.imu
    n = len(imu)
    if n < 3:
        raise PipelineError(where, f"only {n} IMU sample(s)")
    t = (imu.stamp_ns - imu.stamp_ns[0]) / 1e9
    if start_s is not None or end_s is not None:
        a = 0 if start_s is None else int(np.searchsorted(t, start_s, side="left"))
        b = n if end_s is None else int(np.searchsorted(t, end_s, side="right"))
        if b - a < 3:
            raise PipelineError(
                where,
                f"the interval {start_s if start_s is not None else 0:g}-"
                f"{end_s if end_s is not None else t[-1]:g} s holds {max(b - a, 0)} "
                f"IMU sample(s) (the session spans 0-{t[-1]:.1f} s)",
            )
        spans, kind = np.array([[a, b]]), GIVEN
    else:
        found = static_spans(session, params)
        if not len(found):
            raise PipelineError(
                where, "no static interval found (give --start/--end for the span to use)"
            )
        lengths = found[:, 1] - found[:, 0]
        if all_intervals and len(found) > 1:
            spans, kind = found, ALL_INTERVALS
        else:
            spans = found[[int(np.argmax(lengths))]]
            # static throughout: the interval reaches within one detector window of both ends
            # (the moving variance is padded there, and an outlying first or last sample can
            # keep its half window out)
            window = params.window_s * sample_rate(imu.stamp_ns)
            if spans[0, 0] <= window and spans[0, 1] >= n - window:
                spans, kind = np.array([[0, n]]), WHOLE
            else:
                kind = LONGEST
    return _run(session, where, spans, kind, confidence)


def noise_from_holds(
    session: Session, holds: pa.Table, where: str = "", confidence: float = nz.CONFIDENCE
) -> NoiseRun:
    """The noise characterisation of a calibration session over its static holds (a
    ``static_intervals`` table, e.g. ``Calibration.holds``), pooled (see the module docstring).

    Raises:
        PipelineError: no hold, or too few samples in them.
    """
    where = where or str(session.path or "calibration session")
    if holds is None or not holds.num_rows:
        raise PipelineError(where, "no static hold to measure the noise on")
    spans = np.column_stack([holds[cols.START_INDEX].to_numpy(), holds[cols.END_INDEX].to_numpy()])
    return _run(session, where, spans.astype(np.int64), HOLDS, confidence)


def _run(session: Session, where: str, spans: np.ndarray, kind: str, confidence: float) -> NoiseRun:
    imu = session.imu
    notes: list[str] = []
    rates = []
    for a, b in spans:
        rate, gap_notes = nz.check_record(where, imu.stamp_ns[a:b])
        rates.append(rate)
        notes += gap_notes
    rate = float(np.median(rates))
    t = (imu.stamp_ns - imu.stamp_ns[0]) / 1e9
    samples = int(np.sum(spans[:, 1] - spans[:, 0]))
    record: dict[str, object] = {
        "session": where,
        "kind": kind,
        "start_s": float(t[spans[0, 0]]),
        "end_s": float(t[spans[-1, 1] - 1]),
        "duration_s": samples / rate,
        "records": len(spans),
        "samples": samples,
        "rate_hz": rate,
    }
    try:
        result = nz.characterise(
            imu.specific_force,
            imu.angular_rate,
            rate,
            [(int(a), int(b)) for a, b in spans],
            "",
            confidence,
        )
    except ValueError as err:  # e.g. a NaN sample: said with the session's name
        raise PipelineError(where, str(err)) from err
    run = NoiseRun(result, record, notes)
    run.result.model = dataclasses.replace(run.model, source=f"{where} ({kind})")
    run.notes = notes + run.result.notes + _term_notes(run.result)
    return run


def _term_notes(result: nz.Characterisation) -> list[str]:
    """The notes of the terms, one line per note text and the axes it concerns."""
    by_text: dict[str, list[str]] = {}
    for name in nz.AXES:
        t = result.terms[name]
        for term in (t.white, t.bias_instability, t.random_walk):
            if term.note:
                by_text.setdefault(term.note, []).append(name)
    return [f"{', '.join(axes)}: {text}" for text, axes in by_text.items()]


def write_noise(
    run: NoiseRun, folder: str | Path, provenance: dict[str, str] | None = None
) -> tuple[Path, Path]:
    """Write ``folder/allan.parquet`` (the curves, :data:`imulog.pipeline.noise.ALLAN`, with the
    document under ``imulog.noise`` and ``provenance`` in its metadata) and ``folder/noise.json``
    (the document), each atomically; return both paths.

    Raises:
        OutputError: a file cannot be written.
    """
    folder = Path(folder)
    text = nz.document_json(run.document())
    meta = {nz.KEY_NOISE: text, **(provenance or {})}
    allan = folder / ALLAN_FILE
    pio.write_table(allan, nz.allan_table(run.result), meta)
    doc = folder / NOISE_FILE
    pio.atomic_write_bytes(doc, text.encode())
    return allan, doc


def read_allan(path: str | Path) -> tuple[pa.Table, dict]:
    """An ``allan.parquet`` (or the folder holding one) and its noise document.

    Raises:
        NoiseModelError: it is missing, not an imulog Allan table, or has no document.
    """
    path = Path(path)
    if path.is_dir():
        path = path / ALLAN_FILE
    meta = pio.read_metadata(path)
    if meta is None:
        raise NoiseModelError(path, "missing or not a Parquet file")
    if nz.KEY_NOISE not in meta:
        raise NoiseModelError(
            path, "is not an Allan table of `imulog noise` (no noise document in its metadata)"
        )
    try:
        doc = json.loads(meta[nz.KEY_NOISE])
    except ValueError as err:
        raise NoiseModelError(path, f"its noise document is not JSON ({err})") from err
    table = pio.read_table(path)
    missing = [c for c in nz.ALLAN.names if c not in table.column_names]
    if missing:
        raise NoiseModelError(path, f"lacks the column(s) {', '.join(missing)}")
    return table, doc


def load_noise_model(folder: str | Path) -> NoiseModel | None:
    """The model in ``folder/allan.parquet``'s document; ``None`` when it is not there."""
    try:
        _, doc = read_allan(folder)
        return NoiseModel.from_dict(doc, Path(folder) / ALLAN_FILE)
    except (NoiseModelError, PipelineError):
        return None


def noise_parameters(kind: str, **options: object) -> str:
    """The provenance parameters of a noise output: how its record was chosen and the options."""
    return pio.parameters_json({"stage": "noise", "record": kind, **options})


def noise_files(
    path: str | Path,
    out_dir: str | Path,
    *,
    start_s: float | None = None,
    end_s: float | None = None,
    all_intervals: bool = False,
    confidence: float = nz.CONFIDENCE,
) -> tuple[NoiseRun, pa.Table, dict, list[Path]]:
    """``imulog noise``: read the session at ``path``, characterise it
    (:func:`characterise_session`) and write ``out_dir/<file stem>/allan.parquet`` and
    ``noise.json`` with provenance; return the run, its table, its document and the paths.

    Raises:
        SessionFileError: the session cannot be read; PipelineError: it gives no record;
        OutputError: an output cannot be written.
    """
    path = Path(path)
    session = read_session(path)
    run = characterise_session(
        session,
        str(path),
        start_s=start_s,
        end_s=end_s,
        all_intervals=all_intervals,
        confidence=confidence,
    )
    parameters = noise_parameters(
        str(run.record["kind"]),
        start_s=start_s,
        end_s=end_s,
        all_intervals=all_intervals,
        confidence=confidence,
    )
    prov = {
        pio.KEY_INPUT_FILE: str(path),
        pio.KEY_INPUT_SHA256: files.sha256(path),
        pio.KEY_PARAMETERS: parameters,
        pio.KEY_VERSION: imulog_version(),
    }
    written = write_noise(run, Path(out_dir) / path.stem, prov)
    return run, nz.allan_table(run.result), run.document(), list(written)


def calibration_allan(
    session: Session, holds: pa.Table | None, where: str = ""
) -> tuple[pa.Table, str]:
    """What ``imulog process`` writes for a calibration session: its ``allan`` table over the
    pooled holds (:func:`noise_from_holds`; the document in its metadata) and the document as
    JSON text. Holds that give no curve give an empty table and a document that says why (the
    calibration itself does not fail for it)."""
    where = where or str(session.path or "calibration session")
    try:
        run = noise_from_holds(session, holds, where)
    except (PipelineError, ValueError) as err:
        doc = {
            **NoiseModel(source=where).to_dict(),
            "notes": [f"no noise model: {getattr(err, 'reason', err)}"],
        }
        text = nz.document_json(doc)
        empty = nz.ALLAN.table({c: [] for c in nz.ALLAN.names}, {nz.KEY_NOISE: text})
        return empty, text
    text = nz.document_json(run.document())
    return nz.allan_table(run.result, {nz.KEY_NOISE: text}), text
