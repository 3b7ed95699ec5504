"""How ``process`` wires the stages: calibration pairing by sensor, no rest while a speed reference
says the car moves, the start speed of a drive that does not start at rest, and the mounting
alignment. Against simulated truth (the simulator's velocity, distance and mount)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from imulog.cli.main import cli
from imulog.pipeline import columns as cols
from imulog.pipeline.calibration import Calibration
from imulog.pipeline.drive import process_drive
from imulog.pipeline.estimate import calibrate_session
from imulog.pipeline.integrate import integrate
from imulog.pipeline.multiposition import misalignment_matrix
from imulog.pipeline.params import (
    ALIGN_LEVEL,
    ALIGN_MOUNT,
    ALIGN_NONE,
    INS,
    ZUPT,
    Params,
    StaticParams,
)
from imulog.pipeline.runner import FileInfo, inspect_file, pair_calibration, process_folder
from imulog.pipeline.static import detect_static, reference_rest_mask
from imulog.recorder.simulation import (
    CalibrationOptions,
    DriveOptions,
    simulate_calibration,
    simulate_drive,
)
from imulog.schemas import topics
from imulog.schemas.reader import read_session
from imulog.schemas.session import Events, ImuFrames, Session, SessionMetadata, SpeedReadings
from imulog.schemas.writer import write_session
from tests.conftest import SAMPLES, T0_NS

KMH = 1 / 3.6


# ---- 1. calibration pairing by sensor ----------------------------------------------------------
def _info(name: str, start_s: float, sensor: str, kind: str = "drive") -> FileInfo:
    return FileInfo(f"{name}.mcap", name, "0" * 64, kind, int(start_s * 1e9), sensor)


def _cal(name: str) -> Calibration:
    return Calibration(np.zeros(3), np.zeros(3), source=f"{name}.mcap")


def test_pairing_takes_the_latest_earlier_calibration_of_the_same_sensor() -> None:
    cals = [
        (_info("a_motionnode", 10, "MotionNode", "calibration"), _cal("a")),
        (_info("b_phone", 20, "Pixel 3", "calibration"), _cal("b")),
        (_info("c_motionnode_later", 50, "MotionNode", "calibration"), _cal("c")),
    ]
    cal, notes = pair_calibration(_info("drive", 30, "  motionnode "), cals)
    assert cal is cals[0][1] and notes == []  # not the later phone one, not the one after
    cal, notes = pair_calibration(_info("drive", 30, "VectorNav VN-100"), cals)
    assert cal is None
    assert "VectorNav VN-100" in notes[0] and "'MotionNode'" in notes[0] and "'Pixel 3'" in notes[0]
    cal, notes = pair_calibration(_info("drive", 5, "MotionNode"), cals)
    assert cal is None and "no calibration session recorded before" in notes[0]
    # either side silent about its sensor: the time-only rule, and a note says so
    cal, notes = pair_calibration(_info("drive", 30, ""), cals)
    assert cal is cals[1][1] and "by time only" in notes[0]
    unnamed = [(_info("u", 10, "", "calibration"), _cal("u"))]
    cal, notes = pair_calibration(_info("drive", 30, "Pixel 3"), unnamed)
    assert cal is unnamed[0][1] and "calibration session u does not name" in notes[0]


def test_process_folder_pairs_by_sensor_and_says_why_not(tmp_path) -> None:
    """The sample calibration (simulated MotionNode) is not applied to a drive of another sensor
    recorded after it, and the drive's notes say why; a MotionNode drive still gets it."""
    folder = tmp_path / "in"
    folder.mkdir()
    for name in ("calibration.mcap", "drive_40kmh.mcap"):
        (folder / name).symlink_to(SAMPLES / name)
    other = read_session(SAMPLES / "drive_60kmh.mcap")
    other.metadata.sensor = "phone accelerometer"
    write_session(folder / "phone_drive.mcap", other)
    report = process_folder(folder, tmp_path / "out", calibration=None)
    rows = {r[cols.DRIVE_ID]: r for r in pq.read_table(report.summary_path).to_pylist()}
    assert rows["drive_40kmh"][cols.CALIBRATION_SOURCE].endswith("calibration.mcap")
    assert rows["phone_drive"][cols.CALIBRATION_SOURCE] == "in-run"
    assert (
        "no calibration session of this drive's sensor ('phone accelerometer')"
        in rows["phone_drive"][cols.NOTES]
    )


# ---- 2 and 3. a drive that never rests, with and without a speed reference ---------------------
@pytest.fixture(scope="module")
def sample_calibration() -> Calibration:
    return calibrate_session(read_session(SAMPLES / "calibration.mcap"))


def _trimmed(opts: DriveOptions, keep_end_rest: bool):
    """A simulated drive cut to start on the move (once it passes 5 m/s, and, unless
    ``keep_end_rest``, to end when it falls below 5 m/s), with an OBD-like speed reference from the true
    velocity (integer km/h at 2.5 Hz). Returns the session and the truth over the kept samples."""
    sim = simulate_drive(opts)
    s, truth = sim.session, sim.truth
    v = truth["velocity"].to_numpy()
    fast = np.flatnonzero(v > 5.0)
    stamp = s.imu.stamp_ns
    first = int(fast[0])
    last = len(stamp) if keep_end_rest else int(fast[-1]) + 1
    sl = slice(first, last)
    imu = ImuFrames(stamp[sl], s.imu.specific_force[sl], s.imu.angular_rate[sl])
    ts = np.arange(stamp[first], stamp[last - 1], 400_000_000, dtype=np.int64)
    obd = np.round(np.interp(ts, stamp, v) / KMH) * KMH
    session = Session(
        dataclasses.replace(s.metadata),
        imu,
        speed={topics.OBD_SPEED: SpeedReadings(ts, obd, KMH, "simulated obd")},
        events=Events.empty(),
    )
    return session, truth.slice(first, last - first)


def _without_reference(session: Session) -> Session:
    return dataclasses.replace(session, speed={})


CRUISE = DriveOptions(seed=310, day=0, static_s=10.0, speed_kmh=60.0, distance_m=1500.0)


def test_no_rest_while_the_reference_says_the_car_moves(sample_calibration) -> None:
    session, truth = _trimmed(CRUISE, keep_end_rest=False)
    assert truth["velocity"].to_numpy().min() > 3.0  # the car moves all the time
    imu = session.imu
    # the premise: the detector's relative threshold alone calls part of the cruise rest
    alone = detect_static(imu.stamp_ns, imu.specific_force, imu.angular_rate, StaticParams())
    assert alone.num_rows >= 1
    out = process_drive(session, sample_calibration, Params())
    assert out.summary[cols.STATIC_COUNT] == 0
    assert any("not taken as rest" in n for n in out.notes)
    # the mask itself: rest allowed exactly where the reference is at or below 0.5 m/s, from
    # its second reading on (one reading alone does not veto rest: issue 13, item 5)
    obd = session.speed[topics.OBD_SPEED]
    ok = reference_rest_mask(obd.stamp_ns, obd.stamp_ns, obd.speed, obd.resolution)
    np.testing.assert_array_equal(ok[1:], obd.speed[1:] <= 0.5)
    assert ok[0]


def test_drive_starting_on_the_move_starts_from_the_reference_speed(sample_calibration) -> None:
    """v(0) = the reference at the first sample (within its 1 km/h resolution of the truth), so
    the velocity follows the truth; assuming 0 instead is off by v(0) all the way."""
    session, truth = _trimmed(CRUISE, keep_end_rest=False)
    v_true = truth["velocity"].to_numpy()
    d_true = truth["distance"].to_numpy() - truth["distance"][0].as_py()
    out = process_drive(session, sample_calibration, Params(method="paper"))
    s = out.summary
    assert s[cols.INITIAL_SPEED_SOURCE] == topics.OBD_SPEED
    assert s[cols.INITIAL_SPEED] == pytest.approx(v_true[0], abs=0.5 * KMH + 1e-9)
    assert any("starts from /vehicle/obd_speed" in n for n in out.notes)
    v = out.tables[cols.INTEGRATED.name][cols.VELOCITY].to_numpy()
    T = session.duration_s
    # budget: the start speed within half the resolution, a calibrated bias known to Table 1's
    # day-to-day deviation (0.0023 m/s^2, 4 sigma) and the white-noise random walk, over T s
    sigma = json.loads(truth.schema.metadata[b"imulog.truth"])["accel_noise_std_per_sample"]
    v_budget = (
        0.5 * KMH + 4 * 0.0023 * T + 4 * sigma / np.sqrt(session.metadata.rate_hz) * np.sqrt(T)
    )
    assert abs(v[-1] - v_true[-1]) < v_budget
    d = out.tables[cols.INTEGRATED.name][cols.DISTANCE].to_numpy()
    assert abs(d[-1] - d_true[-1]) < 0.5 * KMH * T + 4 * 0.0023 * T**2 / 2 + 1.0
    # without the reference: 0 assumed, said so, and the distance is short by about v(0) T
    blind = process_drive(_without_reference(session), sample_calibration, Params(method="paper"))
    assert blind.summary[cols.INITIAL_SPEED_SOURCE] == "assumed"
    assert blind.summary[cols.INITIAL_SPEED] == 0.0
    assert any("assumed" in n for n in blind.notes)
    assert d_true[-1] - blind.summary[cols.DISTANCE] > 0.9 * v_true[0] * T


def test_zupt_from_a_known_start_speed_to_a_stop(sample_calibration) -> None:
    """Known speed at the start, rest at the end: the drift is spread from the first sample to
    the stop. Budget: a start speed off by e0 (at most half the 1 km/h resolution) is removed
    linearly over the T s to the stop, leaving e0 T / 2 of distance; the white noise (q =
    sigma / sqrt(rate)) leaves a Brownian bridge, distance variance q^2 T^3 / 12 (4 sigma)."""
    session, truth = _trimmed(dataclasses.replace(CRUISE, seed=311, end_static_s=20.0), True)
    out = process_drive(session, sample_calibration, Params())
    assert out.summary[cols.INITIAL_SPEED_SOURCE] == topics.OBD_SPEED
    assert out.summary[cols.STATIC_COUNT] == 1
    v = truth["velocity"].to_numpy()
    d_true = truth["distance"].to_numpy()[-1] - truth["distance"][0].as_py()
    meta = json.loads(truth.schema.metadata[b"imulog.truth"])
    q = meta["accel_noise_std_per_sample"] / np.sqrt(meta["rate_hz"])
    T = float(np.count_nonzero(v > 1e-9)) / meta["rate_hz"]
    budget = 0.5 * KMH * T / 2 + 4 * q * np.sqrt(T**3 / 12)
    assert abs(out.summary[cols.DISTANCE] - d_true) < budget


def test_known_start_anchors_the_zero_velocity_drift() -> None:
    """A constant bias db over a drive that starts at v0 and ends at rest: zupt with the known
    start removes the drift exactly (v = v0 - a t, the truth)."""
    t = np.arange(0, 40.0, 0.01)
    stamp = (t * 1e9).astype(np.int64)
    v0, decel, db = 10.0, 0.5, 0.05
    a = np.where(t < v0 / decel, -decel, 0.0) + db
    static = t >= v0 / decel + 0.5
    out = integrate(stamp, a, static, "zupt", initial_velocity=v0)
    v_true = np.maximum(v0 - decel * t, 0.0)
    # to the trapezoid rule's half-sample smearing of the step in a at the stop (decel dt / 2)
    np.testing.assert_allclose(out[cols.VELOCITY].to_numpy(), v_true, atol=decel * 0.01 / 2 + 1e-9)


# ---- 4. mounting alignment ---------------------------------------------------------------------
def test_params_align_accepts_the_former_booleans() -> None:
    assert Params(align=True).align == ALIGN_LEVEL
    assert Params(align=False).align == ALIGN_NONE
    with pytest.raises(ValueError, match="align"):
        Params(align="sideways")


@pytest.mark.parametrize(
    "mount", [dict(yaw_deg=35.0), dict(yaw_deg=-70.0, tilt_deg=8.0, roll_deg=4.0, stops=1)]
)
def test_mount_recovers_the_distance_where_level_does_not(sample_calibration, mount) -> None:
    """The simulated sensor is turned by yaw in the car. Levelling leaves the heading, so the
    distance along the sensor's x is the true one times cos(yaw); the mount alignment finds the
    yaw and the distance is the true one (the 0.5 % aim of the paper drives)."""
    opts = dataclasses.replace(
        DriveOptions(seed=320, day=0, static_s=30.0, end_static_s=15.0), **mount
    )
    sim = simulate_drive(opts)
    true = sim.truth["distance"].to_numpy()[-1]
    level = process_drive(sim.session, sample_calibration, Params(method=ZUPT, align=ALIGN_LEVEL))
    if len(mount) == 1:  # yaw alone: levelling is the identity, x sees cos(yaw) of the motion
        assert level.summary[cols.DISTANCE] == pytest.approx(
            true * np.cos(np.radians(mount["yaw_deg"])), rel=0.01
        )
    assert abs(level.summary[cols.DISTANCE] - true) > 0.15 * true
    assert any("try --align mount" in n for n in level.notes)
    got = process_drive(sim.session, sample_calibration, Params(method=ZUPT, align=ALIGN_MOUNT))
    s = got.summary
    assert s[cols.DISTANCE] == pytest.approx(true, rel=0.005)
    assert s[cols.ALIGN_YAW] == pytest.approx(mount["yaw_deg"], abs=1.0)
    # the simulator's tilt raises the sensor's x (nose up), i.e. a negative pitch here
    assert s[cols.ALIGN_PITCH] == pytest.approx(-mount.get("tilt_deg", 0.0), abs=0.3)
    assert s[cols.ALIGN_ROLL] == pytest.approx(mount.get("roll_deg", 0.0), abs=0.3)
    assert s[cols.ALIGN_METHOD] in ("speed-reference", "principal-direction")
    assert s[cols.ALIGNED]


def test_mount_without_rest_falls_back_and_level_is_the_default(sample_calibration) -> None:
    session, _ = _trimmed(CRUISE, keep_end_rest=False)
    out = process_drive(session, sample_calibration, Params(method=ZUPT, align=ALIGN_MOUNT))
    assert out.summary[cols.ALIGN_METHOD] == ALIGN_NONE and not out.summary[cols.ALIGNED]
    assert Params().align == ALIGN_LEVEL and Params().method == INS


def test_sparse_speedometer_does_not_fix_the_heading_on_a_straight_drive(
    sample_calibration,
) -> None:
    """The paper drives' typed speedometer (a reading every 5-10 s, no turns): the speed fit
    leaves the heading free, so the principal direction is used, and the sensor's own x (yaw 0
    in the simulator) is found."""
    out = process_drive(
        read_session(SAMPLES / "drive_40kmh.mcap"),
        sample_calibration,
        Params(method=ZUPT, align=ALIGN_MOUNT),
    )
    assert out.summary[cols.ALIGN_METHOD] == "principal-direction"
    assert abs(out.summary[cols.ALIGN_YAW]) < 1.0


def test_sample_real_drive_is_not_paired_with_the_simulated_calibration(tmp_path) -> None:
    """samples/: the comma2k19 phone IMU (2018) was recorded after the simulated MotionNode
    calibration (2010) but is another sensor."""
    real = inspect_file(str(SAMPLES / "real/comma2k19_rav4_seg40.mcap"), "real", str(tmp_path))
    cal = inspect_file(str(SAMPLES / "calibration.mcap"), "calibration", str(tmp_path))
    assert cal.start_ns < real.start_ns and "MotionNode" in cal.sensor
    got, notes = pair_calibration(real, [(cal, _cal("calibration"))])
    assert got is None and "MotionNode" in notes[0]


# ---- 5. imulog calibrate --method multiposition ------------------------------------------------
BIAS = np.array([0.3, -0.2, 0.5])
SCALE = np.array([1.02, 0.97, 1.01])
ALPHA = np.array([0.01, -0.02, 0.015])


def _multipose_session(poses: int = 20, seed: int = 5) -> tuple[Session, float]:
    """A hand-held calibration with no events: the sensor (raw f = (T K)^-1 a + b) held still in
    ``poses`` random orientations for 4-7 s each, moved for 3 s between them."""
    g = 9.80
    rng = np.random.default_rng(seed)
    rate = 100
    up = Rotation.random(poses, random_state=seed + 1).apply([0, 0, g])
    inv = np.linalg.inv(misalignment_matrix(ALPHA) * SCALE)
    parts_f, parts_w = [], []
    for k in range(poses):
        raw = up[k] @ inv.T + BIAS
        hold = int((4 + 3 * rng.random()) * rate)
        parts_f += [raw + rng.normal(0, 0.02, (hold, 3)), raw + rng.normal(0, 2.0, (3 * rate, 3))]
        parts_w += [rng.normal(0, 0.002, (hold, 3)), rng.normal(0, 1.0, (3 * rate, 3))]
    f, w = np.vstack(parts_f), np.vstack(parts_w)
    stamp = T0_NS + (np.arange(len(f)) * 1e9 / rate).astype(np.int64)
    meta = SessionMetadata(
        kind="calibration", sensor="test IMU", rate_hz=rate, latitude_deg=45.0, height_m=0.0
    )
    return Session(meta, ImuFrames(stamp, f, w)), g


def test_calibrate_multiposition_cli_on_a_simulated_session_without_events(tmp_path) -> None:
    session, g = _multipose_session()
    path = tmp_path / "poses.mcap"
    write_session(path, session)
    out = tmp_path / "cal.json"
    result = CliRunner().invoke(
        cli,
        ["calibrate", str(path), "--method", "multiposition", "--gravity", str(g), "-o", str(out)],
    )
    assert result.exit_code == 0, result.output
    assert "20 static poses" in result.output and "RMS of |a| - g" in result.output
    assert "misalignment (rad)" in result.output and f"g = {g:.6f}" in result.output
    cal = Calibration.load_file(out)
    assert cal.method == "multi-position" and cal.gravity == g
    # the model out = M a + b with M = (T K)^-1: the simulated sensor's own
    np.testing.assert_allclose(cal.matrix_bias, BIAS, atol=0.01)
    np.testing.assert_allclose(
        cal.matrix, np.linalg.inv(misalignment_matrix(ALPHA) * SCALE), atol=2e-3
    )
    # and process takes it, applying the full model (a multi-position fit has no per-axis one)
    drive = simulate_drive(
        DriveOptions(seed=330, static_s=15.0, end_static_s=8.0, distance_m=300.0)
    )
    out_drive = process_drive(drive.session, cal, Params())
    assert out_drive.summary[cols.CORRECTION] == "matrix"
    assert any("multi-position calibration" in n for n in out_drive.notes)


def test_multiposition_refuses_a_six_position_session(tmp_path) -> None:
    """Six orientations (each axis up and down) cannot fix nine parameters: a clear error, and
    the six-position method still works on the same session without its events."""
    sim = simulate_calibration(
        CalibrationOptions(seed=9, repetitions=2, hold_s=10.0, rotation_s=3.0)
    )
    path = tmp_path / "six.mcap"
    write_session(path, dataclasses.replace(sim.session, events=Events.empty()))
    bad = CliRunner().invoke(cli, ["calibrate", str(path), "--method", "multiposition"])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    assert str(path) in bad.output and "six-position method" in bad.output
    good = CliRunner().invoke(cli, ["calibrate", str(path), "--gravity", "9.81"])
    assert good.exit_code == 0, good.output
    assert "g = 9.810000" in good.output and "positions found from the gravity" in good.output
