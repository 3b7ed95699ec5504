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
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

import numpy as np
import pyarrow as pa

from imulog.recorder.simulation import kinematics as kin
from imulog.recorder.simulation import options as st
from imulog.recorder.simulation import references as refs
from imulog.recorder.simulation import road as rd
from imulog.recorder.simulation import sensor_model as sm
from imulog.recorder.simulation import trajectory as tr
from imulog.recorder.simulation.cases import ROAD_CASES
from imulog.recorder.simulation.drive_profile import drive_profile, legs, phase_runs, with_duration
from imulog.recorder.simulation.options import (
    DEFAULT_STARTED_AT,
    CalibrationOptions,
    Common,
    DriveOptions,
)
from imulog.schemas import topics
from imulog.schemas.earth import gravity
from imulog.schemas.errors import InputError
from imulog.schemas.events import (
    CRUISE_PHASE,
    MOVING,
    PHASE_KIND,
    POSITION_KIND,
    POSITIONS,
    hold_text,
)
from imulog.schemas.session import Events, ImuFrames, MagFrames, Session, SessionMetadata
from imulog.schemas.units import MPS_PER_KMH
from imulog.schemas.version import imulog_version

#: Schema metadata key of the truth table holding the parameters (JSON).
TRUTH_METADATA_KEY = b"imulog.truth"
#: Columns of the truth table, in order (units in samples/README.md).
TRUTH_COLUMNS = (
    "stamp_ns",
    "specific_force_x",
    "specific_force_y",
    "specific_force_z",
    "angular_rate_x",
    "angular_rate_y",
    "angular_rate_z",
    "acceleration",
    "velocity",
    "distance",
    "pitch",
    "bias_x",
    "bias_y",
    "bias_z",
    "moving",
)
#: Columns a drive's truth table has after :data:`TRUTH_COLUMNS` when ``road_truth`` is on (units
#: and frames in samples/README.md): the road, the vehicle's attitude, its rates and velocity in
#: the vehicle frame, and the drive between two stops each sample belongs to (-1 at rest).
ROAD_TRUTH_COLUMNS = (
    "road_pitch",
    "road_roll",
    "vehicle_pitch",
    "vehicle_roll",
    "yaw",
    "yaw_rate",
    "lateral_acceleration",
    "vehicle_velocity_x",
    "vehicle_velocity_y",
    "vehicle_velocity_z",
    "segment",
)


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
    road: dict[str, np.ndarray] | None = None  # ROAD_TRUTH_COLUMNS but "segment", per sample


def _sense(
    opts: Common, motion: _Motion, t_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, object]]:
    """Sensor outputs (accelerometer, gyro, magnetometer) and the true bias per sample."""
    p, n, rate = opts.sensor, len(t_s), opts.rate_hz
    accel_turn_on, gyro_turn_on = _turn_on(opts)
    walk = sm.random_walk(
        st.rng(opts, st.BIAS_WALK), t_s, p.bias_random_walk, p.bias_random_walk_step_s
    )
    bias = np.asarray(p.bias) + accel_turn_on + walk
    if p.bias_instability > 0:
        bias = bias + sm.flicker_noise(st.rng(opts, st.BIAS_FLICKER), n, p.bias_instability, rate)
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
    gyro = sm.gyro_output(motion.angular_rate, p) + gyro_bias
    gyro += sm.white_noise(st.rng(opts, st.GYRO_NOISE), n, p.gyro_noise_density, rate)
    if p.gyro_bias_instability > 0 or p.gyro_bias_random_walk > 0:
        gyro += sm.bias_drift(
            st.rng(opts, st.GYRO_FLICKER),
            st.rng(opts, st.GYRO_BIAS_WALK),
            t_s,
            rate,
            p.gyro_bias_instability,
            p.gyro_bias_random_walk,
            p.bias_random_walk_step_s,
        )
    mag = motion.magnetic_field + st.rng(opts, st.MAG_NOISE).standard_normal((n, 3)) * p.mag_noise
    drawn = {
        "turn_on_bias": accel_turn_on.tolist(),
        "accel_noise_std_per_sample": p.noise_density * float(np.sqrt(rate)),
        "gyro_bias_total": gyro_bias.tolist(),
        "gyro_turn_on_bias": gyro_turn_on.tolist(),
    }
    return accel, gyro, mag, bias, drawn


def _truth_table(
    stamp_ns: np.ndarray,
    motion: _Motion,
    bias: np.ndarray,
    meta: dict,
    segment: np.ndarray | None = None,
) -> pa.Table:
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
    data = dict(zip(TRUTH_COLUMNS, columns, strict=True))
    if motion.road is not None and segment is not None:
        data.update({k: motion.road[k] for k in ROAD_TRUTH_COLUMNS[:-1]})
        data["segment"] = segment.astype(np.int32)
    table = pa.table(data)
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
    extra_meta: Callable[[np.ndarray], dict] | None = None,
    segment: np.ndarray | None = None,
) -> SimulatedSession:
    """Build the Session and truth table from the true motion (I/O free). ``extra_meta(stamp_ns)``
    adds keys to the truth metadata; ``segment`` is the truth's per-sample segment column."""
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
        **(extra_meta(stamp_ns) if extra_meta is not None else {}),
    }
    return SimulatedSession(name, session, _truth_table(stamp_ns, motion, bias, meta, segment))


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
    sequence = [(rep, pos) for rep in range(1, opts.repetitions + 1) for pos in POSITIONS]
    n = len(sequence) * n_hold + (len(sequence) - 1) * (n_turn - 1)
    stamp_ns, _ = tr.sample_times(n, rate, _start_ns(opts.started_at))
    orientations, rates, events, moving = [], [], [], []
    index = 0
    for k, (rep, pos) in enumerate(sequence):
        here = tr.POSITIONS[pos]
        orientations.append(np.broadcast_to(here, (n_hold, 3, 3)))
        rates.append(np.zeros((n_hold, 3)))
        moving.append(np.zeros(n_hold, dtype=bool))
        end_ns = int(stamp_ns[index + n_hold - 1])
        events.append((index, POSITION_KIND, pos, hold_text(rep, end_ns=end_ns)))
        index += n_hold
        if k + 1 < len(sequence):
            t_turn = np.arange(1, n_turn) / rate
            orient, omega = tr.rotation_between(
                here, tr.POSITIONS[sequence[k + 1][1]], t_turn, opts.rotation_s
            )
            orientations.append(orient)
            rates.append(omega)
            moving.append(np.ones(n_turn - 1, dtype=bool))
            events.append((index, POSITION_KIND, MOVING, ""))
            index += n_turn - 1
    sensor_to_level = np.concatenate(orientations)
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
    scenario = {"name": "calibration", **_options_json(opts)}
    notes = (
        f"simulated six-position calibration: {opts.repetitions} x {opts.hold_s:g} s per position, "
        f"seed {opts.seed}"
    )
    return _assemble(name, "calibration", opts, motion, events, {}, {}, scenario, notes)


def _options_json(opts: Common) -> dict[str, object]:
    """The options as JSON; the road options only where they are not at their defaults (so a
    session made before they existed keeps its metadata byte for byte)."""
    out = {}
    for f in dataclasses.fields(opts):
        if f.name in ("sensor", "references"):
            continue
        value = getattr(opts, f.name)
        if f.name in st.ROAD_FIELDS and value == f.default:
            continue
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


# --- drive ---------------------------------------------------------------------------------------


def is_plain(opts: DriveOptions) -> bool:
    """The straight drive of the paper: no road feature, no mounting turn, no extra stop, grade
    constant 0 (then it is made exactly as before the road features existed)."""
    road = any(
        getattr(opts, name) != _field_default(name)
        for name in st.ROAD_FIELDS
        if name != "road_truth"
    )
    turned = any(
        (opts.grade_deg, opts.grade_change_deg, opts.tilt_deg, opts.roll_deg, opts.yaw_deg)
    )
    return not (road or turned or opts.stops)


def _field_default(name: str) -> object:
    return DriveOptions.__dataclass_fields__[name].default


def _wants_road_truth(opts: DriveOptions) -> bool:
    return opts.road_truth if opts.road_truth is not None else not is_plain(opts)


def _is_3d(opts: DriveOptions) -> bool:
    """Whether the drive needs the 3-D kinematics (turns, hills, bank, body motion)."""
    return any(getattr(opts, name) != _field_default(name) for name in st.KINEMATIC_FIELDS)


def _road(opts: DriveOptions, segments: list[tr.Segment], distance: np.ndarray) -> rd.Road:
    """The road of the drive: its features drawn from the ``ROAD`` stream (turns and hills from
    sub-streams of their own), the grade step in the middle of the longest cruise."""
    total = float(distance[-1])
    v = opts.speed_kmh * MPS_PER_KMH
    base = [opts.seed, opts.session, st.ROAD]
    turns = rd.turn_set(
        np.random.default_rng([*base, 0]),
        total,
        opts.turns,
        np.radians(opts.turn_deg),
        v,
        opts.turn_lateral_accel,
    )
    hills = rd.hill_chain(
        np.random.default_rng([*base, 1]), total, np.radians(opts.hills_deg), opts.hill_length_m
    )
    step = rd.Features()
    cruises = phase_runs(segments, CRUISE_PHASE)
    if opts.grade_step_deg and cruises:
        first, last = max(cruises, key=lambda run: distance[run[1]] - distance[run[0]])
        span = (float(distance[first]), float(distance[last]))
        step = rd.grade_step_in(span, np.radians(opts.grade_step_deg), opts.grade_step_m)
    return rd.Road(
        total_m=opts.distance_m,
        grade=float(np.radians(opts.grade_deg)),
        grade_change=float(np.radians(opts.grade_change_deg)),
        hills=hills,
        grade_steps=step,
        turns=turns,
        bank=float(np.radians(opts.bank_deg)),
        crossfall=float(np.radians(opts.crossfall_deg)),
    )


def _straight_kinematics(
    opts: DriveOptions,
    acceleration: np.ndarray,
    velocity: np.ndarray,
    distance: np.ndarray,
    g: float,
) -> dict[str, np.ndarray]:
    """The straight drive with a pitch profile only (the model before the road features; kept
    so that those drives stay bit-identical): vehicle frame quantities and attitude."""
    theta, theta_rate = tr.road_pitch(
        distance,
        velocity,
        opts.distance_m,
        np.radians(opts.grade_deg),
        np.radians(opts.grade_change_deg),
    )
    zeros = np.zeros_like(theta)
    return {
        "specific_force": tr.vehicle_specific_force(acceleration, velocity, theta, theta_rate, g),
        "angular_rate": tr.vehicle_angular_rate(theta_rate),
        "vehicle_to_level": tr.pitch_matrices(theta),
        "road_pitch": theta,
        "road_roll": zeros,
        "vehicle_pitch": theta,
        "vehicle_roll": zeros,
        "yaw": zeros,
        "yaw_rate": zeros,
        "lateral_acceleration": zeros,
        "vehicle_velocity": np.stack([velocity, zeros, zeros], axis=-1),
    }


def _road_kinematics(
    opts: DriveOptions,
    road: rd.Road,
    jerk: np.ndarray,
    acceleration: np.ndarray,
    velocity: np.ndarray,
    distance: np.ndarray,
    g: float,
) -> dict[str, np.ndarray]:
    """The 3-D drive (:mod:`~imulog.recorder.simulation.kinematics`): the road's grade, roll and
    heading at each sample's distance, body pitch ``k_p a`` and body roll ``k_r v^2 kappa`` on
    top, their exact time derivatives (``ds/dt = v``), attitude, specific force and angular rate
    in the vehicle frame."""
    v, a = velocity, acceleration
    grade, grade_ds = road.grade_at(distance)
    yaw, curvature, curvature_ds = road.heading_at(distance)
    road_roll, road_roll_ds = road.roll_at(distance)
    k_pitch, k_roll = (
        np.radians(opts.body_pitch_deg_per_mps2),
        np.radians(opts.body_roll_deg_per_mps2),
    )
    body_pitch, body_pitch_rate = k_pitch * a, k_pitch * jerk
    body_roll = k_roll * v**2 * curvature
    body_roll_rate = k_roll * (2 * v * a * curvature + v**3 * curvature_ds)
    yaw_rate, grade_rate = curvature * v, grade_ds * v
    pitch, pitch_rate = grade + body_pitch, grade_rate + body_pitch_rate
    roll, roll_rate = road_roll + body_roll, road_roll_ds * v + body_roll_rate
    body_to_nav = kin.attitude_matrices(yaw, pitch, roll)
    acc_n = kin.nav_acceleration(a, v, yaw, yaw_rate, grade, grade_rate)
    return {
        "specific_force": kin.specific_force(body_to_nav, acc_n, g),
        "angular_rate": kin.body_rate(pitch, roll, yaw_rate, pitch_rate, roll_rate),
        "vehicle_to_level": body_to_nav,
        "road_pitch": grade,
        "road_roll": road_roll,
        "vehicle_pitch": pitch,
        "vehicle_roll": roll,
        "yaw": yaw,
        "yaw_rate": yaw_rate,
        "lateral_acceleration": v * yaw_rate * np.cos(grade),
        "vehicle_velocity": kin.to_body(body_to_nav, v[:, None] * kin.track_direction(yaw, grade)),
    }


def _drive_motion(opts: DriveOptions) -> tuple[_Motion, list[tuple[int, str, str, str]], dict]:
    rate, g = opts.rate_hz, float(gravity(opts.latitude_deg, opts.height_m))
    segments, scale = drive_profile(opts)
    _, t_s = tr.sample_times(tr.segments_length(segments), rate, 0)
    acceleration = tr.acceleration_profile(segments, t_s) * scale
    velocity, distance = tr.integrate(acceleration, t_s)
    road = _road(opts, segments, distance)
    if _is_3d(opts):
        jerk = tr.jerk_profile(segments, t_s, rate) * scale
        k = _road_kinematics(opts, road, jerk, acceleration, velocity, distance, g)
    else:
        k = _straight_kinematics(opts, acceleration, velocity, distance, g)
    mount = tr.mounting_rotation(opts.roll_deg, opts.tilt_deg, opts.yaw_deg)
    sensor_to_level = k["vehicle_to_level"] @ mount
    b_level = sm.earth_magnetic_field(opts.latitude_deg, opts.heading_deg)
    velocity_b = k.pop("vehicle_velocity")
    for axis, name in enumerate("xyz"):
        k[f"vehicle_velocity_{name}"] = velocity_b[:, axis]
    motion = _Motion(
        specific_force=k.pop("specific_force") @ mount,
        angular_rate=k.pop("angular_rate") @ mount,
        magnetic_field=np.einsum("nji,j->ni", sensor_to_level, b_level),
        acceleration=acceleration,
        velocity=velocity,
        distance=distance,
        pitch=tr.x_axis_pitch(sensor_to_level),
        moving=velocity > 1e-9,
        vibration_speed=np.abs(velocity),
        engine_on=True,
        vehicle_to_sensor=mount.T,
        road={name: k[name] for name in ROAD_TRUTH_COLUMNS[:-1]}
        if _wants_road_truth(opts)
        else None,
    )
    events = [(i, PHASE_KIND, phase, "") for i, phase in tr.phase_starts(segments)]
    moving_t = t_s[motion.moving]
    window = (float(moving_t[0]), float(moving_t[-1]))
    extra = {
        "t_s": t_s,
        "window": window,
        "scale": scale,
        "legs": legs(segments),
        "road": road,
        "cos_grade": np.cos(k["road_pitch"]),
    }
    return motion, events, extra


def segment_column(n: int, legs: list[tuple[int, int]]) -> np.ndarray:
    """(n,) int32: ``k`` for the samples strictly inside drive ``k`` (between its rest's last
    sample and the first sample at rest again), -1 at rest."""
    out = np.full(n, -1, dtype=np.int32)
    for k, (start, end) in enumerate(legs):
        out[start + 1 : end] = k
    return out


def segments_json(
    stamp_ns: np.ndarray, distance: np.ndarray, legs: list[tuple[int, int]]
) -> dict[str, list[dict[str, object]]]:
    """The truth metadata's ``segments`` (one per drive between two rests: ``index``,
    ``start_ns``, ``end_ns`` (int, ns), ``duration_s`` (s), ``distance_m`` (m, the true
    along-track distance from start to end)) and ``rests`` (``start_ns``, ``end_ns``,
    ``duration_s`` of each rest: the first, every stop, the last)."""
    segments = [
        {
            "index": k,
            "start_ns": int(stamp_ns[a]),
            "end_ns": int(stamp_ns[b]),
            "duration_s": float(stamp_ns[b] - stamp_ns[a]) * 1e-9,
            "distance_m": float(distance[b] - distance[a]),
        }
        for k, (a, b) in enumerate(legs)
    ]
    bounds = [0, *[i for leg in legs for i in leg], len(stamp_ns) - 1]
    rests = [
        {
            "start_ns": int(stamp_ns[a]),
            "end_ns": int(stamp_ns[b]),
            "duration_s": float(stamp_ns[b] - stamp_ns[a]) * 1e-9,
        }
        for a, b in zip(bounds[0::2], bounds[1::2], strict=True)
    ]
    return {"segments": segments, "rests": rests}


def simulate_drive(opts: DriveOptions | None = None, name: str = "drive") -> SimulatedSession:
    """A drive: static ``static_s``, accelerate (gear-shift dips) to ``speed_kmh``, cruise
    with small speed changes, brake to a stop (``stops`` more times: pause ``stop_s``, accelerate,
    cruise, brake), static ``end_static_s``. The true distance is ``distance_m`` (or the distance
    that makes the session ``duration_s`` long). The road has the turns, hills, bank and grade
    steps of ``opts``, the body pitches and rolls as asked (:class:`DriveOptions`). Events: kind
    ``phase``, label ``static``/``accelerate``/``cruise``/``brake``, at each phase's first sample.
    References: speedometer (every 5-10 s while moving) and odometer (first and last sample, and
    at every stop with ``odometer_at_stops``); OBD and GPS speed with ``obd_rate_hz`` /
    ``gps_rate_hz``. With ``road_truth`` the truth table has :data:`ROAD_TRUTH_COLUMNS` too and
    its metadata ``segments``, ``rests`` and ``road``."""
    opts = opts or DriveOptions()
    _check_common(opts)
    _check_road(opts)
    opts = with_duration(opts)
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
        out = {topics.SPEEDOMETER: readings}
        if opts.obd_rate_hz > 0:
            out[topics.OBD_SPEED] = refs.obd_speed(
                st.rng(opts, st.OBD_SPEED), stamp_ns, t_s, motion.velocity, opts.obd_rate_hz
            )
        if opts.gps_rate_hz > 0:
            horizontal = motion.velocity * extra["cos_grade"]
            out[topics.GPS_SPEED] = refs.gps_speed(
                st.rng(opts, st.GPS_SPEED), stamp_ns, t_s, horizontal, opts.gps_rate_hz
            )
        return out

    def distance(stamp_ns: np.ndarray) -> dict:
        rng = st.rng(opts, st.ODOMETER + 100)
        if opts.odometer_at_stops:
            at = [0, *[leg[1] for leg in extra["legs"][:-1]], len(stamp_ns) - 1]
            readings = refs.odometer_at(
                rng, stamp_ns, motion.distance, start_count, opts.references, np.array(at)
            )
        else:
            readings = refs.odometer(rng, stamp_ns, motion.distance, start_count, opts.references)
        return {topics.ODOMETER: readings}

    road_truth = motion.road is not None

    def extra_meta(stamp_ns: np.ndarray) -> dict:
        if not road_truth:
            return {}
        return {
            **segments_json(stamp_ns, motion.distance, extra["legs"]),
            "road": extra["road"].to_json(),
        }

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
    ) + _road_notes(opts)
    segment = segment_column(len(motion.velocity), extra["legs"]) if road_truth else None
    return _assemble(
        name, "drive", opts, motion, events, speed, distance, scenario, notes, extra_meta, segment
    )


def _road_notes(opts: DriveOptions) -> str:
    """The road features of a drive for its notes ('' for the plain drive)."""
    parts = []
    if opts.turns:
        parts.append(f"{opts.turns} turn(s) up to {opts.turn_deg:g} deg")
    if opts.hills_deg:
        parts.append(f"hills +-{opts.hills_deg:g} deg")
    if opts.grade_step_deg:
        parts.append(f"grade step {opts.grade_step_deg:g} deg over {opts.grade_step_m:g} m")
    if opts.bank_deg or opts.crossfall_deg:
        parts.append(f"bank {opts.bank_deg:g} deg, crossfall {opts.crossfall_deg:g} deg")
    if opts.body_pitch_deg_per_mps2 or opts.body_roll_deg_per_mps2:
        parts.append(
            f"body pitch {opts.body_pitch_deg_per_mps2:g}, roll {opts.body_roll_deg_per_mps2:g} "
            "deg per m/s^2"
        )
    if opts.yaw_deg or opts.roll_deg:
        parts.append(f"mount roll {opts.roll_deg:g}, yaw {opts.yaw_deg:g} deg")
    return "; " + ", ".join(parts) if parts else ""


def _check_road(opts: DriveOptions) -> None:
    """Reject road options no road has.

    Raises:
        InputError: naming the option.
    """
    checks = [
        (opts.turns >= 0, "turns", "must be >= 0"),
        (opts.turn_lateral_accel > 0, "turn_lateral_accel", "must be positive (m/s^2)"),
        (abs(opts.turn_deg) <= 360, "turn_deg", "must be within +-360 deg"),
        (abs(opts.hills_deg) < 30, "hills_deg", "must be below 30 deg"),
        (0 < opts.hill_length_m[0] <= opts.hill_length_m[1], "hill_length_m", "needs 0 < lo <= hi"),
        (abs(opts.grade_step_deg) < 30, "grade_step_deg", "must be below 30 deg"),
        (opts.grade_step_m > 0, "grade_step_m", "must be positive (m)"),
        (abs(opts.bank_deg) < 30 and abs(opts.crossfall_deg) < 30, "bank", "must be below 30 deg"),
        (abs(opts.body_pitch_deg_per_mps2) <= 5, "body_pitch", "must be within +-5 deg per m/s^2"),
        (abs(opts.body_roll_deg_per_mps2) <= 5, "body_roll", "must be within +-5 deg per m/s^2"),
        (opts.duration_s is None or opts.duration_s > 0, "duration", "must be positive (s)"),
        (opts.obd_rate_hz >= 0 and opts.gps_rate_hz >= 0, "reference rate", "must be >= 0 Hz"),
    ]
    for ok, name, what in checks:
        if not ok:
            raise InputError(name, what)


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
SCENARIOS = ("calibration", "drive", "paper", "static")


#: Options of :func:`simulate` that change the sensor (``SensorParameters`` fields), not the
#: scenario: the gyro scale factor (one value for every axis or three) and the gyro axes'
#: non-orthogonality (deg, :func:`~imulog.recorder.simulation.sensor_model.misalignment_matrix`).
SENSOR_OPTIONS = ("gyro_scale_factor", "gyro_misalignment_deg")


def _sensor_changes(given: dict[str, object]) -> dict[str, object]:
    """Pop :data:`SENSOR_OPTIONS` from ``given`` as ``SensorParameters`` field values."""
    out: dict[str, object] = {}
    if "gyro_scale_factor" in given:
        value = given.pop("gyro_scale_factor")
        values = tuple(float(v) for v in np.atleast_1d(np.asarray(value, dtype=float)))
        if len(values) not in (1, 3):
            raise InputError("gyro_scale_factor", f"needs 1 or 3 values, got {len(values)}")
        out["gyro_scale_factor"] = values * 3 if len(values) == 1 else values
    if "gyro_misalignment_deg" in given:
        angle = np.radians(float(given.pop("gyro_misalignment_deg")))  # type: ignore[arg-type]
        out["gyro_misalignment"] = sm.misalignment_matrix(float(angle)).tolist()
    return out


def simulate(scenario: str, **options: object) -> list[SimulatedSession]:
    """The sessions of ``scenario`` (``calibration``, ``drive`` or ``paper``) for ``options``:
    field names of :class:`CalibrationOptions` / :class:`DriveOptions`, and
    :data:`SENSOR_OPTIONS` (calibration and drive); for ``drive`` also ``case``, a name of
    :data:`~imulog.recorder.simulation.cases.ROAD_CASES` the other options change; for
    ``paper``: ``seed``, ``rate_hz``, ``static_s``, ``started_at`` and the calibration's
    ``repetitions``, ``hold_s``, ``rotation_s``. ``None`` values mean the default.

    Raises:
        InputError: an unknown scenario, case or an option the scenario does not take.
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
    if scenario == "static":  # a long rest for `imulog noise`; its module builds on this one
        from imulog.recorder.simulation.static_session import StaticOptions, simulate_static

        kinds["static"] = (StaticOptions, simulate_static)  # type: ignore[assignment]
    if scenario not in kinds:
        raise InputError("scenario", f"unknown {scenario!r}; choose one of {', '.join(SCENARIOS)}")
    cls, run = kinds[scenario]
    sensor = _sensor_changes(given)
    case = given.pop("case", None) if scenario == "drive" else None
    _reject(scenario, set(given) - {f.name for f in dataclasses.fields(cls)})
    if case is not None:
        if case not in ROAD_CASES:
            raise InputError("case", f"unknown {case!r}; choose one of {', '.join(ROAD_CASES)}")
        opts = dataclasses.replace(ROAD_CASES[str(case)], **given)  # type: ignore[arg-type]
    else:
        opts = cls(**given)  # type: ignore[arg-type]
    if sensor:
        opts = dataclasses.replace(opts, sensor=dataclasses.replace(opts.sensor, **sensor))
    return [run(opts)]  # type: ignore[arg-type]


def _reject(scenario: str, unknown: set[str]) -> None:
    if unknown:
        raise InputError(scenario, f"does not take option(s) {', '.join(sorted(unknown))}")
