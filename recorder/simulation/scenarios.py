"""Scenarios: a six-position calibration, a drive, and the paper's set of both.

Each ``simulate_*`` function is pure: it returns a :class:`SimulatedSession`, the
:class:`~imulog.schemas.session.Session` the sensor would have recorded plus the truth table
(columns in :data:`TRUTH_COLUMNS`, parameters as JSON under the schema metadata key
``imulog.truth``). Random draws come from ``numpy.random.default_rng([seed, session, stream])``
with one stream per error source, so changing one option does not reshuffle unrelated noise.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

import numpy as np
import pyarrow as pa

from imulog.recorder.simulation import options as st
from imulog.recorder.simulation import references as refs
from imulog.recorder.simulation import sensor_model as sm
from imulog.recorder.simulation import trajectory as tr
from imulog.recorder.simulation.drive_profile import drive_profile
from imulog.recorder.simulation.options import (
    DEFAULT_STARTED_AT,
    CalibrationOptions,
    Common,
    DriveOptions,
)
from imulog.schemas import topics
from imulog.schemas.earth import gravity
from imulog.schemas.errors import InputError
from imulog.schemas.session import Events, ImuFrames, MagFrames, Session, SessionMetadata
from imulog.schemas.version import imulog_version

#: Schema metadata key of the truth table holding the parameters (JSON).
TRUTH_METADATA_KEY = b"imulog.truth"
#: Columns of the truth table, in order (units in samples/README.md).
TRUTH_COLUMNS = (
    "stamp_ns",
    "specific_force_x", "specific_force_y", "specific_force_z",
    "angular_rate_x", "angular_rate_y", "angular_rate_z",
    "acceleration", "velocity", "distance", "pitch",
    "bias_x", "bias_y", "bias_z",
    "moving",
)  # fmt: skip
#: Order of the calibration positions within one repetition.
POSITION_ORDER = ("x_up", "x_down", "y_up", "y_down", "z_up", "z_down")


@dataclass
class SimulatedSession:
    """A simulated session, its truth table, and the file name stem it is written under."""

    name: str
    session: Session
    truth: pa.Table


def _start_ns(started_at: str) -> int:
    try:
        when = datetime.fromisoformat(started_at)
    except ValueError as err:
        raise InputError("started_at", f"not an ISO 8601 time: {started_at!r}") from err
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    delta = when - datetime(1970, 1, 1, tzinfo=UTC)
    return (delta.days * 86400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000


def _iso(start_ns: int) -> str:
    when = datetime(1970, 1, 1, tzinfo=UTC) + timedelta(microseconds=start_ns // 1000)
    return when.strftime("%Y-%m-%dT%H:%M:%S.%fZ" if when.microsecond else "%Y-%m-%dT%H:%M:%SZ")


def _check_common(opts: Common) -> None:
    if not opts.rate_hz > 0:
        raise InputError("rate", f"must be positive, got {opts.rate_hz} Hz")


def _turn_on(opts: Common) -> tuple[np.ndarray, np.ndarray]:
    """The day's turn-on offsets of accelerometer bias (m/s^2) and gyro bias (rad/s)."""
    rng = np.random.default_rng([opts.seed, st.TURN_ON, opts.day])
    accel = rng.standard_normal(3) * np.asarray(opts.sensor.turn_on_bias_sigma)
    gyro = rng.standard_normal(3) * opts.sensor.gyro_turn_on_sigma
    return accel, gyro


@dataclass
class _Motion:
    """True kinematics per sample, sensor frame."""

    specific_force: np.ndarray  # (n, 3) m/s^2
    angular_rate: np.ndarray  # (n, 3) rad/s
    magnetic_field: np.ndarray  # (n, 3) T
    acceleration: np.ndarray  # (n,) m/s^2 along track
    velocity: np.ndarray  # (n,) m/s
    distance: np.ndarray  # (n,) m
    pitch: np.ndarray  # (n,) rad
    moving: np.ndarray  # (n,) bool
    vibration_speed: np.ndarray  # (n,) m/s, drives the road vibration
    engine_on: bool
    vehicle_to_sensor: np.ndarray  # (3, 3)


def _sense(
    opts: Common, motion: _Motion, t_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, object]]:
    """Sensor outputs (accelerometer, gyro, magnetometer) and the true bias per sample."""
    p, n, rate = opts.sensor, len(t_s), opts.rate_hz
    accel_turn_on, gyro_turn_on = _turn_on(opts)
    walk = sm.random_walk(st.rng(opts, st.BIAS_WALK), t_s, p.bias_random_walk)
    bias = np.asarray(p.bias) + accel_turn_on + walk
    disturbance = sm.white_noise(st.rng(opts, st.ACCEL_NOISE), n, p.noise_density, rate)
    disturbance += sm.vibration(
        st.rng(opts, st.VIBRATION),
        motion.vibration_speed,
        motion.engine_on,
        p,
        rate,
        motion.vehicle_to_sensor,
    )
    accel = sm.accelerometer_output(motion.specific_force, bias, p, disturbance)
    gyro_bias = np.asarray(p.gyro_bias) + gyro_turn_on
    gyro = motion.angular_rate + gyro_bias
    gyro += sm.white_noise(st.rng(opts, st.GYRO_NOISE), n, p.gyro_noise_density, rate)
    mag = motion.magnetic_field + st.rng(opts, st.MAG_NOISE).standard_normal((n, 3)) * p.mag_noise
    drawn = {
        "turn_on_bias": accel_turn_on.tolist(),
        "accel_noise_std_per_sample": p.noise_density * float(np.sqrt(rate)),
        "gyro_bias_total": gyro_bias.tolist(),
        "gyro_turn_on_bias": gyro_turn_on.tolist(),
    }
    return accel, gyro, mag, bias, drawn


def _truth_table(stamp_ns: np.ndarray, motion: _Motion, bias: np.ndarray, meta: dict) -> pa.Table:
    f, w = motion.specific_force, motion.angular_rate
    columns = [
        stamp_ns,
        f[:, 0],
        f[:, 1],
        f[:, 2],
        w[:, 0],
        w[:, 1],
        w[:, 2],
        motion.acceleration,
        motion.velocity,
        motion.distance,
        motion.pitch,
        bias[:, 0],
        bias[:, 1],
        bias[:, 2],
        motion.moving,
    ]
    table = pa.table(dict(zip(TRUTH_COLUMNS, columns, strict=True)))
    return table.replace_schema_metadata({TRUTH_METADATA_KEY: json.dumps(meta, sort_keys=True)})


def _assemble(
    name: str,
    kind: str,
    opts: Common,
    motion: _Motion,
    events: list[tuple[int, str, str, str]],
    speed: dict,
    distance: dict,
    scenario: dict,
    notes: str,
) -> SimulatedSession:
    """Build the Session and truth table from the true motion (I/O free)."""
    n = len(motion.velocity)
    start_ns = _start_ns(opts.started_at)
    stamp_ns, t_s = tr.sample_times(n, opts.rate_hz, start_ns)
    accel, gyro, mag, bias, drawn = _sense(opts, motion, t_s)
    latency_rng = st.rng(opts, st.LATENCY)
    log_ns = stamp_ns + np.rint(latency_rng.uniform(*opts.log_latency_s, size=n) * 1e9).astype(
        np.int64
    )
    index = np.array([e[0] for e in events], dtype=np.int64)
    ev = Events(
        stamp_ns=stamp_ns[index],
        kind=[e[1] for e in events],
        label=[e[2] for e in events],
        text=[e[3] for e in events],
        log_ns=stamp_ns[index]
        + np.rint(latency_rng.uniform(0.05, 0.5, len(index)) * 1e9).astype(np.int64),
    )
    step = max(1, round(opts.rate_hz / opts.mag_rate_hz)) if opts.mag_rate_hz else 1
    metadata = SessionMetadata(
        kind=kind,
        vehicle="simulated",
        sensor="simulated MotionNode",
        protocol="simulator",
        rate_hz=float(opts.rate_hz),
        latitude_deg=float(opts.latitude_deg),
        height_m=float(opts.height_m),
        started_at=_iso(start_ns),
        imulog_version=imulog_version(),
        notes=notes,
    )
    session = Session(
        metadata=metadata,
        imu=ImuFrames(stamp_ns, accel, gyro, log_ns),
        mag=MagFrames(stamp_ns[::step], mag[::step], log_ns[::step]),
        speed=speed(stamp_ns, t_s) if callable(speed) else speed,
        distance=distance(stamp_ns) if callable(distance) else distance,
        events=ev,
    )
    meta = {
        "scenario": scenario,
        "seed": opts.seed,
        "session": opts.session,
        "day": opts.day,
        "rate_hz": opts.rate_hz,
        "gravity": float(gravity(opts.latitude_deg, opts.height_m)),
        "sensor": opts.sensor.to_json_dict(),
        "references": {
            k: (list(v) if isinstance(v, tuple) else v)
            for k, v in dataclasses.asdict(opts.references).items()
        },
        **drawn,
    }
    return SimulatedSession(name, session, _truth_table(stamp_ns, motion, bias, meta))


# --- calibration ---------------------------------------------------------------------------------


def _calibration_motion(
    opts: CalibrationOptions,
) -> tuple[_Motion, list[tuple[int, str, str, str]]]:
    rate, g = opts.rate_hz, float(gravity(opts.latitude_deg, opts.height_m))
    n_hold, n_turn = int(round(opts.hold_s * rate)), int(round(opts.rotation_s * rate))
    if opts.repetitions < 1 or n_hold < 2 or n_turn < 2:
        raise InputError(
            "calibration", "needs at least 1 repetition, 2 samples per hold and per turn"
        )
    sequence = [(rep, pos) for rep in range(1, opts.repetitions + 1) for pos in POSITION_ORDER]
    orientations, rates, events, moving = [], [], [], []
    index = 0
    for k, (rep, pos) in enumerate(sequence):
        here = tr.POSITIONS[pos]
        orientations.append(np.broadcast_to(here, (n_hold, 3, 3)))
        rates.append(np.zeros((n_hold, 3)))
        moving.append(np.zeros(n_hold, dtype=bool))
        events.append((index, "position", pos, f"rep={rep} end={{last}}"))
        index += n_hold
        if k + 1 < len(sequence):
            t_turn = np.arange(1, n_turn) / rate
            orient, omega = tr.rotation_between(
                here, tr.POSITIONS[sequence[k + 1][1]], t_turn, opts.rotation_s
            )
            orientations.append(orient)
            rates.append(omega)
            moving.append(np.ones(n_turn - 1, dtype=bool))
            events.append((index, "position", "moving", ""))
            index += n_turn - 1
    sensor_to_level = np.concatenate(orientations)
    n = len(sensor_to_level)
    b_level = sm.earth_magnetic_field(opts.latitude_deg, opts.heading_deg)
    zeros = np.zeros(n)
    motion = _Motion(
        specific_force=g * sensor_to_level[:, 2, :],  # R^T (0, 0, g): row z of sensor-to-level
        angular_rate=np.concatenate(rates),
        magnetic_field=np.einsum("nji,j->ni", sensor_to_level, b_level),
        acceleration=zeros,
        velocity=zeros.copy(),
        distance=zeros.copy(),
        pitch=tr.x_axis_pitch(sensor_to_level),
        moving=np.concatenate(moving),
        vibration_speed=zeros.copy(),
        engine_on=False,
        vehicle_to_sensor=np.eye(3),
    )
    return motion, events


def _with_hold_ends(
    events: list[tuple[int, str, str, str]], stamp_ns: np.ndarray, n_hold: int
) -> list:
    """Fill ``end=`` of each hold with the stamp of its last sample."""
    return [
        (i, k, lab, txt.replace("{last}", str(int(stamp_ns[i + n_hold - 1]))))
        for i, k, lab, txt in events
    ]


def simulate_calibration(
    opts: CalibrationOptions | None = None, name: str = "calibration"
) -> SimulatedSession:
    """Six-position static calibration (sensor on a level table, engine off): for each of
    ``repetitions`` the positions ``x_up, x_down, y_up, y_down, z_up, z_down`` held ``hold_s``
    each, turned ``rotation_s`` between them. Events: kind ``position``, label the position,
    stamped at the hold's first sample, text ``rep=<r> end=<ns of the hold's last sample>``;
    label ``moving`` at the first sample of each turn."""
    opts = opts or CalibrationOptions()
    _check_common(opts)
    motion, events = _calibration_motion(opts)
    stamp_ns, _ = tr.sample_times(len(motion.velocity), opts.rate_hz, _start_ns(opts.started_at))
    events = _with_hold_ends(events, stamp_ns, int(round(opts.hold_s * opts.rate_hz)))
    scenario = {"name": "calibration", **_options_json(opts)}
    notes = (
        f"simulated six-position calibration: {opts.repetitions} x {opts.hold_s:g} s per position, "
        f"seed {opts.seed}"
    )
    return _assemble(name, "calibration", opts, motion, events, {}, {}, scenario, notes)


def _options_json(opts: Common) -> dict[str, object]:
    out = {}
    for f in dataclasses.fields(opts):
        if f.name in ("sensor", "references"):
            continue
        value = getattr(opts, f.name)
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


# --- drive ---------------------------------------------------------------------------------------


def _drive_motion(opts: DriveOptions) -> tuple[_Motion, list[tuple[int, str, str, str]], dict]:
    rate, g = opts.rate_hz, float(gravity(opts.latitude_deg, opts.height_m))
    segments, scale = drive_profile(opts)
    _, t_s = tr.sample_times(tr.segments_length(segments), rate, 0)
    acceleration = tr.acceleration_profile(segments, t_s) * scale
    velocity, distance = tr.integrate(acceleration, t_s)
    theta, theta_rate = tr.road_pitch(
        distance,
        velocity,
        opts.distance_m,
        np.radians(opts.grade_deg),
        np.radians(opts.grade_change_deg),
    )
    mount = tr.mounting_rotation(opts.roll_deg, opts.tilt_deg, opts.yaw_deg)
    vehicle_to_level = tr.pitch_matrices(theta)
    sensor_to_level = vehicle_to_level @ mount
    b_level = sm.earth_magnetic_field(opts.latitude_deg, opts.heading_deg)
    motion = _Motion(
        specific_force=tr.vehicle_specific_force(acceleration, velocity, theta, theta_rate, g)
        @ mount,
        angular_rate=tr.vehicle_angular_rate(theta_rate) @ mount,
        magnetic_field=np.einsum("nji,j->ni", sensor_to_level, b_level),
        acceleration=acceleration,
        velocity=velocity,
        distance=distance,
        pitch=tr.x_axis_pitch(sensor_to_level),
        moving=velocity > 1e-9,
        vibration_speed=np.abs(velocity),
        engine_on=True,
        vehicle_to_sensor=mount.T,
    )
    events = [(i, "phase", phase, "") for i, phase in tr.phase_starts(segments)]
    moving_t = t_s[motion.moving]
    window = (float(moving_t[0]), float(moving_t[-1]))
    return motion, events, {"t_s": t_s, "window": window, "scale": scale}


def simulate_drive(opts: DriveOptions | None = None, name: str = "drive") -> SimulatedSession:
    """A straight drive: static ``static_s``, accelerate (gear-shift dips) to ``speed_kmh``, cruise
    with small speed changes, brake to a stop (``stops`` more times: pause ``stop_s``, accelerate,
    cruise, brake), static ``end_static_s``. The true distance is ``distance_m``. Events: kind
    ``phase``, label ``static``/``accelerate``/``cruise``/``brake``, at each phase's first sample.
    References: speedometer (every 5-10 s while moving) and odometer (first and last sample)."""
    opts = opts or DriveOptions()
    _check_common(opts)
    motion, events, extra = _drive_motion(opts)
    start_count = float(st.rng(opts, st.ODOMETER).uniform(5_000_000.0, 150_000_000.0))

    def speed(stamp_ns: np.ndarray, t_s: np.ndarray) -> dict:
        readings = refs.speedometer(
            st.rng(opts, st.SPEEDOMETER),
            stamp_ns,
            t_s,
            motion.velocity,
            extra["window"],
            opts.references,
        )
        return {topics.SPEEDOMETER: readings}

    def distance(stamp_ns: np.ndarray) -> dict:
        readings = refs.odometer(
            st.rng(opts, st.ODOMETER + 100), stamp_ns, motion.distance, start_count, opts.references
        )
        return {topics.ODOMETER: readings}

    scenario = {
        "name": "drive",
        **_options_json(opts),
        "odometer_start_count_m": start_count,
        "profile_scale": extra["scale"],
        "mounting_rotation": tr.mounting_rotation(
            opts.roll_deg, opts.tilt_deg, opts.yaw_deg
        ).tolist(),
    }
    notes = (
        f"simulated drive: {opts.speed_kmh:g} km/h, {opts.distance_m:g} m, "
        f"static {opts.static_s:g} s, {opts.stops} extra stop(s), "
        f"grade {opts.grade_deg:g} deg, tilt {opts.tilt_deg:g} deg, "
        f"seed {opts.seed}"
    )
    return _assemble(name, "drive", opts, motion, events, speed, distance, scenario, notes)


# --- the paper ------------------------------------------------------------------------------------

#: The paper's drives: (speed km/h, odometer distance m).
PAPER_DRIVES = ((40.0, 750.0), (60.0, 1050.0), (75.0, 1100.0))
#: The paper's static initialisation before each drive (s), "about 15 minutes".
PAPER_STATIC_S = 900.0


def paper_drive_name(speed_kmh: float) -> str:
    """File stem of a paper drive, e.g. ``drive_40kmh``."""
    return f"drive_{speed_kmh:g}kmh"


def simulate_paper(
    seed: int = 0,
    rate_hz: float = 60.0,
    static_s: float = PAPER_STATIC_S,
    calibration: CalibrationOptions | None = None,
    started_at: str = DEFAULT_STARTED_AT,
    drive_day: int = 1,
) -> list[SimulatedSession]:
    """The paper's sessions: one six-position calibration (``calibration`` options, defaults 5 x
    60 s) on day 0 starting at ``started_at``, then the three drives (40 km/h 750 m, 60 km/h
    1050 m, 75 km/h 1100 m) on ``drive_day`` (a new turn-on bias), one hour apart, each with a
    static initialisation of ``static_s`` seconds (the paper's 15 min by default)."""
    cal_opts = calibration or CalibrationOptions()
    cal_opts = dataclasses.replace(
        cal_opts, seed=seed, rate_hz=rate_hz, started_at=started_at, day=0, session=0
    )
    out = [simulate_calibration(cal_opts)]
    first = _start_ns(started_at) + drive_day * 86_400_000_000_000 + 3_600_000_000_000
    for k, (speed, dist) in enumerate(PAPER_DRIVES):
        opts = DriveOptions(
            seed=seed,
            rate_hz=rate_hz,
            started_at=_iso(first + k * 3_600_000_000_000),
            day=drive_day,
            session=k + 1,
            speed_kmh=speed,
            distance_m=dist,
            static_s=static_s,
        )
        out.append(simulate_drive(opts, paper_drive_name(speed)))
    return out


#: Scenario names of :func:`simulate`.
SCENARIOS = ("calibration", "drive", "paper")


def simulate(scenario: str, **options: object) -> list[SimulatedSession]:
    """The sessions of ``scenario`` (``calibration``, ``drive`` or ``paper``) for ``options``:
    field names of :class:`CalibrationOptions` / :class:`DriveOptions`; for ``paper``: ``seed``,
    ``rate_hz``, ``static_s``, ``started_at`` and the calibration's ``repetitions``, ``hold_s``,
    ``rotation_s``. ``None`` values mean the default.

    Raises:
        InputError: an unknown scenario or an option the scenario does not take.
    """
    given = {k: v for k, v in options.items() if v is not None}
    if scenario == "paper":
        cal_fields = {"repetitions", "hold_s", "rotation_s"}
        top = {k: given.pop(k) for k in ("seed", "rate_hz", "static_s", "started_at") if k in given}
        _reject(scenario, set(given) - cal_fields)
        return simulate_paper(**top, calibration=CalibrationOptions(**given))  # type: ignore[arg-type]
    kinds = {
        "calibration": (CalibrationOptions, simulate_calibration),
        "drive": (DriveOptions, simulate_drive),
    }
    if scenario not in kinds:
        raise InputError("scenario", f"unknown {scenario!r}; choose one of {', '.join(SCENARIOS)}")
    cls, run = kinds[scenario]
    _reject(scenario, set(given) - {f.name for f in dataclasses.fields(cls)})
    return [run(cls(**given))]  # type: ignore[arg-type]


def _reject(scenario: str, unknown: set[str]) -> None:
    if unknown:
        raise InputError(scenario, f"does not take option(s) {', '.join(sorted(unknown))}")
