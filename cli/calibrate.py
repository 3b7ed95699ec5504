"""``imulog calibrate CAL.mcap``: the six-position accelerometer calibration (the paper's Table 1)."""

from __future__ import annotations

import math
from pathlib import Path

import click

from imulog.cli.common import fail, reports_errors
from imulog.pipeline.calibration import Calibration
from imulog.pipeline.runner import load_calibration


def _f(value: float, fmt: str) -> str:
    return format(value, fmt) if math.isfinite(value) else "-"


def calibration_lines(cal: Calibration, verbose: bool = False) -> list[str]:
    """The calibration as text: Table 1 (mean and deviation of bias and SF per axis), the 3x3
    matrix with its bias and residual, g, and the per-repetition estimates when ``verbose``."""
    lines = [f"{cal.source}: {cal.method}, g = {_f(cal.gravity, '.6f')} m/s^2", ""]
    lines.append(f"{'axis':<5} {'bias m/s^2':>11} {'deviation':>10} {'SF':>11} {'deviation':>10} "
                 f"{'reps':>5}")  # fmt: skip
    for i, axis in enumerate("xyz"):
        lines.append(
            f"{axis:<5} {_f(cal.bias[i], '.5f'):>11} {_f(cal.bias_deviation[i], '.5f'):>10} "
            f"{_f(cal.scale_factor[i], '.6f'):>11} {_f(cal.scale_factor_deviation[i], '.2e'):>10} "
            f"{cal.repetitions[i]:>5}"
        )
    lines.append("")
    if cal.has_matrix:
        lines.append("full model out = M f + b (least squares over all holds):")
        lines.append(f"{'axis':<5} {'M[.,x]':>10} {'M[.,y]':>10} {'M[.,z]':>10} {'b m/s^2':>10} "
                     f"{'residual':>10}")  # fmt: skip
        for i, axis in enumerate("xyz"):
            m = cal.matrix[i]
            lines.append(f"{axis:<5} {m[0]:>10.6f} {m[1]:>10.6f} {m[2]:>10.6f} "
                         f"{cal.matrix_bias[i]:>10.5f} {_f(cal.residual[i], '.2e'):>10}")  # fmt: skip
    else:
        lines.append("no 3x3 matrix (not all six positions held)")
    if verbose and cal.repetition_table is not None:
        lines += ["", f"{'axis':<5} {'rep':>4} {'E_up':>10} {'E_down':>10} {'bias':>10} {'SF':>11}"]
        for r in cal.repetition_table.to_pylist():
            lines.append(f"{r['axis']:<5} {r['repetition']:>4} {r['up_mean']:>10.5f} "
                         f"{r['down_mean']:>10.5f} {r['bias']:>10.5f} {r['scale_factor']:>11.6f}")  # fmt: skip
    return lines


@click.command("calibrate")
@click.argument("session", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Write the calibration here (.json or .parquet) for 'imulog process "
                   "--calibration'.")  # fmt: skip
@click.option("-v", "--verbose", is_flag=True, help="Also print every repetition.")
@reports_errors
def calibrate(session: Path, output: Path | None, verbose: bool) -> None:
    """Estimate accelerometer bias, scale factor and the 3x3 matrix from a calibration SESSION.

    The session holds each axis up and down (marked by /events, or found from gravity), repeated.
    Per axis: bias = (E_up + E_down)/2, SF = (E_up - E_down)/(2 g) - 1, mean and deviation over
    the repetitions; g from the International Gravity Formula at the session's site.
    """
    if output is not None and output.suffix not in (".json", ".parquet"):
        fail(f"{output}: the calibration file must end in .json or .parquet")
    cal = load_calibration(session)
    for line in calibration_lines(cal, verbose):
        click.echo(line)
    for note in cal.notes:
        click.echo(f"note: {note}")
    if output is not None:
        cal.save(output)
        click.echo(f"wrote {output}")
