"""Pipeline stages on small synthetic arrays whose exact answer is known by construction."""

from __future__ import annotations

import numpy as np
import pytest

from imulog.pipeline import columns as cols
from imulog.pipeline.calibration import Calibration
from imulog.pipeline.compare import compare, figures
from imulog.pipeline.correct import apply_calibration, correct, leveling_rotation, roll_pitch_deg
from imulog.pipeline.estimate import (
    estimate_calibration,
    fit_matrix,
    label_holds,
    position_from_gravity,
    site_gravity,
    six_position,
)
from imulog.pipeline.integrate import integrate
from imulog.pipeline.static import detect_static, interval_mask, phase_mask, runs
from imulog.schemas import topics
from imulog.schemas.earth import DEFAULT_LATITUDE_DEG
from imulog.schemas.session import DistanceReadings, Events, SpeedReadings

RATE = 60.0
T0 = 1_600_000_000_000_000_000
G = 9.80


def stamps(n: int) -> np.ndarray:
    return T0 + np.round(np.arange(n) * 1e9 / RATE).astype(np.int64)


def test_site_gravity_published_value_and_default_note():
    g, notes = site_gravity(45.0, 0.0)
    assert g == pytest.approx(9.806199, abs=2e-6)  # GRS80 normal gravity at 45 deg
    assert notes == []
    g, notes = site_gravity(None, None)
    assert len(notes) == 2 and str(DEFAULT_LATITUDE_DEG) in notes[0]


def test_runs_and_interval_mask():
    mask = np.array([0, 1, 1, 0, 0, 1, 1, 1, 0, 1], dtype=bool)
    start, end = runs(mask)
    assert start.tolist() == [1, 5, 9] and end.tolist() == [3, 8, 10]


def _rest_move_rest(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """20 s at rest (noise 0.02), 20 s with vibration 0.2 m/s^2, 20 s at rest."""
    n = int(60 * RATE)
    f = np.tile([0.0, 0.0, G], (n, 1)) + rng.normal(0, 0.02, (n, 3))
    w = rng.normal(0, 0.003, (n, 3))
    moving = slice(int(20 * RATE), int(40 * RATE))
    f[moving] += rng.normal(0, 0.2, (int(20 * RATE), 3))
    w[moving] += rng.normal(0, 0.05, (int(20 * RATE), 3))
    return stamps(n), f, w


def test_static_detector_finds_rest_from_its_own_noise():
    t, f, w = _rest_move_rest(np.random.default_rng(1))
    iv = detect_static(t, f, w)
    assert iv.num_rows == 2
    start, end = iv[cols.START_INDEX].to_numpy(), iv[cols.END_INDEX].to_numpy()
    # each interval stays inside its rest period and covers all of it but about one window
    assert start[0] == 0 and end[0] <= 20 * RATE and end[0] >= 18 * RATE
    assert start[1] >= 40 * RATE and start[1] <= 42 * RATE and end[1] == len(t)
    assert iv[cols.MEAN[2]].to_numpy() == pytest.approx([G, G], abs=0.005)
    # the same data scaled by 10 (a different unit of noise) gives the same intervals
    iv10 = detect_static(t, f * 10, w * 10)
    assert iv10[cols.START_INDEX].to_pylist() == iv[cols.START_INDEX].to_pylist()


def test_static_detector_drops_short_rest_and_honours_allowed():
    t, f, w = _rest_move_rest(np.random.default_rng(2))
    allowed = np.ones(len(t), dtype=bool)
    allowed[int(45 * RATE) :] = False
    iv = detect_static(t, f, w, allowed=allowed)
    assert iv[cols.END_INDEX].to_numpy()[-1] <= 45 * RATE


def test_phase_mask():
    t = stamps(600)
    ev = Events(t[[100, 300, 500]], "phase", ["static", "accelerate", "static"], "")
    m = phase_mask(t, ev)
    assert m[:300].all() and not m[300:500].any() and m[500:].all()
    assert phase_mask(t, Events.empty()) is None


def _six_position_session(bias, sf, misalign, reps=2, hold_s=8.0, turn_s=2.0, noise=0.0, seed=0):
    """A synthetic calibration: each position held hold_s, turns with a large gyro rate."""
    rng = np.random.default_rng(seed)
    k = np.diag(1 + np.asarray(sf)) @ np.asarray(misalign)
    order = ["x_up", "x_down", "y_up", "y_down", "z_up", "z_down"]
    f, w, ev = [], [], []
    n_hold, n_turn = int(hold_s * RATE), int(turn_s * RATE)
    index = 0
    for r in range(1, reps + 1):
        for p in order:
            truth = np.zeros(3)
            truth["xyz".index(p[0])] = G if p.endswith("up") else -G
            f.append(np.tile(k @ truth + bias, (n_hold, 1)) + rng.normal(0, noise, (n_hold, 3)))
            w.append(rng.normal(0, 0.003, (n_hold, 3)))
            ev.append((index, p, f"rep={r}"))
            index += n_hold
            f.append(rng.normal(0, 3.0, (n_turn, 3)))
            w.append(rng.normal(0, 1.0, (n_turn, 3)))
            ev.append((index, "moving", ""))
            index += n_turn
    f, w = np.vstack(f), np.vstack(w)
    t = stamps(len(f))
    idx = [e[0] for e in ev]
    events = Events(t[idx], "position", [e[1] for e in ev], [e[2] for e in ev])
    return t, f, w, events


BIAS = np.array([-0.1418, 0.2275, -0.1060])  # the paper's Table 1
SF = np.array([-0.0043, -0.00079, -0.0019])


@pytest.mark.parametrize("with_events", [True, False])
def test_six_position_recovers_bias_and_scale_factor_exactly(with_events):
    t, f, w, events = _six_position_session(BIAS, SF, np.eye(3), noise=0.001)
    cal = estimate_calibration(t, f, w, events if with_events else Events.empty(), G)
    assert cal.repetitions.tolist() == [2, 2, 2]
    assert cal.bias == pytest.approx(BIAS, abs=2e-4)
    assert cal.scale_factor == pytest.approx(SF, abs=2e-5)
    assert cal.matrix == pytest.approx(np.diag(1 + SF), abs=2e-5)
    assert cal.matrix_bias == pytest.approx(BIAS, abs=2e-4)
    assert (cal.residual < 1e-3).all()
    assert ("gravity direction" in " ".join(cal.notes)) is not with_events


def test_matrix_recovers_misalignment():
    mis = np.array([[1.0, 0.01, -0.005], [0.0, 1.0, 0.02], [0.0, 0.0, 1.0]])
    t, f, w, events = _six_position_session(BIAS, SF, mis, noise=0.0)
    cal = estimate_calibration(t, f, w, events, G)
    assert cal.matrix == pytest.approx(np.diag(1 + SF) @ mis, abs=1e-9)
    assert cal.matrix_bias == pytest.approx(BIAS, abs=1e-9)
    assert cal.residual == pytest.approx(np.zeros(3), abs=1e-9)
    # applying the matrix gives back the true specific force of every hold
    corrected, kind = apply_calibration(f, cal, use_matrix=True)
    assert kind == "matrix"
    holds = interval_mask(len(f), detect_static(t, f, w))
    assert np.abs(np.linalg.norm(corrected[holds], axis=1) - G).max() < 1e-9


def test_mislabelled_hold_is_left_out_with_a_note():
    t, f, w, events = _six_position_session(BIAS, SF, np.eye(3))
    labels = events.label.copy()
    labels[0] = "y_up"  # the first hold is really x_up
    ev = Events(events.stamp_ns, events.kind, labels, events.text)
    iv = detect_static(t, f, w)
    got = label_holds(iv, ev)
    assert got.position[0] is None and "marked y_up" in got.notes[0]


def test_position_from_gravity():
    assert position_from_gravity(np.array([[9.8, 0.1, 0.2], [0, -9.7, 0.3], [5, 5, 5]])) == [
        "x_up", "y_down", None,
    ]  # fmt: skip


def test_six_position_formula_is_the_corrected_one():
    # E_up = (1 + SF) g + b, E_down = -(1 + SF) g + b  (DESIGN.md Errata)
    table = cols.STATIC_INTERVALS.table({
        cols.START_INDEX: [0, 10], cols.END_INDEX: [10, 20], cols.START_NS: [0, 10],
        cols.END_NS: [9, 19], cols.DURATION_S: [1.0, 1.0], cols.SAMPLES: [10, 10],
        cols.POSITION: ["x_up", "x_down"], cols.REPETITION: [1, 1],
        cols.MEAN[0]: [1.01 * G + 0.3, -1.01 * G + 0.3], cols.MEAN[1]: [0.0, 0.0],
        cols.MEAN[2]: [0.0, 0.0], cols.STD[0]: [0.0, 0.0], cols.STD[1]: [0.0, 0.0],
        cols.STD[2]: [0.0, 0.0],
    })  # fmt: skip
    reps = six_position(table, G)
    assert reps[cols.BIAS].to_pylist() == pytest.approx([0.3])
    assert reps[cols.SCALE_FACTOR].to_pylist() == pytest.approx([0.01])
    m, b, _ = fit_matrix(table, G)
    assert np.isnan(m).all()  # needs all six positions


def test_leveling_rotation_and_angles():
    pitch = np.radians(3.0)  # nose down by 3 deg: x reads -g sin(pitch)
    reading = G * np.array([-np.sin(pitch), 0.0, np.cos(pitch)])
    r = leveling_rotation(reading)
    assert r @ reading == pytest.approx([0, 0, G], abs=1e-12)
    assert r @ r.T == pytest.approx(np.eye(3), abs=1e-12)
    assert roll_pitch_deg(reading) == pytest.approx((0.0, 3.0))
    assert leveling_rotation([0, 0, -G]) @ [0, 0, -G] == pytest.approx([0, 0, G])
    with pytest.raises(ValueError):
        leveling_rotation([0, 0, 0])


def test_correct_per_axis_alignment_and_in_run_bias():
    rng = np.random.default_rng(3)
    n = 1200
    t = stamps(n)
    tilt = np.radians(2.0)
    a = np.where(np.arange(n) > 600, 1.0, 0.0)  # forward acceleration after 10 s
    f_vehicle = np.column_stack([a, np.zeros(n), np.full(n, G)])
    rot = np.array([[np.cos(tilt), 0, -np.sin(tilt)], [0, 1, 0], [np.sin(tilt), 0, np.cos(tilt)]])
    f_sensor = f_vehicle @ rot.T
    raw = f_sensor * (1 + SF) + BIAS
    w = rng.normal(0, 1e-3, (n, 3)) + [0.01, -0.02, 0.005]
    static = np.arange(n) < 600
    cal = Calibration(BIAS, SF)
    out = correct(t, raw, w, static, static, cal, G, align=True)
    acc = np.column_stack([out.table[c].to_numpy() for c in cols.ACC])
    assert acc == pytest.approx(f_vehicle, abs=1e-9)
    assert out.in_run_bias[:2] == pytest.approx([0, 0], abs=1e-12)
    assert out.gyro_bias == pytest.approx([0.01, -0.02, 0.005], abs=2e-4)
    # without alignment the static x offset (g sin(tilt)) is removed as in-run bias instead
    plain = correct(t, raw, w, static, static, cal, G, align=False)
    assert plain.in_run_bias[0] == pytest.approx(-G * np.sin(tilt), rel=1e-9)
    assert plain.table[cols.ACC[0]].to_numpy()[700] == pytest.approx(np.cos(tilt), abs=1e-9)


def test_integrate_paper_constant_acceleration_is_exact():
    n = 601
    t = stamps(n)
    ts = (t - t[0]) / 1e9
    out = integrate(t, np.full(n, 0.5), np.zeros(n, bool), "paper")
    assert out[cols.VELOCITY].to_numpy() == pytest.approx(0.5 * ts, abs=1e-12)
    assert out[cols.DISTANCE].to_numpy() == pytest.approx(0.25 * ts**2, abs=1e-9)


def test_zupt_removes_a_constant_bias_exactly():
    # rest 10 s, accelerate 1 m/s^2 for 10 s, decelerate for 10 s, rest 10 s; bias 0.05 m/s^2
    t = stamps(int(40 * RATE) + 1)
    ts = (t - t[0]) / 1e9
    a = np.where((ts >= 10) & (ts < 20), 1.0, 0.0) - np.where((ts >= 20) & (ts < 30), 1.0, 0.0)
    static = (ts < 10) | (ts >= 30)
    truth = integrate(t, a, static, "paper")
    biased = a + 0.05
    zupt = integrate(t, biased, static, "zupt")
    paper = integrate(t, biased, static, "paper")
    true_distance = truth[cols.DISTANCE].to_numpy()[-1]
    assert true_distance == pytest.approx(100.0, abs=0.1)
    assert zupt[cols.DISTANCE].to_numpy()[-1] == pytest.approx(true_distance, abs=1e-6)
    assert abs(paper[cols.DISTANCE].to_numpy()[-1] - true_distance) > 30  # 0.05 * 40^2 / 2
    assert not zupt[cols.VELOCITY].to_numpy()[static].any()
    with pytest.raises(ValueError):
        integrate(t, a, static, "magic")


def test_compare_interpolates_and_reports_the_odometer_span():
    n = 601
    t = stamps(n)
    ts = (t - t[0]) / 1e9
    v = np.full(n, 10.0)
    s = 10.0 * ts
    speed = {topics.SPEEDOMETER: SpeedReadings(t[[30, 300]] + 5_000_000, [11.0, 9.0], 0.28, "op")}
    odo = {topics.ODOMETER: DistanceReadings([t[60], t[600], t[600] + 10**10],
                                             [1000.0, 1100.0, 1200.0], 100.0, "op")}  # fmt: skip
    table = compare(t, v, s, speed, odo)
    assert table.num_rows == 5
    assert table[cols.ERROR].to_pylist()[:2] == pytest.approx([-1.0, 1.0])
    est = table[cols.ESTIMATE].to_pylist()
    assert est[2:4] == pytest.approx([0.0, 90.0]) and est[4] is None  # outside the IMU span
    fig = figures(table, v, s)
    assert fig.rmse[topics.SPEEDOMETER] == pytest.approx(1.0)
    assert fig.odometer_delta == pytest.approx(100.0) and fig.odometer_resolution == 100.0
    assert fig.distance_over_odometer == pytest.approx(90.0)
    assert fig.distance_error_percent == pytest.approx(-10.0)


def test_calibration_round_trips_through_json_and_parquet(tmp_path):
    t, f, w, events = _six_position_session(BIAS, SF, np.eye(3), noise=0.01)
    cal = estimate_calibration(t, f, w, events, G, source="cal.mcap")
    for name in ("cal.json", "cal.parquet"):
        cal.save(tmp_path / name)
        back = Calibration.load_file(tmp_path / name)
        assert back.bias == pytest.approx(cal.bias) and back.matrix == pytest.approx(cal.matrix)
        assert back.scale_factor_deviation == pytest.approx(cal.scale_factor_deviation)
        assert back.gravity == cal.gravity and back.source == "cal.mcap"
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind
