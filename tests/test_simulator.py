"""The simulator against physics and published values: its truth must be self-consistent and its
sensor output must follow the documented model (acc_out = (1 + SF) a + bias + noise)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from imulog.recorder.simulation import (
    TRUTH_METADATA_KEY,
    CalibrationOptions,
    DriveOptions,
    simulate,
    simulate_calibration,
    simulate_drive,
    simulate_paper,
)
from imulog.schemas import topics
from imulog.schemas.earth import gravity
from imulog.schemas.errors import InputError
from imulog.schemas.events import POSITIONS

#: The paper's Table 1 (MotionNode): bias (m/s^2) and scale factor per axis.
TABLE1_BIAS = np.array([-0.1418, 0.2275, -0.1060])
TABLE1_SF = np.array([-0.0043, -0.00079, -0.0019])
#: Normal gravity at 45 deg latitude, sea level (GRS80 published value), m/s^2.
G45 = 9.806199
#: Documented default white noise: 0.02 m/s^2 per sample at 60 Hz.
NOISE_60HZ = 0.02


def _truth(sim):
    return {name: sim.truth.column(name).to_numpy() for name in sim.truth.column_names}


def _seconds(stamp_ns):
    return (stamp_ns - stamp_ns[0]) * 1e-9


@pytest.fixture(scope="module")
def drive():
    opts = DriveOptions(
        speed_kmh=60,
        distance_m=900,
        static_s=10,
        end_static_s=5,
        stops=1,
        stop_s=5,
        grade_deg=1.0,
        grade_change_deg=2.0,
        seed=3,
    )
    return simulate_drive(opts)


@pytest.fixture(scope="module")
def calibration():
    return simulate_calibration(CalibrationOptions(repetitions=2, hold_s=20, rotation_s=3, seed=5))


def test_truth_integrates_consistently(drive):
    t = _truth(drive)
    seconds = _seconds(t["stamp_ns"])
    velocity = cumulative_trapezoid(t["acceleration"], seconds, initial=0.0)
    distance = cumulative_trapezoid(t["velocity"], seconds, initial=0.0)
    np.testing.assert_allclose(velocity, t["velocity"], atol=1e-6, rtol=0)
    np.testing.assert_allclose(distance, t["distance"], atol=1e-6, rtol=0)


def test_true_distance_is_the_requested_one_and_the_car_stops(drive):
    t = _truth(drive)
    assert t["distance"][-1] == pytest.approx(900.0, abs=1e-6)
    assert abs(t["velocity"][-1]) < 1e-9
    assert t["velocity"].min() > -1e-9
    assert t["velocity"].max() * 3.6 == pytest.approx(60.0, rel=5e-3)


def test_true_distance_for_each_paper_drive():
    for sim, (_, dist) in zip(
        simulate_paper(static_s=5)[1:], [(40, 750), (60, 1050), (75, 1100)], strict=True
    ):
        assert _truth(sim)["distance"][-1] == pytest.approx(dist, abs=1e-6)


def test_at_rest_specific_force_magnitude_is_published_gravity():
    sim = simulate_calibration(
        CalibrationOptions(repetitions=1, hold_s=2, rotation_s=1, latitude_deg=45.0, height_m=0.0)
    )
    t = _truth(sim)
    force = np.stack([t["specific_force_x"], t["specific_force_y"], t["specific_force_z"]], -1)
    np.testing.assert_allclose(np.linalg.norm(force, axis=1), G45, atol=1e-6)


def test_drive_at_rest_on_level_road_feels_only_gravity():
    sim = simulate_drive(DriveOptions(static_s=5, end_static_s=5))
    t = _truth(sim)
    rest = ~t["moving"]
    g = float(gravity(sim.session.metadata.latitude_deg, sim.session.metadata.height_m))
    assert g == pytest.approx(9.8167, abs=1e-4)  # Riga, DESIGN.md errata
    np.testing.assert_allclose(t["specific_force_z"][rest], g, atol=1e-9)
    np.testing.assert_allclose(t["specific_force_x"][rest], 0.0, atol=1e-9)


def _holds(sim):
    """(label, rep, first index, last index) of each calibration hold."""
    ev, stamps = sim.session.events, sim.session.imu.stamp_ns
    out = []
    for stamp, label, text in zip(ev.stamp_ns, ev.label, ev.text, strict=True):
        if label == "moving":
            continue
        fields = dict(item.split("=") for item in text.split())
        first = int(np.searchsorted(stamps, stamp))
        last = int(np.searchsorted(stamps, int(fields["end"])))
        out.append((label, int(fields["rep"]), first, last))
    return out


def test_calibration_events_mark_six_positions_five_times():
    sim = simulate_calibration(CalibrationOptions(hold_s=1, rotation_s=1))
    ev = sim.session.events
    assert set(ev.kind) == {"position"}
    holds = _holds(sim)
    assert len(holds) == 30
    for pos in POSITIONS:
        assert sorted(rep for label, rep, _, _ in holds if label == pos) == [1, 2, 3, 4, 5]
    assert list(ev.label).count("moving") == 29
    assert sim.session.metadata.kind == "calibration"


def test_calibration_holds_point_the_named_axis_up_or_down(calibration):
    t = _truth(calibration)
    g = float(gravity(56.95, 10.0))
    for label, _, first, last in _holds(calibration):
        axis = "xyz".index(label[0])
        sign = 1.0 if label.endswith("_up") else -1.0
        hold = slice(first, last + 1)
        assert not t["moving"][hold].any()
        np.testing.assert_allclose(t[f"specific_force_{'xyz'[axis]}"][hold], sign * g, atol=1e-9)
        assert last - first + 1 == 20 * 60


def test_gyro_sees_the_turn_between_positions(calibration):
    """x_up -> x_down is a half turn: the angular rate integrates to pi rad. In every turn the
    gravity reaction seen in the body frame obeys df/dt = -omega x f (a vector fixed in the level
    frame, seen from the turning body)."""
    t = _truth(calibration)
    holds = _holds(calibration)
    rate = np.stack([t["angular_rate_x"], t["angular_rate_y"], t["angular_rate_z"]], -1)
    force = np.stack([t["specific_force_x"], t["specific_force_y"], t["specific_force_z"]], -1)
    seconds = _seconds(t["stamp_ns"])
    half_turn = slice(holds[0][3], holds[1][2] + 1)
    angle = np.trapezoid(np.linalg.norm(rate[half_turn], axis=1), seconds[half_turn])
    assert angle == pytest.approx(np.pi, rel=1e-3)
    turning = t["moving"]
    derivative = np.gradient(force, seconds, axis=0)
    expected = -np.cross(rate, force)
    np.testing.assert_allclose(derivative[turning], expected[turning], atol=0.02)
    assert np.abs(expected[turning]).max() > 5.0
    measured = calibration.session.imu.angular_rate[half_turn].mean(axis=0)
    assert np.linalg.norm(measured) > 0.5  # the gyro output shows the turn, not just its bias


def test_static_hold_output_follows_the_sensor_model(calibration):
    """Mean of (output - (1 + SF) f - bias) within 4 standard errors of 0; noise std as
    documented (0.02 m/s^2 per sample at 60 Hz)."""
    t = _truth(calibration)
    out = calibration.session.imu.specific_force
    force = np.stack([t[f"specific_force_{a}"] for a in "xyz"], -1)
    bias = np.stack([t[f"bias_{a}"] for a in "xyz"], -1)
    for _, _, first, last in _holds(calibration):
        hold = slice(first, last + 1)
        residual = out[hold] - (1 + TABLE1_SF) * force[hold] - bias[hold]
        n = len(residual)
        assert np.all(np.abs(residual.mean(axis=0)) < 4 * NOISE_60HZ / np.sqrt(n))
        np.testing.assert_allclose(residual.std(axis=0), NOISE_60HZ, rtol=0.1)


def test_up_down_pairs_give_back_table1(calibration):
    """The paper's eqs. 3 and 4 (errata applied) on the output return Table 1's bias and SF
    within the noise, and the truth bias stays near Table 1 (turn-on 1-sigma ~ 0.002 m/s^2)."""
    out = calibration.session.imu.specific_force
    g = float(gravity(56.95, 10.0))
    means = {
        label: out[first : last + 1].mean(axis=0)
        for label, rep, first, last in _holds(calibration)
        if rep == 1
    }
    for axis, name in enumerate("xyz"):
        up, down = means[f"{name}_up"][axis], means[f"{name}_down"][axis]
        assert (up - down) / (2 * g) - 1 == pytest.approx(TABLE1_SF[axis], abs=2e-4)
        assert (up + down) / 2 == pytest.approx(TABLE1_BIAS[axis], abs=0.01)
    bias = _truth(calibration)["bias_x"]
    assert abs(bias.mean() - TABLE1_BIAS[0]) < 0.01


def test_grade_and_tilt_put_gravity_on_the_forward_axis():
    grade, tilt = 2.0, 1.5
    sim = simulate_drive(DriveOptions(static_s=20, grade_deg=grade, tilt_deg=tilt, seed=1))
    t = _truth(sim)
    g = float(gravity(56.95, 10.0))
    pitch = np.radians(grade + tilt)
    rest = slice(0, 20 * 60)
    np.testing.assert_allclose(t["pitch"][rest], pitch, atol=1e-12)
    np.testing.assert_allclose(t["specific_force_x"][rest], g * np.sin(pitch), atol=1e-9)
    np.testing.assert_allclose(t["specific_force_z"][rest], g * np.cos(pitch), atol=1e-9)
    x = sim.session.imu.specific_force[rest, 0] - t["bias_x"][rest]
    expected = (1 + TABLE1_SF[0]) * g * np.sin(pitch)
    assert abs(x.mean() - expected) < 4 * x.std() / np.sqrt(len(x)) * 3  # vibration is coloured
    assert abs(x.mean() - expected) < 0.005  # vs g sin(3.5 deg) = 0.6 m/s^2


def test_gyro_sees_the_grade_change(drive):
    """The road climbs by 2 more degrees: nose-up pitch is a negative rate about y (left)."""
    t = _truth(drive)
    seconds = _seconds(t["stamp_ns"])
    turned = np.trapezoid(t["angular_rate_y"], seconds)
    assert turned == pytest.approx(-np.radians(2.0), rel=1e-3)
    assert t["pitch"][-1] == pytest.approx(np.radians(3.0), abs=1e-9)


def test_phase_events_of_a_drive_with_one_stop(drive):
    ev = drive.session.events
    assert set(ev.kind) == {"phase"}
    expected = ["static", "accelerate", "cruise", "brake"] * 2 + ["static"]
    assert list(ev.label) == expected
    t = _truth(drive)
    stamps = drive.session.imu.stamp_ns
    for stamp, label in zip(ev.stamp_ns, ev.label, strict=True):
        i = int(np.searchsorted(stamps, stamp))
        assert stamps[i] == stamp
        if label == "accelerate":
            assert t["velocity"][i] < 1e-9 < t["velocity"][i + 1]
        if label == "cruise":
            assert t["velocity"][i] * 3.6 == pytest.approx(60, rel=5e-3)


def test_speedometer_reads_high_at_1_kmh_resolution(drive):
    readings = drive.session.speed[topics.SPEEDOMETER]
    t = _truth(drive)
    params = json.loads(drive.truth.schema.metadata[TRUTH_METADATA_KEY])["references"]
    assert params["speedometer_gain"] == 1.03 and params["speedometer_offset_kmh"] == 1.0
    index = np.searchsorted(t["stamp_ns"], readings.stamp_ns)
    true_kmh = t["velocity"][index] * 3.6
    shown = readings.speed * 3.6
    np.testing.assert_allclose(shown, np.round(shown), atol=1e-9)
    moving = true_kmh >= 1.0
    assert moving.sum() >= 5
    np.testing.assert_allclose(shown[moving], np.round(1.03 * true_kmh[moving] + 1.0), atol=1e-9)
    assert np.all(shown[moving] >= true_kmh[moving])
    gaps = np.diff(readings.stamp_ns) * 1e-9
    assert gaps.min() >= 5.0 - 1 / 60 and gaps.max() <= 10.0 + 1 / 60
    np.testing.assert_allclose(readings.resolution, 1 / 3.6)
    assert np.all(readings.log_ns > readings.stamp_ns)
    assert set(readings.source) == {"simulator"}


def test_odometer_floors_to_a_tenth_of_a_km(drive):
    readings = drive.session.distance[topics.ODOMETER]
    start = json.loads(drive.truth.schema.metadata[TRUTH_METADATA_KEY])["scenario"]
    count = start["odometer_start_count_m"]
    assert len(readings) == 2
    np.testing.assert_allclose(readings.distance % 100.0, 0.0, atol=1e-6)
    assert readings.distance[0] <= count < readings.distance[0] + 100
    assert readings.distance[1] <= count + 900.0 < readings.distance[1] + 100
    np.testing.assert_allclose(readings.resolution, 100.0)


def test_metadata_and_time_base():
    sims = simulate("paper", static_s=2, hold_s=1, rotation_s=1, repetitions=1)
    names = [s.name for s in sims]
    assert names == ["calibration", "drive_40kmh", "drive_60kmh", "drive_75kmh"]
    starts = [s.session.start_ns for s in sims]
    assert all(a < b for a, b in zip(starts, starts[1:], strict=False))
    for sim in sims:
        meta, imu = sim.session.metadata, sim.session.imu
        assert (meta.vehicle, meta.protocol, meta.rate_hz, meta.latitude_deg) == (
            "simulated",
            "simulator",
            60.0,
            56.95,
        )
        np.testing.assert_allclose(np.diff(imu.stamp_ns), 1e9 / 60, atol=1)
        assert np.all(imu.log_ns > imu.stamp_ns)
        np.testing.assert_array_equal(sim.truth.column("stamp_ns").to_numpy(), imu.stamp_ns)
    assert [s.session.metadata.kind for s in sims] == ["calibration"] + ["drive"] * 3


def test_any_rate():
    sim = simulate_drive(DriveOptions(rate_hz=100.0, static_s=2, end_static_s=2))
    assert np.diff(sim.session.imu.stamp_ns).max() == 10_000_000
    assert _truth(sim)["distance"][-1] == pytest.approx(750.0, abs=1e-6)


def test_deterministic_for_a_seed():
    a = simulate_drive(DriveOptions(static_s=2, seed=7))
    b = simulate_drive(DriveOptions(static_s=2, seed=7))
    c = simulate_drive(DriveOptions(static_s=2, seed=8))
    np.testing.assert_array_equal(a.session.imu.specific_force, b.session.imu.specific_force)
    assert a.truth.equals(b.truth)
    assert not np.array_equal(a.session.imu.specific_force, c.session.imu.specific_force)


def test_a_tilt_does_not_reshuffle_the_noise():
    a = simulate_drive(DriveOptions(static_s=2))
    b = simulate_drive(DriveOptions(static_s=2, tilt_deg=1.0))
    np.testing.assert_array_equal(_truth(a)["bias_x"], _truth(b)["bias_x"])
    np.testing.assert_array_equal(
        a.session.speed[topics.SPEEDOMETER].stamp_ns, b.session.speed[topics.SPEEDOMETER].stamp_ns
    )


def test_misalignment_enters_the_output():
    from imulog.recorder.simulation import SensorParameters

    m = [[1.0, 0.01, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    opts = CalibrationOptions(
        repetitions=1, hold_s=10, rotation_s=1, sensor=SensorParameters(misalignment=m)
    )
    sim = simulate_calibration(opts)
    t = _truth(sim)
    (_, _, first, last) = next(h for h in _holds(sim) if h[0] == "y_up")
    x = sim.session.imu.specific_force[first : last + 1, 0] - t["bias_x"][first : last + 1]
    g = float(gravity(56.95, 10.0))
    assert x.mean() == pytest.approx((1 + TABLE1_SF[0]) * 0.01 * g, abs=4 * 0.02 / np.sqrt(600))


def test_too_short_a_distance_is_an_input_error():
    with pytest.raises(InputError, match="too short"):
        simulate_drive(DriveOptions(speed_kmh=75, distance_m=50))
    with pytest.raises(InputError, match="does not take"):
        simulate("calibration", speed_kmh=40)


def test_default_drive_starts_after_the_default_calibration():
    """A plain ``simulate calibration`` and a plain ``simulate drive`` pair (the drive is dated
    after the calibration, the day after as in the paper preset); the paper keeps its dates."""
    cal = simulate("calibration", repetitions=1, hold_s=2.0)[0].session
    drive = simulate("drive", static_s=5.0, distance_m=200.0)[0].session
    assert cal.metadata.started_at == "2010-05-10T09:00:00Z"
    assert drive.metadata.started_at == "2010-05-11T10:00:00Z"
    assert drive.imu.stamp_ns[0] > cal.imu.stamp_ns[-1]
    paper = simulate_paper(static_s=5.0, calibration=CalibrationOptions(repetitions=1, hold_s=2.0))
    assert [s.session.metadata.started_at for s in paper] == [
        "2010-05-10T09:00:00Z",
        "2010-05-11T10:00:00Z",
        "2010-05-11T11:00:00Z",
        "2010-05-11T12:00:00Z",
    ]
