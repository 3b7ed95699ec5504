"""``imulog noise SESSION.mcap``: Allan deviation and the noise model of the sensor."""

from __future__ import annotations

import math
from pathlib import Path

import click

from imulog.cli.common import fail, reports_errors
from imulog.schemas.units import STANDARD_GRAVITY

#: Datasheet conversions (also in imulog.pipeline.noise; here so that the table needs no numpy).
_SQRT_H, _DEG = 60.0, 180.0 / math.pi


def _g(value: object, fmt: str = ".3g") -> str:
    return (
        "-"
        if value is None or (isinstance(value, float) and not math.isfinite(value))
        else format(value, fmt)
    )


def _times(value: object, factor: float) -> object:
    return value * factor if isinstance(value, int | float) else None


def noise_lines(document: dict) -> list[str]:
    """The table ``imulog noise`` prints for a noise document (see
    :func:`imulog.pipeline.noise.noise_document`): per axis the white noise, bias instability
    and rate random walk in SI and datasheet units, then the model and the notes."""
    record = document.get("record") or {}
    many = f", {record.get('records')} records pooled" if (record.get("records") or 1) > 1 else ""
    lines = [
        f"{record.get('session')}: {record.get('kind')}, {_g(record.get('start_s'), '.1f')}-"
        f"{_g(record.get('end_s'), '.1f')} s ({_g(record.get('duration_s'), '.4g')} s{many}, "
        f"{record.get('samples')} samples at {_g(record.get('rate_hz'), '.4g')} Hz); "
        f"confidence intervals {_g(100 * (document.get('confidence') or 0), '.3g')} %",
        "",
    ]
    rows = [("axis", "white noise", "", "bias instability", "", "at tau", "rate random walk", "")]
    for name, terms in (document.get("axes") or {}).items():
        n = terms["white_noise"]["value"]
        b = terms["bias_instability"]["value"]
        k = terms["random_walk"]["value"]
        tau = terms["bias_instability"]["tau"] if b is not None else None
        if name.startswith("acc"):
            rows.append(
                (
                    name,
                    f"{_g(n)} m/s/sqrt(s)",
                    f"{_g(_times(n, _SQRT_H))} m/s/sqrt(h)",
                    f"{_g(b)} m/s^2",
                    f"{_g(_times(b, 1e6 / STANDARD_GRAVITY))} ug",
                    f"{_g(tau)} s",
                    f"{_g(k)} m/s^2/sqrt(s)",
                    "",
                )
            )
        else:
            rows.append(
                (
                    name,
                    f"{_g(n)} rad/sqrt(s)",
                    f"{_g(_times(n, _DEG * _SQRT_H))} deg/sqrt(h)",
                    f"{_g(b)} rad/s",
                    f"{_g(_times(b, _DEG * 3600))} deg/h",
                    f"{_g(tau)} s",
                    f"{_g(k)} rad/s/sqrt(s)",
                    f"{_g(_times(k, _DEG * 3600 * _SQRT_H))} deg/h/sqrt(h)",
                )
            )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines += ["", "model (each figure the largest of the three axes; Kalibr imu.yaml keys):"]
    units = {
        "accelerometer_noise_density": "m/s^2/sqrt(Hz)",
        "accelerometer_random_walk": "m/s^3/sqrt(Hz)",
        "accelerometer_bias_instability": "m/s^2",
        "gyroscope_noise_density": "rad/s/sqrt(Hz)",
        "gyroscope_random_walk": "rad/s^2/sqrt(Hz)",
        "gyroscope_bias_instability": "rad/s",
    }
    for key, unit in units.items():
        value = document.get(key)
        lines.append(
            f"  {key}: {_g(value) if value is not None else 'unknown'}"
            f"{' ' + unit if value is not None else ''}"
        )
    lines += [f"note: {n}" for n in document.get("notes") or []]
    return lines


@click.command("noise")
@click.argument("session", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Also write the noise model here (JSON, Kalibr key names), for 'imulog process --noise'.",
)
@click.option(
    "--out-dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("results"),
    show_default=True,
    help="Write OUT_DIR/<session>/allan.parquet and noise.json here.",
)
@click.option(
    "--start",
    type=float,
    metavar="S",
    help="Use the samples from S seconds after the first IMU sample (with or without "
    "--end), instead of the longest static interval.",
)
@click.option("--end", type=float, metavar="S", help="... up to S seconds.")
@click.option(
    "--all-intervals",
    is_flag=True,
    help="Pool every static interval the detector finds (e.g. the holds of a "
    "calibration session) instead of the longest.",
)
@click.option(
    "--confidence",
    type=click.FloatRange(0.5, 0.999),
    default=0.95,
    show_default=True,
    help="Level of the confidence intervals.",
)
@click.option("--view", is_flag=True, help="Show the Allan plot in the rerun viewer.")
@click.option(
    "--save",
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="FILE.rrd",
    help="Write the Allan plot to FILE.rrd (open it with `rerun FILE.rrd`).",
)
@click.option("--force", is_flag=True, help="Replace the --output or --save file if it exists.")
@reports_errors
def noise(
    session: Path,
    output: Path | None,
    out_dir: Path,
    start: float | None,
    end: float | None,
    all_intervals: bool,
    confidence: float,
    view: bool,
    save: Path | None,
    force: bool,
) -> None:
    """Allan deviation of each accelerometer and gyro axis of SESSION and its noise terms.

    SESSION is a static session (all of it is used), or any session (its longest static
    interval is used, and named), or an allan.parquet written before (shown again). Prints per
    axis the white noise (VRW / ARW), the bias instability (the flat minimum / 0.664, with its
    tau) and the rate random walk, where the record is long enough to show them, and writes
    OUT_DIR/<session>/allan.parquet and noise.json (docs/noise.md).
    """
    if view and save is not None:
        raise click.UsageError("give at most one of --view, --save")
    if start is not None and end is not None and end <= start:
        raise click.UsageError(f"--end ({end:g}) must be after --start ({start:g})")
    if (start is not None or end is not None) and all_intervals:
        raise click.UsageError("--start/--end and --all-intervals exclude each other")
    if output is not None:
        if output.suffix != ".json":
            fail(f"{output}: the noise model file must end in .json")
        if output.exists() and output.resolve() == session.resolve():
            fail(f"{output}: is the input; write the noise model to another file")
        if output.exists() and not force:
            fail(f"{output}: exists; give --force to replace it")
    from imulog.viewers.spawn import Target, check

    target = Target.save(save, overwrite=force) if save is not None else Target() if view else None
    if target is not None:
        check(target)  # before any work: no display, an existing .rrd
    from imulog.pipeline import noise_session as ns
    from imulog.pipeline.noise import document_json
    from imulog.pipeline.parquet_io import atomic_write_bytes

    if session.suffix == ".parquet":  # a result of before: show it again
        if start is not None or end is not None or all_intervals:
            raise click.UsageError(
                "--start/--end/--all-intervals apply to a session, not to an allan.parquet"
            )
        table, document = ns.read_allan(session)
        written: list[Path] = []
    else:
        _run, table, document, written = ns.noise_files(
            session,
            out_dir,
            start_s=start,
            end_s=end,
            all_intervals=all_intervals,
            confidence=confidence,
        )
        if output is not None:
            atomic_write_bytes(output, document_json(document).encode())
            written.append(output)
    for line in noise_lines(document):
        click.echo(line)
    if written:
        click.echo(f"wrote {', '.join(str(p) for p in written)}")
    if target is not None:
        from imulog.viewers.allan import recording_name, show

        click.echo(show(table, document, target, recording_name(session)))
