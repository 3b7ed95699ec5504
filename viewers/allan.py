"""The Allan plot of ``imulog noise`` in rerun: log tau against log sigma, one colour per axis,
with the fitted noise terms drawn as lines.

rerun 0.41 plots against a timeline and has no logarithmic axes, so both axes carry log10
values and say so: the horizontal axis is the sequence timeline :data:`TAU_TIMELINE`,
``round(1000 log10(tau / s))`` (-2000 = 10 ms, 0 = 1 s, 3000 = 1000 s), and the values are
``log10(sigma / unit)`` (-3 = 1e-3 m/s^2 or rad/s). Entities::

    /allan/accelerometer/<x|y|z>/sigma       the Allan deviation (log10 m/s^2)
    /allan/accelerometer/<x|y|z>/sigma_lo    its confidence interval, lower and upper end
    /allan/accelerometer/<x|y|z>/sigma_hi
    /allan/accelerometer/<x|y|z>/white       fitted lines: N / sqrt(tau), 0.664 B, K sqrt(tau/3)
    /allan/accelerometer/<x|y|z>/bias_instability
    /allan/accelerometer/<x|y|z>/random_walk
    /allan/gyroscope/...                     the same for the gyro (log10 rad/s)
    /allan/terms                             the fitted figures and notes (markdown, static)

The styling (colours, names, widths) is in the blueprint (:func:`allan_blueprint`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from imulog.pipeline import noise as nz
from imulog.viewers.blueprint import AXIS_COLORS
from imulog.viewers.spawn import Output, Target, check

APPLICATION_ID = "imulog_noise"
#: The horizontal axis: ``round(1000 log10(tau / s))``.
TAU_TIMELINE = "log10(tau/s)*1000"
ROOT = "/allan"
TERMS_DOC = f"{ROOT}/terms"
#: Entity part of each sensor -> (its axes in the allan table, unit, title).
SENSORS = {
    "accelerometer": (nz.ACCEL_AXES, nz.ACCEL_UNIT, "Accelerometer"),
    "gyroscope": (nz.GYRO_AXES, nz.GYRO_UNIT, "Gyro"),
}
SERIES = ("sigma", "sigma_lo", "sigma_hi")
LINES = ("white", "bias_instability", "random_walk")
LINE_NAMES = {"white": "N/sqrt(tau)", "bias_instability": "0.664 B", "random_walk": "K sqrt(tau/3)"}


def entity(sensor: str, axis: str, part: str) -> str:
    """``/allan/<sensor>/<x|y|z>/<part>``."""
    return f"{ROOT}/{sensor}/{axis}/{part}"


def tau_index(tau: np.ndarray) -> np.ndarray:
    """The timeline values of ``tau`` (s): ``round(1000 log10 tau)``, int64."""
    return np.rint(1000.0 * np.log10(np.asarray(tau, dtype=np.float64))).astype(np.int64)


def _lighter(color: tuple[int, int, int]) -> tuple[int, int, int]:
    return tuple(int(c + (255 - c) * 0.45) for c in color)  # type: ignore[return-value]


def _tau_axis(tau_range: tuple[float, float] | None) -> rrb.TimeAxis:
    """The horizontal axis over the whole tau range, half an octave of margin on each side,
    not linked to the time cursor (rerun's default: a window around it)."""
    if tau_range is None:
        whole = rr.TimeRange(
            start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
        )
    else:
        lo, hi = (int(v) for v in tau_index(np.array(tau_range)))
        whole = rr.TimeRange(
            start=rrb.TimeRangeBoundary.absolute(seq=lo - 150),
            end=rrb.TimeRangeBoundary.absolute(seq=hi + 150),
        )
    return rrb.TimeAxis(link=rrb.components.LinkAxis.Independent, view_range=whole)


def allan_blueprint(tau_range: tuple[float, float] | None = None) -> rrb.Blueprint:
    """Two plots, accelerometer above gyro, each axis in its colour (x red, y green, z blue as
    in the drive view): the deviation as a line, its confidence interval as thin lines, the
    fitted terms as lighter lines; the figures beside them. ``tau_range`` (s): what the
    horizontal axis shows (default: everything)."""
    views = []
    for sensor, (_axes, unit, title) in SENSORS.items():
        overrides: dict[str, rrb.Visualizer] = {}
        for i, axis in enumerate("xyz"):
            color = AXIS_COLORS[i]
            overrides[entity(sensor, axis, "sigma")] = rr.SeriesLines(
                colors=color, names=f"{axis}", widths=2.0
            ).visualizer()
            for part in ("sigma_lo", "sigma_hi"):
                overrides[entity(sensor, axis, part)] = rr.SeriesLines(
                    colors=color, names=f"{axis} CI {part.removeprefix('sigma_')}", widths=0.5
                ).visualizer()
            for part in LINES:
                overrides[entity(sensor, axis, part)] = rr.SeriesLines(
                    colors=_lighter(color), names=f"{axis} {LINE_NAMES[part]}", widths=1.0
                ).visualizer()
        views.append(
            rrb.TimeSeriesView(
                origin=f"{ROOT}/{sensor}",
                name=f"{title}: log10 Allan deviation, log10(sigma / ({unit})) against "
                f"1000 log10(tau / s)",
                overrides=overrides,
                plot_legend=rrb.Corner2D.LeftBottom,
                axis_x=_tau_axis(tau_range),
            )
        )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*views),
            rrb.TextDocumentView(origin=TERMS_DOC, name="Noise terms"),
            column_shares=[5, 2],
        ),
        rrb.TimePanel(timeline=TAU_TIMELINE, state="collapsed"),
        collapse_panels=False,
    )


def _fit_lines(tau: np.ndarray, terms: dict) -> dict[str, np.ndarray]:
    """The fitted terms of one axis (its ``axes`` entry of the noise document) as sigma values
    at ``tau``; a term that was not fitted is left out."""
    out = {}
    n = (terms.get("white_noise") or {}).get("value")
    b = (terms.get("bias_instability") or {}).get("value")
    k = (terms.get("random_walk") or {}).get("value")
    if n:
        out["white"] = n / np.sqrt(tau)
    if b:
        out["bias_instability"] = np.full(len(tau), nz.FLICKER_FACTOR * b)
    if k:
        out["random_walk"] = k * np.sqrt(tau / 3.0)
    return out


def _send(rec: rr.RecordingStream, path: str, tau: np.ndarray, sigma: np.ndarray) -> None:
    ok = np.isfinite(sigma) & (sigma > 0)
    if ok.any():
        rec.send_columns(
            path,
            indexes=[rr.TimeColumn(TAU_TIMELINE, sequence=tau_index(tau[ok]))],
            columns=rr.Scalars.columns(scalars=np.log10(sigma[ok])),
        )


def log_allan(rec: rr.RecordingStream, table: pa.Table, document: dict) -> None:
    """Log an ``allan`` table (:data:`imulog.pipeline.noise.ALLAN`) and its noise document
    (:func:`imulog.pipeline.noise.noise_document`) to ``rec``."""
    rec.log(
        TERMS_DOC,
        rr.TextDocument(terms_markdown(document), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )
    axis_col = np.array(table[nz.SENSOR_AXIS].to_pylist(), dtype=object)
    tau_all = table[nz.TAU].to_numpy(zero_copy_only=False)
    axes_doc = document.get("axes", {})
    for sensor, (names, _unit, _title) in SENSORS.items():
        for name, axis in zip(names, "xyz", strict=True):
            sel = axis_col == name
            if not sel.any():
                continue
            tau = tau_all[sel]
            for part in SERIES:
                values = table[part].to_numpy(zero_copy_only=False)[sel].astype(np.float64)
                _send(rec, entity(sensor, axis, part), tau, values)
            for part, values in _fit_lines(tau, axes_doc.get(name, {})).items():
                _send(rec, entity(sensor, axis, part), tau, values)


def _g(value: object, fmt: str = ".3g") -> str:
    return (
        "-"
        if value is None or (isinstance(value, float) and not math.isfinite(value))
        else format(value, fmt)
    )


def terms_markdown(document: dict) -> str:
    """The fitted figures (SI and datasheet units), the model and the notes, as markdown."""
    record = document.get("record") or {}
    lines = [
        f"**{record.get('session', '')}**",
        "",
        f"{record.get('kind', '')}, {_g(record.get('duration_s'), '.4g')} s at "
        f"{_g(record.get('rate_hz'), '.4g')} Hz; confidence "
        f"{_g(100 * (document.get('confidence') or 0), '.3g')} %",
        "",
        "| axis | white N | B (at tau) | K |",
        "|---|---|---|---|",
    ]
    for name in nz.AXES:
        t = document.get("axes", {}).get(name)
        if not t:
            continue
        n, b, k = t["white_noise"], t["bias_instability"], t["random_walk"]
        unit = "m/s^2" if name in nz.ACCEL_AXES else "rad/s"
        lines.append(
            f"| {name} | {_g(n['value'])} {unit}/√Hz | {_g(b['value'])} {unit} "
            f"({_g(b['tau'])} s) | {_g(k['value'])} {unit}/√s |"
        )
    lines += ["", "Model (largest axis, Kalibr keys):", ""]
    for key in (
        "accelerometer_noise_density",
        "accelerometer_random_walk",
        "gyroscope_noise_density",
        "gyroscope_random_walk",
    ):
        lines.append(f"- `{key}`: {_g(document.get(key))}")
    notes = document.get("notes") or []
    if notes:
        lines += ["", "Notes:", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def show(table: pa.Table, document: dict, target: Target, name: str = "allan") -> str:
    """Send the Allan plot of ``table`` and ``document`` to ``target``; return what was done.
    A saved ``.rrd`` is complete or not there.

    Raises:
        NoDisplayError, ViewerError: the target cannot be reached (checked first).
    """
    check(target)
    tau = table[nz.TAU].to_numpy(zero_copy_only=False)
    tau_range = (float(tau.min()), float(tau.max())) if len(tau) else None
    out = Output(target, APPLICATION_ID, name, allan_blueprint(tau_range))
    try:
        log_allan(out.rec, table, document)
    except BaseException:
        out.abort()
        raise
    out.close()
    return out.message


def recording_name(path: str | Path) -> str:
    """The name of the recording of a session or an allan.parquet: its file or folder name."""
    path = Path(path)
    return path.parent.name if path.name == nz.ALLAN.file_name else path.stem
