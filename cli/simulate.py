"""``imulog simulate``: write simulated sessions with known truth."""

from __future__ import annotations

from pathlib import Path

import click

from imulog.cli.common import reports_errors
from imulog.cli.serve import SERVE_OPTION_NAMES, serve_options, serve_session
from imulog.recorder.simulation import SimulatedSession, write_simulation
from imulog.recorder.simulation import simulate as simulate_sessions
from imulog.recorder.simulation.scenarios import SCENARIOS
from imulog.schemas.errors import InputError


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
        "stops": "stops",
        "stop_time": "stop_s",
        "repetitions": "repetitions",
        "hold": "hold_s",
        "started_at": "started_at",
    }
    return {names[k]: v for k, v in cli_options.items() if k in names and v is not None}


def output_paths(scenario: str, output: Path, sims: list[SimulatedSession]) -> list[Path]:
    """Where each session goes: ``output`` itself, or ``output/<name>.mcap`` for ``paper``."""
    if scenario == "paper":
        if output.exists() and not output.is_dir():
            raise InputError(str(output), "paper writes several files: -o must be a folder")
        return [output / f"{sim.name}.mcap" for sim in sims]
    if output.is_dir():
        raise InputError(str(output), f"is a folder; {scenario} writes one file, give its path")
    return [output]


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
@click.option("--rate", type=float, help="Sample rate in Hz (default 60).")
@click.option("--started-at", help="Start time, ISO 8601 UTC (default 2010-05-10T09:00:00Z).")
@click.option("--speed", type=float, help="drive: target speed, km/h (default 40).")
@click.option("--distance", type=float, help="drive: true distance, m (default 750).")
@click.option(
    "--static-time", type=float, help="drive/paper: static initialisation, s (drive 60, paper 900)."
)
@click.option("--end-static-time", type=float, help="drive: rest at the end, s (default 20).")
@click.option("--grade", type=float, help="drive: road grade, deg, climbing positive (default 0).")
@click.option("--grade-change", type=float, help="drive: grade change over the middle third, deg.")
@click.option("--tilt", type=float, help="drive: sensor pitched up against the car, deg.")
@click.option("--roll", type=float, help="drive: sensor rolled against the car, deg.")
@click.option("--stops", type=int, help="drive: extra stops on the way (default 0).")
@click.option("--stop-time", type=float, help="drive: length of each extra stop, s (default 20).")
@click.option("--repetitions", type=int, help="calibration/paper: repetitions (default 5).")
@click.option("--hold", type=float, help="calibration/paper: hold per position, s (default 60).")
@serve_options
@reports_errors
def simulate(scenario: str, output: Path | None, **options: object) -> None:
    """Simulate SCENARIO (calibration, drive or paper) with known truth.

    Writes the session (MCAP) and its truth beside it (<file>.truth.parquet).
    """
    served = {k: options.pop(k) for k in SERVE_OPTION_NAMES}  # --serve (recorder helper)
    if output is None and not served["serve"]:
        raise InputError("-o/--output", "required (unless --serve)")
    sims = simulate_sessions(scenario, **scenario_options(**options))
    if served["serve"]:
        return serve_session(sims[0], **served)
    for sim, path in zip(sims, output_paths(scenario, output, sims), strict=True):
        mcap_path, truth = write_simulation(sim, path)
        click.echo(
            f"{mcap_path}: {sim.session.metadata.kind}, {sim.session.duration_s:.1f} s, "
            f"{len(sim.session.imu)} samples ({truth.name})"
        )
