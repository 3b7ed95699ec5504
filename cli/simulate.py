"""``imulog simulate``: write simulated sessions with known truth."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from imulog.cli.common import reports_errors
from imulog.cli.serve import (
    SERVE_OPTION_NAMES,
    check_serve_options,
    serve_options,
    serve_session,
)
from imulog.recorder.outputs import check_output
from imulog.recorder.simulation import ROAD_CASES, SimulatedSession, truth_path, write_simulation
from imulog.recorder.simulation import simulate as simulate_sessions
from imulog.recorder.simulation.options import DEFAULT_DRIVE_STARTED_AT, DEFAULT_STARTED_AT
from imulog.recorder.simulation.scenarios import SCENARIOS
from imulog.schemas.errors import InputError, SessionFileError


def scenario_options(**cli_options: object) -> dict[str, object]:
    """Map the command's option names onto :func:`imulog.recorder.simulation.simulate`'s
    (``None`` = the scenario's default)."""
    names = {
        "seed": "seed",
        "rate": "rate_hz",
        "speed": "speed_kmh",
        "distance": "distance_m",
        "static_time": "static_s",
        "end_static_time": "end_static_s",
        "grade": "grade_deg",
        "grade_change": "grade_change_deg",
        "tilt": "tilt_deg",
        "roll": "roll_deg",
        "yaw": "yaw_deg",
        "stops": "stops",
        "stop_time": "stop_s",
        "repetitions": "repetitions",
        "hold": "hold_s",
        "started_at": "started_at",
        "case": "case",
        "turns": "turns",
        "turn_angle": "turn_deg",
        "turn_lateral_accel": "turn_lateral_accel",
        "hills": "hills_deg",
        "grade_step": "grade_step_deg",
        "grade_step_length": "grade_step_m",
        "bank": "bank_deg",
        "crossfall": "crossfall_deg",
        "body_pitch": "body_pitch_deg_per_mps2",
        "body_roll": "body_roll_deg_per_mps2",
        "obd_speed_rate": "obd_rate_hz",
        "gps_speed_rate": "gps_rate_hz",
        "odometer_at_stops": "odometer_at_stops",
        "road_truth": "road_truth",
        "gyro_scale_factor": "gyro_scale_factor",
        "gyro_misalignment": "gyro_misalignment_deg",
    }
    out = {names[k]: v for k, v in cli_options.items() if k in names and v is not None}
    if cli_options.get("duration_min") is not None:
        out["duration_s"] = 60.0 * float(cli_options["duration_min"])  # type: ignore[arg-type]
    return out


class _Triple(click.ParamType):
    """One number for all three axes, or three separated by commas (``0.005`` or
    ``0.005,-0.002,0``)."""

    name = "X[,Y,Z]"

    def convert(
        self, value: object, param: click.Parameter | None, ctx: click.Context | None
    ) -> tuple[float, ...]:
        if isinstance(value, tuple):
            return value
        try:
            parts = tuple(float(v) for v in str(value).split(","))
        except ValueError:
            parts = ()
        if len(parts) not in (1, 3):
            self.fail(
                f"expected one number or three separated by commas, got {value!r}", param, ctx
            )
        return parts * 3 if len(parts) == 1 else parts


def _drive_road_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """The real-road options of ``simulate drive`` (off by default)."""
    options = [
        click.option(
            "--case",
            type=click.Choice(list(ROAD_CASES)),
            help="drive: start from a named road case (the options given change it).",
        ),
        click.option("--turns", type=click.IntRange(min=0), help="drive: number of turns (0)."),
        click.option(
            "--turn-angle",
            type=click.FloatRange(0.0, 360.0),
            help="drive: largest turn, deg; each is 1/2 to 1 of it, left or right (90).",
        ),
        click.option(
            "--turn-lateral-accel",
            type=_POSITIVE,
            help="drive: peak lateral acceleration in turns at the cruise speed, m/s^2 (2).",
        ),
        click.option("--hills", type=float, help="drive: peak grade of smooth hills, +-deg (0)."),
        click.option(
            "--grade-step", type=float, help="drive: grade change inside the longest cruise, deg."
        ),
        click.option(
            "--grade-step-length", type=_POSITIVE, help="drive: length of the grade step, m (30)."
        ),
        click.option("--bank", type=float, help="drive: road roll into each turn (peak), deg."),
        click.option(
            "--crossfall", type=float, help="drive: constant road roll, deg, left side up (0)."
        ),
        click.option(
            "--body-pitch",
            type=float,
            help="drive: body pitch, deg per m/s^2 of acceleration, nose up accelerating (0).",
        ),
        click.option(
            "--body-roll",
            type=float,
            help="drive: body roll out of the turn, deg per m/s^2 of lateral acceleration (0).",
        ),
        click.option(
            "--duration-min",
            type=_POSITIVE,
            help="drive: session length, minutes (the distance is solved for it).",
        ),
        click.option(
            "--gyro-scale-factor",
            type=_Triple(),
            help="drive/calibration: gyro scale error per axis, e.g. 0.005 (+0.5 %).",
        ),
        click.option(
            "--gyro-misalignment",
            type=float,
            help="drive/calibration: gyro axes' non-orthogonality, deg (0).",
        ),
        click.option(
            "--obd-speed-rate", type=_DURATION, help="drive: OBD-II speed readings, Hz (0: none)."
        ),
        click.option(
            "--gps-speed-rate", type=_DURATION, help="drive: GPS speed readings, Hz (0: none)."
        ),
        click.option(
            "--odometer-at-stops",
            is_flag=True,
            default=None,
            help="drive: an odometer reading at every stop too.",
        ),
        click.option(
            "--road-truth/--no-road-truth",
            default=None,
            help="drive: road columns and segments in the truth (default: unless a plain drive).",
        ),
    ]
    for option in reversed(options):
        func = option(func)
    return func


def check_outputs(scenario: str, output: Path, force: bool) -> None:
    """Before simulating: ``output`` can take what ``scenario`` writes (a ``.mcap`` file that is
    new, or ``force``; ``paper``: a folder).

    Raises:
        SessionFileError: it cannot.
    """
    if scenario == "paper":
        if output.exists() and not output.is_dir():
            raise InputError(str(output), "paper writes several files: -o must be a folder")
        return
    check_output(output, force=True)  # the suffix, not a folder; existing: _check_free
    _check_free(output, force)


def _check_free(path: Path, force: bool) -> None:
    """``path`` and its truth file do not exist, or ``force``."""
    for p in (path, truth_path(path)):
        if p.exists() and not force:
            raise SessionFileError(p, "exists; choose another name or pass --force")


def output_paths(scenario: str, output: Path, sims: list[SimulatedSession]) -> list[Path]:
    """Where each session goes: ``output`` itself, or ``output/<name>.mcap`` for ``paper``."""
    if scenario == "paper":
        if output.exists() and not output.is_dir():
            raise InputError(str(output), "paper writes several files: -o must be a folder")
        return [output / f"{sim.name}.mcap" for sim in sims]
    if output.is_dir():
        raise InputError(str(output), f"is a folder; {scenario} writes one file, give its path")
    return [output]


_DURATION = click.FloatRange(min=0.0)
_POSITIVE = click.FloatRange(min=0.0, min_open=True)


@click.command("simulate")
@click.argument("scenario", type=click.Choice(SCENARIOS))
@click.option(
    "-o",
    "--output",
    type=click.Path(path_type=Path),
    default=None,  # required unless --serve (recorder helper)
    help="Session file (.mcap); for 'paper' a folder.",
)
@click.option("--seed", type=int, help="Random seed (default 0).")
@click.option("--rate", type=click.FloatRange(1.0, 10000.0), help="Sample rate in Hz (default 60).")
@click.option(
    "--started-at",
    help=f"Start time, ISO 8601 UTC (default: calibration and paper {DEFAULT_STARTED_AT}, "
    f"drive {DEFAULT_DRIVE_STARTED_AT}, the day after).",
)
@click.option("--speed", type=_POSITIVE, help="drive: target speed, km/h (default 40).")
@click.option("--distance", type=_POSITIVE, help="drive: true distance, m (default 750).")
@click.option(
    "--static-time",
    type=_DURATION,
    help="drive/paper: static initialisation, s (drive 60, paper 900).",
)
@click.option("--end-static-time", type=_DURATION, help="drive: rest at the end, s (default 20).")
@click.option("--grade", type=float, help="drive: road grade, deg, climbing positive (default 0).")
@click.option("--grade-change", type=float, help="drive: grade change over the middle third, deg.")
@click.option(
    "--tilt",
    "--mount-tilt",
    "tilt",
    type=float,
    help="drive: sensor pitched up against the car, deg.",
)
@click.option(
    "--roll", "--mount-roll", "roll", type=float, help="drive: sensor rolled against the car, deg."
)
@click.option(
    "--yaw",
    "--mount-yaw",
    "yaw",
    type=float,
    help="drive: sensor turned left against the car, deg.",
)
@click.option(
    "--stops", type=click.IntRange(min=0), help="drive: extra stops on the way (default 0)."
)
@click.option(
    "--stop-time",
    "--stop-s",
    "stop_time",
    type=_DURATION,
    help="drive: length of each extra stop, s (default 20).",
)
@_drive_road_options
@click.option(
    "--repetitions",
    type=click.IntRange(min=1),
    help="calibration/paper: repetitions (default 5).",
)
@click.option(
    "--hold", type=_POSITIVE, help="calibration/paper: hold per position, s (default 60)."
)
@click.option("--force", is_flag=True, help="Overwrite existing session and truth files.")
@serve_options
@reports_errors
def simulate(scenario: str, output: Path | None, force: bool, **options: object) -> None:
    """Simulate SCENARIO (calibration, drive or paper) with known truth.

    Writes the session (MCAP) and its truth beside it (<file>.truth.parquet).
    """
    served = {k: options.pop(k) for k in SERVE_OPTION_NAMES}  # --serve (recorder helper)
    if served["serve"]:
        check_serve_options(**served)
    elif output is None:
        raise InputError("-o/--output", "required (unless --serve)")
    else:
        check_outputs(scenario, output, force)
    sims = simulate_sessions(scenario, **scenario_options(**options))
    if served["serve"]:
        return serve_session(sims[0], **served)
    paths = output_paths(scenario, output, sims)
    for path in paths:
        _check_free(path, force)
    for sim, path in zip(sims, paths, strict=True):
        mcap_path, truth = write_simulation(sim, path)
        click.echo(
            f"{mcap_path}: {sim.session.metadata.kind}, {sim.session.duration_s:.1f} s, "
            f"{len(sim.session.imu)} samples ({truth.name})"
        )
