"""The simulator on real roads (issue 12): turns, hills, grade steps, bank, body pitch and roll,
any mounting, gyro scale factor and misalignment, long drives with few stops.

The proof of physical consistency is a strapdown integration of the noise-free IMU (the truth
table's specific force and angular rate) that must give back the true attitude, velocity and
distance; its error must fall as the integrator's order says when the rate doubles (a model
whose rates were not the derivatives of its attitude would leave an error that does not fall).
Other tests hold single quantities against physics computed here independently (finite
differences, hand-derived rotations), never against the simulator's own formulas.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from imulog.cli.main import cli
from imulog.recorder.simulation import (
    ROAD_CASES,
    ROAD_TRUTH_COLUMNS,
    TRUTH_COLUMNS,
    TRUTH_METADATA_KEY,
    DriveOptions,
    SensorParameters,
    read_truth,
    road_case,
    simulate_drive,
)
from imulog.recorder.simulation import kinematics as kin
from imulog.recorder.simulation import trajectory as tr
from imulog.recorder.simulation.sensor_model import misalignment_matrix
from imulog.schemas import topics
from imulog.schemas.earth import gravity

KMH = 1 / 3.6


def _truth(sim):
    return {name: sim.truth.column(name).to_numpy() for name in sim.truth.column_names}


def _meta(sim):
    return json.loads(sim.truth.schema.metadata[TRUTH_METADATA_KEY])


def _xyz(t, prefix):
    return np.stack([t[f"{prefix}_{a}"] for a in "xyz"], axis=-1)


def _seconds(stamp_ns):
    return (stamp_ns - stamp_ns[0]) * 1e-9


def _sensor_to_nav(t, meta):
    """True sensor-to-navigation attitude from the truth's Euler angles and the mounting."""
    euler = np.stack([t["yaw"], -t["vehicle_pitch"], t["vehicle_roll"]], axis=-1)
    body_to_nav = Rotation.from_euler("ZYX", euler).as_matrix()  # scipy, not the simulator's
    return body_to_nav @ np.array(meta["scenario"]["mounting_rotation"])


def _strapdown(t_s, f, w, c0, g):
    """Noise-free strapdown in a local-level frame (z up): attitude by the second-order update
    ``C <- C Exp((w_k + w_k+1) dt / 2 + w_k x w_k+1 dt^2 / 12)`` (trapezoid plus the coning
    term), velocity by the trapezoid of ``C f + g_n``, distance by the trapezoid of ``|v|``.
    The product of rotations is a parallel prefix (log2 n vectorised compositions)."""
    dt = np.diff(t_s)
    dtheta = 0.5 * (w[:-1] + w[1:]) * dt[:, None] + np.cross(w[:-1], w[1:]) * (dt**2 / 12)[:, None]
    rots = Rotation.concatenate([Rotation.from_matrix(c0), Rotation.from_rotvec(dtheta)])
    offset = 1
    while offset < len(rots):
        rots = Rotation.concatenate([rots[:offset], rots[:-offset] * rots[offset:]])
        offset *= 2
    attitude = rots.as_matrix()
    acc = np.einsum("nij,nj->ni", attitude, f) - np.array([0.0, 0.0, g])
    velocity = np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * (acc[:-1] + acc[1:]) * dt[:, None], 0)]
    )
    speed = np.linalg.norm(velocity, axis=1)
    distance = np.concatenate([[0.0], np.cumsum(0.5 * (speed[:-1] + speed[1:]) * dt)])
    return attitude, velocity, distance


#: Ten minutes with everything at once: hills, turns with bank, a grade step, body pitch and
#: roll, a stop, a sensor mounted like a phone (tilt, roll and yaw).
EVERYTHING = DriveOptions(
    seed=1,
    speed_kmh=60,
    duration_s=600,
    stops=1,
    turns=6,
    hills_deg=3,
    bank_deg=3,
    grade_step_deg=2,
    body_pitch_deg_per_mps2=0.5,
    body_roll_deg_per_mps2=0.5,
    tilt_deg=45,
    yaw_deg=90,
    roll_deg=5,
    crossfall_deg=1,
)


def _strapdown_errors(opts):
    sim = simulate_drive(opts)
    t, meta = _truth(sim), _meta(sim)
    t_s = _seconds(t["stamp_ns"])
    truth_attitude = _sensor_to_nav(t, meta)
    f, w = _xyz(t, "specific_force"), _xyz(t, "angular_rate")
    attitude, velocity, distance = _strapdown(t_s, f, w, truth_attitude[0], meta["gravity"])
    # attitude error as a small rotation in the navigation frame: x, y tilt, z heading
    error = Rotation.from_matrix(attitude @ np.transpose(truth_attitude, (0, 2, 1))).as_rotvec()
    return {
        "tilt": float(np.abs(error[:, :2]).max()),
        "heading": float(np.abs(error[:, 2]).max()),
        "speed": float(np.abs(np.linalg.norm(velocity, axis=1) - t["velocity"]).max()),
        "distance": float(abs(distance[-1] - t["distance"][-1])),
        "total": float(t["distance"][-1]),
        "duration": float(t_s[-1]),
        "max_force": float(np.linalg.norm(f, axis=1).max()),
        "g": meta["gravity"],
    }


@pytest.fixture(scope="module")
def strapdown_60():
    return _strapdown_errors(EVERYTHING)


def test_strapdown_of_the_noise_free_imu_gives_the_truth_back(strapdown_60):
    e = strapdown_60
    assert e["duration"] == pytest.approx(600.0, abs=0.1) and e["total"] > 7000
    # 0.05 % of the distance over 10 minutes (issue 12): the simulated IMU is the derivative of
    # the simulated trajectory to that accuracy with a second-order integrator at 60 Hz.
    assert e["distance"] < 5e-4 * e["total"]
    # An attitude error d gives at most |f| d of acceleration error: the velocity error cannot
    # exceed max|f| max(d) T, nor the distance error half that times T. The measured errors must
    # be within what the measured attitude error allows (else the velocity model is wrong).
    assert e["speed"] <= e["max_force"] * max(e["tilt"], e["heading"]) * e["duration"]
    assert e["distance"] <= 0.5 * e["max_force"] * e["tilt"] * e["duration"] ** 2
    # a second-order update at 60 Hz on rates of at most ~0.3 rad/s: 1e-4 rad is 0.006 deg
    assert e["tilt"] < 1e-4 and e["heading"] < 1e-4


def test_strapdown_error_falls_with_the_square_of_the_step(strapdown_60):
    """Halving the step divides a second-order integrator's error by 4; an inconsistency of the
    model (a rate that is not the attitude's derivative) would not fall. 3 leaves room for the
    higher-order terms."""
    e120 = _strapdown_errors(dataclasses.replace(EVERYTHING, rate_hz=120.0))
    assert strapdown_60["tilt"] / e120["tilt"] > 3.0
    assert strapdown_60["heading"] / e120["heading"] > 3.0
    assert e120["distance"] < strapdown_60["distance"] / 2


def test_attitude_matrices_and_body_rate_against_scipy_and_finite_differences():
    rng = np.random.default_rng(0)
    yaw, pitch, roll = rng.uniform(-1.2, 1.2, (3, 40))
    expected = Rotation.from_euler("ZYX", np.stack([yaw, -pitch, roll], -1)).as_matrix()
    np.testing.assert_allclose(kin.attitude_matrices(yaw, pitch, roll), expected, atol=1e-15)
    # rates: Euler angles along a smooth path, body rate = log(C(t)^T C(t + h)) / h (central)
    t = np.linspace(0.0, 2.0, 9)
    h = 1e-5
    angles = lambda s: (0.7 * np.sin(s), 0.3 * np.cos(1.3 * s), 0.2 * np.sin(2.1 * s))  # noqa: E731
    rates = (0.7 * np.cos(t), -0.39 * np.sin(1.3 * t), 0.42 * np.cos(2.1 * t))
    before, after = (kin.attitude_matrices(*angles(t + d)) for d in (-h, h))
    numeric = Rotation.from_matrix(np.transpose(before, (0, 2, 1)) @ after).as_rotvec() / (2 * h)
    yaw_t, pitch_t, roll_t = angles(t)
    analytic = kin.body_rate(pitch_t, roll_t, rates[0], rates[1], rates[2])
    # central difference error ~ h^2 |w''| ~ 1e-10; rounding ~ 1e-16 / h ~ 1e-11
    np.testing.assert_allclose(analytic, numeric, atol=1e-8)
    assert np.abs(analytic).max() > 0.3


def test_3d_kinematics_reduce_to_the_straight_drive_model():
    """On a straight road with a pitch profile the 3-D formulas are the old ones."""
    n = 200
    rng = np.random.default_rng(2)
    theta, theta_rate = rng.uniform(-0.1, 0.1, n), rng.uniform(-0.02, 0.02, n)
    a, v, g, zeros = rng.uniform(-2, 2, n), rng.uniform(0, 30, n), 9.81, np.zeros(n)
    c = kin.attitude_matrices(zeros, theta, zeros)
    np.testing.assert_allclose(c, tr.pitch_matrices(theta), atol=1e-15)
    f = kin.specific_force(c, kin.nav_acceleration(a, v, zeros, zeros, theta, theta_rate), g)
    np.testing.assert_allclose(f, tr.vehicle_specific_force(a, v, theta, theta_rate, g), atol=1e-12)
    w = kin.body_rate(theta, zeros, zeros, theta_rate, zeros)
    np.testing.assert_allclose(w, tr.vehicle_angular_rate(theta_rate), atol=1e-15)


# --- truth columns ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def flat_turns():
    """Flat road, turns only, no body motion: the textbook turn."""
    opts = DriveOptions(seed=4, speed_kmh=50, distance_m=4000, turns=4, turn_deg=120)
    return simulate_drive(opts)


def test_flat_turn_lateral_acceleration_is_speed_times_yaw_rate(flat_turns):
    t, meta = _truth(flat_turns), _meta(flat_turns)
    t_s = _seconds(t["stamp_ns"])
    dt = np.diff(t_s).mean()
    # yaw rate from the yaw column by central differences; its error is dt^2/6 |yaw'''|, with
    # yaw(t) = A S(v t / L) on a turn: |yaw'''| <= 4 pi^2 |A| (v / L)^3 (S''' = 4 pi^2 cos).
    yaw_rate = np.gradient(t["yaw"], t_s)
    turns = meta["road"]["turns"]
    v_max = t["velocity"].max()
    jerk = max(4 * np.pi**2 * abs(x["size_rad"]) * (v_max / x["length_m"]) ** 3 for x in turns)
    inner = slice(1, -1)
    np.testing.assert_allclose(t["yaw_rate"][inner], yaw_rate[inner], atol=dt**2 / 6 * jerk + 1e-12)
    # specific force, vehicle = sensor frame here: y = v * yaw rate (centripetal), z = g
    f = _xyz(t, "specific_force")
    centripetal = t["velocity"] * yaw_rate
    np.testing.assert_allclose(
        f[inner, 1], centripetal[inner], atol=v_max * dt**2 / 6 * jerk + 1e-9
    )
    np.testing.assert_allclose(t["lateral_acceleration"], t["velocity"] * t["yaw_rate"], atol=1e-12)
    np.testing.assert_allclose(f[:, 2], meta["gravity"], atol=1e-12)
    # a real turn: peak lateral acceleration about the asked 2 m/s^2 (speed varies a little)
    assert 1.5 < np.abs(f[:, 1]).max() < 2.6
    # the heading turns by the sum of the turn angles; the yaw rate integrates to it
    total = sum(x["size_rad"] for x in turns)
    assert t["yaw"][-1] == pytest.approx(total, abs=1e-12)
    integral = np.sum(0.5 * (t["yaw_rate"][1:] + t["yaw_rate"][:-1]) * np.diff(t_s))
    assert integral == pytest.approx(total, abs=1e-5)


def test_rests_are_at_zero_speed_and_segments_add_up():
    sim = simulate_drive(road_case("twenty_minutes", seed=5))
    t, meta = _truth(sim), _meta(sim)
    stamp = t["stamp_ns"]
    assert (stamp[-1] - stamp[0]) * 1e-9 == pytest.approx(1200.0, abs=2 / 60)
    segments, rests = meta["segments"], meta["rests"]
    assert len(segments) == 3 and len(rests) == 4
    assert [r["duration_s"] for r in rests[1:-1]] == pytest.approx([30.0, 30.0], abs=1 / 60)
    for rest in rests:
        inside = (stamp >= rest["start_ns"]) & (stamp <= rest["end_ns"])
        assert np.abs(t["velocity"][inside]).max() < 1e-9
        assert np.abs(_xyz(t, "angular_rate")[inside]).max() < 1e-9
        assert not t["moving"][inside].any() and (t["segment"][inside] == -1).all()
        f = _xyz(t, "specific_force")[inside]
        np.testing.assert_allclose(np.linalg.norm(f, axis=1), meta["gravity"], atol=1e-9)
    for k, seg in enumerate(segments):
        a, b = np.searchsorted(stamp, [seg["start_ns"], seg["end_ns"]])
        assert stamp[a] == seg["start_ns"] and stamp[b] == seg["end_ns"]
        assert seg["distance_m"] == pytest.approx(t["distance"][b] - t["distance"][a], abs=1e-9)
        assert (t["segment"][a + 1 : b] == k).all() and t["moving"][a + 1 : b].all()
        assert seg["distance_m"] > 3000
    assert sum(s["distance_m"] for s in segments) == pytest.approx(t["distance"][-1], abs=1e-6)
    # odometer at every stop (the case asks for it): first, two stops, last
    assert len(sim.session.distance[topics.ODOMETER]) == 4


def test_body_pitch_is_nose_up_when_accelerating_and_down_when_braking():
    k = 0.5  # deg per m/s^2
    sim = simulate_drive(
        DriveOptions(seed=2, speed_kmh=60, distance_m=1500, body_pitch_deg_per_mps2=k)
    )
    t = _truth(sim)
    body = t["vehicle_pitch"] - t["road_pitch"]
    a = t["acceleration"]
    np.testing.assert_allclose(body, np.radians(k) * a, atol=1e-15)
    accelerating, braking = a > 0.5, a < -0.5
    assert accelerating.any() and braking.any()
    assert (body[accelerating] > 0).all() and (body[braking] < 0).all()
    # the accelerometer sees it: x reads a cos(q) + g sin(q), more than a when nose up
    f = _xyz(t, "specific_force")
    assert (f[accelerating, 0] > a[accelerating]).all()
    assert (f[braking, 0] < a[braking]).all()
    # nose up is a negative rotation about y (left); the pitch rate is its derivative
    t_s = _seconds(t["stamp_ns"])
    rate = np.gradient(t["vehicle_pitch"], t_s)
    dt = np.diff(t_s).mean()
    # central-difference error: dt^2/6 |q'''|; q = k a with a a sin^2 bump of >= 0.5 s and
    # at most 3 m/s^2: |a'''| <= 3 (2 pi / 0.5)^3 / 2
    bound = dt**2 / 6 * np.radians(k) * 3 * (2 * np.pi / 0.5) ** 3 / 2
    np.testing.assert_allclose(t["angular_rate_y"][1:-1], -rate[1:-1], atol=bound)
    # the velocity in the vehicle frame leaves x: -v sin(q) upward (the constraint's violation)
    v_body = _xyz(t, "vehicle_velocity")
    np.testing.assert_allclose(v_body[:, 2], -t["velocity"] * np.sin(body), atol=1e-12)
    assert (v_body[accelerating, 2] < 0).all()
    np.testing.assert_allclose(np.linalg.norm(v_body, axis=1), t["velocity"], atol=1e-12)


def test_bank_leans_into_the_turn_and_the_body_rolls_out():
    opts = DriveOptions(
        seed=6, speed_kmh=50, distance_m=3000, turns=3, bank_deg=4, body_roll_deg_per_mps2=0.6
    )
    t = _truth(simulate_drive(opts))
    turning = np.abs(t["yaw_rate"]) > 0.02
    assert turning.any()
    # left turn (yaw rate > 0): the road's left (inner) side is lower -> roll < 0
    assert (np.sign(t["road_roll"][turning]) == -np.sign(t["yaw_rate"][turning])).all()
    assert np.degrees(np.abs(t["road_roll"]).max()) == pytest.approx(4.0, abs=0.01)
    body = t["vehicle_roll"] - t["road_roll"]
    assert (np.sign(body[turning]) == np.sign(t["yaw_rate"][turning])).all()
    np.testing.assert_allclose(
        body, np.radians(0.6) * t["velocity"] * t["yaw_rate"], atol=1e-12
    )  # on a level road the lateral acceleration is v yaw_rate


def test_hills_start_and_end_level_and_stay_within_the_peak():
    t = _truth(simulate_drive(road_case("hills", seed=7)))
    grade = np.degrees(t["road_pitch"])
    assert np.abs(grade).max() <= 3.0 + 1e-9 and np.abs(grade).max() > 2.0
    assert grade[0] == 0.0 and abs(grade[-1]) < 1e-9
    assert (grade > 1).any() and (grade < -1).any()
    # identity mount: the sensor's x elevation is the vehicle's pitch
    np.testing.assert_allclose(t["pitch"], t["vehicle_pitch"], atol=1e-12)


def test_grade_step_inside_one_cruise():
    sim = simulate_drive(road_case("grade_step_3", seed=8, body_pitch_deg_per_mps2=0.0))
    t, meta = _truth(sim), _meta(sim)
    (step,) = meta["road"]["grade_steps"]
    assert np.degrees(step["size_rad"]) == pytest.approx(3.0) and step["length_m"] == 30.0
    s0, s1 = step["start_m"], step["start_m"] + step["length_m"]
    grade = np.degrees(t["road_pitch"])
    assert np.abs(grade[t["distance"] < s0]).max() == 0.0
    np.testing.assert_allclose(grade[t["distance"] > s1], 3.0, atol=1e-12)
    # it happens while cruising: the events say cruise before and after, the speed near target
    events = sim.session.events
    within = (t["distance"] >= s0) & (t["distance"] <= s1)
    when = t["stamp_ns"][within]
    phases = events.label[np.searchsorted(events.stamp_ns, [when[0], when[-1]], side="right") - 1]
    assert list(phases) == ["cruise", "cruise"]
    assert t["velocity"][within].min() > 0.9 * 60 * KMH


def test_a_phone_mount_static_sample_reads_gravity_turned_by_the_mount():
    """45 deg tilt then 90 deg yaw: the sensor's x axis points left and 45 deg up, y backward, z
    up and to the right. Gravity's reaction (up) in the sensor frame: g (sin 45, 0, cos 45)."""
    sim = simulate_drive(road_case("phone_mount", seed=9, hills_deg=0.0))
    t, meta = _truth(sim), _meta(sim)
    g = float(gravity(56.95, 10.0))
    assert meta["gravity"] == pytest.approx(g)
    expected = g * np.array([np.sqrt(0.5), 0.0, np.sqrt(0.5)])
    np.testing.assert_allclose(_xyz(t, "specific_force")[0], expected, atol=1e-12)
    # the raw accelerometer over the first rest: K f + bias + noise, averaged
    rest = meta["rests"][0]
    n = int(np.searchsorted(t["stamp_ns"], rest["end_ns"]))
    k = np.array(meta["sensor"]["scale_misalignment_matrix"])
    raw = sim.session.imu.specific_force[:n] - _xyz(t, "bias")[:n]
    sigma = meta["accel_noise_std_per_sample"] + 0.03  # white noise + engine vibration (rms)
    np.testing.assert_allclose(raw.mean(axis=0), k @ expected, atol=5 * sigma / np.sqrt(n))


def test_gyro_scale_factor_and_misalignment_are_applied_as_documented():
    """gyro_out = diag(1 + sf) M omega + bias + noise. With the white noise off, a least-squares
    fit of gyro_out on the true rate (with an offset) gives K = diag(1 + sf) M and the bias back
    to rounding; with noise, the gyro's noise is what is left."""
    m = misalignment_matrix(np.radians(0.5))
    sensor = SensorParameters(
        gyro_scale_factor=(0.005, -0.003, 0.01),
        gyro_misalignment=m.tolist(),
        gyro_noise_density=0.0,
    )
    opts = DriveOptions(
        seed=10,
        speed_kmh=50,
        distance_m=4000,
        turns=6,
        hills_deg=3,
        tilt_deg=30,
        roll_deg=40,
        yaw_deg=60,
        sensor=sensor,
    )
    sim = simulate_drive(opts)
    t, meta = _truth(sim), _meta(sim)
    w = _xyz(t, "angular_rate")
    assert np.abs(w).max(axis=0).min() > 0.05  # every sensor axis turns
    fit, *_ = np.linalg.lstsq(np.column_stack([w, np.ones(len(w))]), sim.session.imu.angular_rate)
    k_expected = np.diag([1.005, 0.997, 1.01]) @ m
    np.testing.assert_allclose(fit[:3].T, k_expected, atol=1e-12)
    np.testing.assert_allclose(fit[3], meta["gyro_bias_total"], atol=1e-14)
    np.testing.assert_allclose(meta["sensor"]["gyro_scale_misalignment_matrix"], k_expected)
    noisy = simulate_drive(
        dataclasses.replace(
            opts,
            sensor=SensorParameters(
                gyro_scale_factor=(0.005, -0.003, 0.01), gyro_misalignment=m.tolist()
            ),
        )
    )
    residual = noisy.session.imu.angular_rate - sim.session.imu.angular_rate
    sigma = SensorParameters().gyro_noise_density * np.sqrt(opts.rate_hz)
    # the std of n normal samples is within 5 sigma / sqrt(2 n) of the true one
    np.testing.assert_allclose(residual.std(axis=0), sigma, atol=5 * sigma / np.sqrt(2 * len(w)))
    # the misalignment is no rotation (symmetric); each pair of sensed axes (rows) is 0.5 deg
    # from square, to first order (the second-order term is angle/4 relative: 0.2 %)
    assert np.allclose(m, m.T)
    for i, j in ((0, 1), (0, 2), (1, 2)):
        cos = m[i] @ m[j] / np.linalg.norm(m[i]) / np.linalg.norm(m[j])
        assert np.degrees(np.arcsin(abs(cos))) == pytest.approx(0.5, rel=3e-3)


def test_default_drives_are_unchanged_and_road_truth_adds_columns_only():
    plain = simulate_drive(DriveOptions(seed=3))
    assert tuple(plain.truth.column_names) == TRUTH_COLUMNS
    assert "segments" not in _meta(plain) and "turns" not in _meta(plain)["scenario"]
    full = simulate_drive(DriveOptions(seed=3, road_truth=True))
    assert tuple(full.truth.column_names) == TRUTH_COLUMNS + ROAD_TRUTH_COLUMNS
    assert full.truth.select(list(TRUTH_COLUMNS)).equals(plain.truth.select(list(TRUTH_COLUMNS)))
    np.testing.assert_array_equal(full.session.imu.specific_force, plain.session.imu.specific_force)
    np.testing.assert_array_equal(full.session.imu.angular_rate, plain.session.imu.angular_rate)
    # the issue's --grade-change 1 drive: road truth on by itself, the road pitch is the grade
    graded = simulate_drive(DriveOptions(seed=3, grade_change_deg=1.0))
    t = _truth(graded)
    assert np.degrees(t["road_pitch"]).max() == pytest.approx(1.0)
    np.testing.assert_allclose(t["road_pitch"], t["pitch"], atol=1e-15)


def test_obd_and_gps_speed_have_their_resolution():
    sim = simulate_drive(road_case("hills", seed=11))
    t = _truth(sim)
    obd, gps = sim.session.speed[topics.OBD_SPEED], sim.session.speed[topics.GPS_SPEED]
    kmh = obd.speed / KMH
    np.testing.assert_allclose(kmh, np.round(kmh), atol=1e-9)  # integer km/h
    index = np.searchsorted(t["stamp_ns"], obd.stamp_ns)
    assert np.abs(kmh - t["velocity"][index] / KMH).max() <= 0.5 + 1e-9
    assert (
        4.9 < len(obd) / sim.session.duration_s < 5.1
        and 0.9 < len(gps) / sim.session.duration_s < 1.1
    )
    knots = gps.speed * 3600 / 1852
    np.testing.assert_allclose(knots * 100, np.round(knots * 100), atol=1e-6)
    index = np.searchsorted(t["stamp_ns"], gps.stamp_ns)
    horizontal = t["velocity"][index] * np.cos(t["road_pitch"][index])
    assert np.std(gps.speed - horizontal) == pytest.approx(0.05, rel=0.25)  # documented noise


def test_twenty_minutes_at_60_hz():
    # how fast is the benchmarks' business (about 0.15 s on one core), not a test's
    sim = simulate_drive(ROAD_CASES["twenty_minutes"])
    assert len(sim.session.imu) == 72001


def test_cli_options_reach_the_simulation(tmp_path):
    out = tmp_path / "d.mcap"
    args = [
        "simulate",
        "drive",
        "-o",
        str(out),
        "--seed",
        "12",
        "--speed",
        "50",
        "--duration-min",
        "4",
        "--stops",
        "1",
        "--stop-s",
        "15",
        "--turns",
        "3",
        "--turn-angle",
        "60",
        "--turn-lateral-accel",
        "1.5",
        "--hills",
        "2",
        "--grade-step",
        "1.5",
        "--grade-step-length",
        "40",
        "--bank",
        "2",
        "--crossfall",
        "0.5",
        "--body-pitch",
        "0.4",
        "--body-roll",
        "0.3",
        "--mount-tilt",
        "45",
        "--mount-roll",
        "3",
        "--mount-yaw",
        "90",
        "--gyro-scale-factor",
        "0.005",
        "--gyro-misalignment",
        "0.2",
        "--obd-speed-rate",
        "2",
        "--gps-speed-rate",
        "1",
        "--odometer-at-stops",
    ]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    truth, meta = read_truth(out)
    scenario = meta["scenario"]
    expected = {
        "speed_kmh": 50,
        "duration_s": 240,
        "stops": 1,
        "stop_s": 15,
        "turns": 3,
        "turn_deg": 60,
        "turn_lateral_accel": 1.5,
        "hills_deg": 2,
        "grade_step_deg": 1.5,
        "grade_step_m": 40,
        "bank_deg": 2,
        "crossfall_deg": 0.5,
        "body_pitch_deg_per_mps2": 0.4,
        "body_roll_deg_per_mps2": 0.3,
        "tilt_deg": 45,
        "roll_deg": 3,
        "yaw_deg": 90,
        "obd_rate_hz": 2,
        "gps_rate_hz": 1,
        "odometer_at_stops": True,
    }
    assert {k: scenario[k] for k in expected} == expected
    assert meta["sensor"]["gyro_scale_factor"] == [0.005] * 3
    np.testing.assert_allclose(
        meta["sensor"]["gyro_misalignment"], misalignment_matrix(np.radians(0.2))
    )
    assert set(ROAD_TRUTH_COLUMNS) <= set(truth.column_names) and len(meta["segments"]) == 2
    assert (truth["stamp_ns"][-1].as_py() - truth["stamp_ns"][0].as_py()) * 1e-9 == pytest.approx(
        240, abs=0.05
    )
    # the API makes the same session from the same options
    api = simulate_drive(
        DriveOptions(
            seed=12,
            speed_kmh=50,
            duration_s=240,
            stops=1,
            stop_s=15,
            turns=3,
            turn_deg=60,
            turn_lateral_accel=1.5,
            hills_deg=2,
            grade_step_deg=1.5,
            grade_step_m=40,
            bank_deg=2,
            crossfall_deg=0.5,
            body_pitch_deg_per_mps2=0.4,
            body_roll_deg_per_mps2=0.3,
            tilt_deg=45,
            roll_deg=3,
            yaw_deg=90,
            obd_rate_hz=2,
            gps_rate_hz=1,
            odometer_at_stops=True,
            sensor=SensorParameters(
                gyro_scale_factor=(0.005,) * 3,
                gyro_misalignment=misalignment_matrix(np.radians(0.2)).tolist(),
            ),
        )
    )
    assert api.truth.equals(truth)


def test_cli_grade_change_and_case(tmp_path):
    runner = CliRunner()
    graded = tmp_path / "g.mcap"
    result = runner.invoke(cli, ["simulate", "drive", "-o", str(graded), "--grade-change", "1"])
    assert result.exit_code == 0, result.output
    truth, _ = read_truth(graded)
    api = simulate_drive(DriveOptions(grade_change_deg=1.0))
    assert truth.equals(api.truth)
    case = tmp_path / "c.mcap"
    args = [
        "simulate",
        "drive",
        "-o",
        str(case),
        "--case",
        "phone_mount",
        "--seed",
        "3",
        "--turns",
        "2",
    ]
    result = runner.invoke(cli, args)
    assert result.exit_code == 0, result.output
    truth, meta = read_truth(case)
    assert meta["scenario"]["tilt_deg"] == 45 and meta["scenario"]["turns"] == 2
    assert meta["sensor"]["gyro_scale_factor"] == [0.005] * 3 and meta["seed"] == 3
    bad = runner.invoke(
        cli, ["simulate", "drive", "-o", str(tmp_path / "b.mcap"), "--gyro-scale-factor", "1,2"]
    )
    assert bad.exit_code == 2 and bad.output.count("\n") == 1


@pytest.mark.parametrize("name", sorted(ROAD_CASES))
def test_every_road_case_simulates_with_segments(name):
    sim = simulate_drive(road_case(name, seed=1))
    meta = _meta(sim)
    total = sim.truth["distance"].to_numpy()[-1]
    assert sum(s["distance_m"] for s in meta["segments"]) == pytest.approx(total, abs=1e-6)
    assert set(sim.session.speed) == {topics.SPEEDOMETER, topics.OBD_SPEED, topics.GPS_SPEED}
