"""``imulog calibrate CAL.mcap``: the six-position accelerometer calibration (the paper's Table 1),
or ``--method multiposition``: the multi-position calibration of Tedaldi et al. (ICRA 2014)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

from imulog.cli.common import fail, reports_errors
from imulog.pipeline.calibration import Calibration, load_calibration
from imulog.pipeline.estimate import calibrate_session
from imulog.pipeline.multiposition import MultipositionResult, calibrate_session_multiposition
from imulog.schemas.files import sha256
from imulog.schemas.reader import read_session

SIX_POSITION, MULTIPOSITION = "six-position", "multiposition"


def _f(value: float, fmt: str) -> str:
    return format(value, fmt) if math.isfinite(value) else "-"


def calibration_lines(cal: Calibration, verbose: bool = False) -> list[str]:
    """The calibration as text: Table 1 (mean and deviation of bias and SF per axis), the 3x3
    matrix with its bias and residual, g, and the per-repetition estimates when ``verbose``."""
    lines = [f"{cal.source}: {cal.method}, g = {_f(cal.gravity, '.6f')} m/s^2", ""]
    lines.append(
        f"{'axis':<5} {'bias m/s^2':>11} {'deviation':>10} {'SF':>11} {'deviation':>10} {'reps':>5}"
    )
    for i, axis in enumerate("xyz"):
        lines.append(
            f"{axis:<5} {_f(cal.bias[i], '.5f'):>11} {_f(cal.bias_deviation[i], '.5f'):>10} "
            f"{_f(cal.scale_factor[i], '.6f'):>11} {_f(cal.scale_factor_deviation[i], '.2e'):>10} "
            f"{cal.repetitions[i]:>5}"
        )
    lines.append("")
    if cal.has_matrix:
        lines.append("full model out = M f + b (least squares over all holds):")
        lines.append(
            f"{'axis':<5} {'M[.,x]':>10} {'M[.,y]':>10} {'M[.,z]':>10} {'b m/s^2':>10} "
            f"{'residual':>10}"
        )
        for i, axis in enumerate("xyz"):
            m = cal.matrix[i]
            lines.append(
                f"{axis:<5} {m[0]:>10.6f} {m[1]:>10.6f} {m[2]:>10.6f} "
                f"{cal.matrix_bias[i]:>10.5f} {_f(cal.residual[i], '.2e'):>10}"
            )
    else:
        lines.append("no 3x3 matrix (not all six positions held)")
    if verbose and cal.repetition_table is not None:
        lines += ["", f"{'axis':<5} {'rep':>4} {'E_up':>10} {'E_down':>10} {'bias':>10} {'SF':>11}"]
        for r in cal.repetition_table.to_pylist():
            lines.append(
                f"{r['axis']:<5} {r['repetition']:>4} {r['up_mean']:>10.5f} "
                f"{r['down_mean']:>10.5f} {r['bias']:>10.5f} {r['scale_factor']:>11.6f}"
            )
    return lines


def multiposition_lines(result: MultipositionResult, source: str) -> list[str]:
    """The multi-position result as text: poses, bias, scale, misalignment, the model matrix and
    the RMS of |a| - g over the poses before and after."""
    lines = [
        f"{source}: multi-position (Tedaldi et al. 2014), g = {result.gravity:.6f} m/s^2, "
        f"{result.intervals.num_rows} static poses",
        "",
        "model a = T K (f - b):",
        f"{'axis':<5} {'bias b m/s^2':>13} {'scale K':>10}",
    ]
    for i, axis in enumerate("xyz"):
        lines.append(f"{axis:<5} {result.bias[i]:>13.5f} {result.scale[i]:>10.6f}")
    a_yz, a_zy, a_zx = result.alpha
    lines += [
        "",
        f"misalignment (rad): a_yz {a_yz:+.6f}  a_zy {a_zy:+.6f}  a_zx {a_zx:+.6f}",
        "T = "
        + "  ".join("[" + " ".join(f"{v:+.6f}" for v in row) + "]" for row in result.misalignment),
        "",
        f"RMS of |a| - g over the poses: before {result.rms_before:.4f} m/s^2 "
        f"(one common gain: {result.rms_common_gain:.4f}), after {result.rms_after:.5f} "
        f"m/s^2 (max |a| - g {max(abs(result.residual_after)):.5f})",
    ]
    return lines


@click.command("calibrate")
@click.argument("session", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the calibration here (.json or .parquet) for 'imulog process --calibration'.",
)
@click.option(
    "--method",
    type=click.Choice((SIX_POSITION, MULTIPOSITION)),
    default=SIX_POSITION,
    show_default=True,
    help="six-position: each axis held up and down (the paper); multiposition: many "
    "static orientations by hand, fitted so |a| = g in every one (Tedaldi et al. "
    "2014; bias, scale and misalignment, no events needed).",
)
@click.option(
    "--gravity",
    type=click.FloatRange(min=0, min_open=True),
    help="Local g in m/s^2 (default: the International Gravity Formula at the "
    "session's latitude and height).",
)
@click.option("-v", "--verbose", is_flag=True, help="Also print every repetition.")
@click.option("--force", is_flag=True, help="Replace the --output file if it exists.")
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="Print the calibration as one JSON object (the document -o writes as .json, "
    "SI units; a multi-position fit adds its RMS of |a| - g before and after) "
    "instead of the table.",
)
@reports_errors
def calibrate(
    session: Path,
    output: Path | None,
    method: str,
    gravity: float | None,
    verbose: bool,
    force: bool,
    as_json: bool = False,
) -> None:
    """Estimate the accelerometer calibration from a calibration SESSION.

    six-position: the session holds each axis up and down (marked by /events, or found from
    gravity), repeated. Per axis: bias = (E_up + E_down)/2, SF = (E_up - E_down)/(2 g) - 1, mean
    and deviation over the repetitions, and the 3x3 matrix. multiposition: the static poses are
    found by the detector and the nine parameters of a = T K (f - b) fitted. g from the
    International Gravity Formula at the session's site unless --gravity.
    """
    if output is not None:  # all of -o is checked before anything is computed or printed
        if output.suffix not in (".json", ".parquet"):
            fail(f"{output}: the calibration file must end in .json or .parquet")
        folder = output.parent
        if not folder.is_dir():
            why = f"{folder} is a file, not a folder" if folder.exists() else f"no folder {folder}"
            fail(f"{output}: cannot write there: {why}")
        if output.exists() and output.resolve() == session.resolve():
            fail(f"{output}: is the input; write the calibration to another file")
        if output.exists() and not force:
            fail(f"{output}: exists; give --force to replace it")
    result: MultipositionResult | None = None
    if session.suffix in (".json", ".parquet") and method == SIX_POSITION and gravity is None:
        cal = load_calibration(session)  # a calibration file: show it (and convert it with -o)
        lines = calibration_lines(cal, verbose)
    elif method == MULTIPOSITION:
        recorded = read_session(session)
        result = calibrate_session_multiposition(recorded, gravity, source=str(session))
        cal = result.calibration(
            str(session), int(recorded.imu.stamp_ns[0]) if len(recorded.imu) else None
        )
        lines = multiposition_lines(result, str(session))
        cal.source_sha256 = sha256(session)
    else:
        cal = calibrate_session(read_session(session), source=str(session), gravity=gravity)
        cal.source_sha256 = sha256(session)
        lines = calibration_lines(cal, verbose)
    if output is not None:
        cal.save(output)
    if as_json:
        doc = json.loads(cal.to_json())
        if result is not None:
            doc["rms_before"], doc["rms_after"] = result.rms_before, result.rms_after
        doc["output"] = str(output) if output is not None else None
        click.echo(json.dumps(doc))
        return
    for line in lines:
        click.echo(line)
    for note in cal.notes:
        click.echo(f"note: {note}")
    if output is not None:
        click.echo(f"wrote {output}")
