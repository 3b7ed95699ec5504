"""A static noise recording: the sensor at rest on a level table, engine off, for a long time.

What ``imulog noise`` characterises: with nothing moving, the accelerometer and gyro outputs are
their constant offsets plus the noise terms of the sensor model (white noise, flicker bias
instability, bias random walk), so the session has a known Allan curve
(:func:`expected_allan_deviation`). The session's kind is ``drive`` (a car standing still,
engine off: ``imulog process`` takes it as a drive that goes nowhere), with one ``static`` phase.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from imulog.recorder.simulation import sensor_model as sm
from imulog.recorder.simulation import trajectory as tr
from imulog.recorder.simulation.options import DEFAULT_DRIVE_STARTED_AT, Common
from imulog.recorder.simulation.scenarios import (
    SimulatedSession,
    _assemble,
    _check_common,
    _Motion,
    _options_json,
)
from imulog.schemas.earth import gravity
from imulog.schemas.errors import InputError
from imulog.schemas.events import PHASE_KIND, STATIC_PHASE


def noise_sensor() -> sm.SensorParameters:
    """The default sensor of a static session: the usual one (white noise 2.6e-3 m/s^2/sqrt(Hz)
    and 3.9e-4 rad/s/sqrt(Hz), the accelerometer's bias random walk of 2e-5 m/s^2/sqrt(s)) with
    a flicker bias instability of 1e-3 m/s^2 (102 micro-g) and 2e-5 rad/s (4.1 deg/h), a gyro bias
    random walk of 1e-5 rad/s/sqrt(s) (124 deg/h/sqrt(h)), both random walks stepping at every
    sample. In two hours the accelerometer shows a flicker floor from ~15 s on, the gyro a
    random walk rising from ~70 s (its floor lies below the crossing, unseen)."""
    return sm.SensorParameters(
        bias_instability=1e-3,
        gyro_bias_instability=2e-5,
        gyro_bias_random_walk=1e-5,
        bias_random_walk_step_s=0.0,
    )


@dataclass(frozen=True)
class StaticOptions(Common):
    """A static session: ``static_s`` seconds at rest with the axis ``position`` (``x_up`` ...
    ``z_down``) up; 100 Hz and :func:`noise_sensor` by default."""

    rate_hz: float = 100.0
    started_at: str = DEFAULT_DRIVE_STARTED_AT
    static_s: float = 7200.0
    position: str = "z_up"
    sensor: sm.SensorParameters = field(default_factory=noise_sensor)


def simulate_static(opts: StaticOptions | None = None, name: str = "static") -> SimulatedSession:
    """The static session of ``opts`` (see the module docstring). Events: one ``phase``
    ``static`` at the first sample.

    Raises:
        InputError: a bad rate, duration or position.
    """
    opts = opts or StaticOptions()
    _check_common(opts)
    n = int(round(opts.static_s * opts.rate_hz))
    if n < 3:
        raise InputError(
            "static", f"needs at least 3 samples, got {opts.static_s} s at {opts.rate_hz} Hz"
        )
    if opts.position not in tr.POSITIONS:
        raise InputError(
            "position", f"unknown {opts.position!r}; choose one of {', '.join(tr.POSITIONS)}"
        )
    g = float(gravity(opts.latitude_deg, opts.height_m))
    sensor_to_level = np.broadcast_to(tr.POSITIONS[opts.position], (n, 3, 3))
    level_field = sm.earth_magnetic_field(opts.latitude_deg, opts.heading_deg)
    zeros = np.zeros(n)
    motion = _Motion(
        specific_force=g * np.ascontiguousarray(sensor_to_level[:, 2, :]),
        angular_rate=np.zeros((n, 3)),
        magnetic_field=np.einsum("nji,j->ni", sensor_to_level, level_field),
        acceleration=zeros,
        velocity=zeros.copy(),
        distance=zeros.copy(),
        pitch=tr.x_axis_pitch(sensor_to_level),
        moving=np.zeros(n, dtype=bool),
        vibration_speed=zeros.copy(),
        engine_on=False,
        vehicle_to_sensor=np.eye(3),
    )
    scenario = {"name": "static", **_options_json(opts)}
    notes = (
        f"simulated static noise recording: {opts.static_s:g} s at {opts.rate_hz:g} Hz, "
        f"{opts.position}, engine off, seed {opts.seed}"
    )
    return _assemble(
        name=name,
        kind="drive",
        opts=opts,
        motion=motion,
        events=[(0, PHASE_KIND, STATIC_PHASE, "")],
        speed={},
        distance={},
        scenario=scenario,
        notes=notes,
    )


def expected_allan_deviation(tau: np.ndarray, opts: StaticOptions) -> dict[str, np.ndarray]:
    """The Allan deviation that the sensor model of ``opts`` gives each axis of a static
    session (``accelerometer`` m/s^2, ``gyroscope`` rad/s; the same on every axis) at ``tau``
    (s, multiples of the sample interval): the sum of the variances of its independent terms,
    each exact for the process as simulated:

    - white noise of density ``N``: ``N^2 / tau``;
    - flicker of coefficient ``B``: :func:`~imulog.recorder.simulation.sensor_model.
      flicker_allan_variance` (``0.664^2 B^2`` over most of the range);
    - a random walk ``K`` stepping at every sample (``bias_random_walk_step_s`` 0), increments of
      variance ``q = K^2 dt``: ``q (2 m^2 + 1) / (6 m)`` at ``m = tau / dt`` samples, i.e.
      ``K^2 tau / 3 + K^2 dt^2 / (6 tau)``.

    Raises:
        ValueError: a random walk that steps less often than every sample (its curve is not
            this one), or vibration (the engine is off in a static session).
    """
    p, rate = opts.sensor, opts.rate_hz
    if p.bias_random_walk_step_s > 0 and (p.bias_random_walk > 0 or p.gyro_bias_random_walk > 0):
        raise ValueError(
            "the expected curve is for random walks stepping at every sample "
            "(bias_random_walk_step_s = 0)"
        )
    tau = np.asarray(tau, dtype=np.float64)
    n = int(round(opts.static_s * rate))
    dt = 1.0 / rate

    def curve(density: float, instability: float, walk: float) -> np.ndarray:
        var = density**2 / tau + walk**2 * (2.0 * tau**2 + dt**2) / (6.0 * tau)
        if instability > 0:
            var = var + sm.flicker_allan_variance(tau, n, instability, rate)
        return np.sqrt(var)

    return {
        "accelerometer": curve(p.noise_density, p.bias_instability, p.bias_random_walk),
        "gyroscope": curve(p.gyro_noise_density, p.gyro_bias_instability, p.gyro_bias_random_walk),
    }


def with_sensor(opts: StaticOptions, **sensor: object) -> StaticOptions:
    """``opts`` with some :class:`~imulog.recorder.simulation.sensor_model.SensorParameters`
    fields changed."""
    return dataclasses.replace(opts, sensor=dataclasses.replace(opts.sensor, **sensor))
