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
from imulog.pipeline.params import StaticParams
from imulog.pipeline.static import (
    detect_static,
    interval_mask,
    long_runs,
    phase_mask,
    reference_rest_mask,
    runs,
    static_mask,
)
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
    # GRS80 normal gravity at the equator (9.7803267715) and the pole (9.8321863685), and the
    # free-air gradient 0.3086 mGal/m: 1000 m up is 3.086e-3 m/s^2 less
    assert site_gravity(0.0, 0.0)[0] == pytest.approx(9.7803267715, abs=1e-6)
    assert site_gravity(90.0, 0.0)[0] == pytest.approx(9.8321863685, abs=1e-6)
    assert site_gravity(45.0, 1000.0)[0] == pytest.approx(9.806199 - 3.086e-3, abs=2e-6)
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


def _square_wave(n: int, amplitude: np.ndarray) -> np.ndarray:
    """(n, 3): +a, -a, +a, ... on x, its amplitude per sample ``amplitude`` (n,). Over any even
    number of samples of one amplitude its mean is 0 and its variance exactly a^2: the moving
    variance of the static detector is known in closed form."""
    return np.outer(np.where(np.arange(n) % 2 == 0, 1.0, -1.0) * amplitude, [1.0, 0.0, 0.0])


def _segments(parts: list[tuple[float, float]]) -> tuple[np.ndarray, ...]:
    """Stamps, specific force and angular rate of consecutive segments ``(seconds, amplitude)``
    of :func:`_square_wave` (accelerometer amplitude in m/s^2, the gyro's a tenth of it in
    rad/s), on top of gravity; and the sample index where each segment starts."""
    lengths = [int(round(s * RATE)) for s, _ in parts]
    amplitude = np.concatenate([np.full(k, a) for k, (_, a) in zip(lengths, parts, strict=True)])
    n = len(amplitude)
    f = _square_wave(n, amplitude) + [0.0, 0.0, G]
    w = _square_wave(n, amplitude / 10)
    return stamps(n), f, w, np.cumsum([0, *lengths])


WINDOW = int(StaticParams().window_s * RATE)  # 120 samples: a sample is at rest when the whole
# centred window around it is; a rest of k samples gives a static run of k - WINDOW + 1 samples


def test_static_detector_drops_a_short_rest_and_keeps_a_longer_one():
    """Rests of 4 s and 7 s between movements: their static runs are 4 - 2 and 7 - 2 s long (the
    2 s window), so the first is shorter than min_duration_s (3 s) and dropped, the second kept."""
    assert StaticParams().min_duration_s == 3.0 and StaticParams().window_s == 2.0
    t, f, w, edge = _segments(
        [(20, 0.01), (10, 1.0), (4, 0.01), (10, 1.0), (7, 0.01), (10, 1.0), (20, 0.01)]
    )
    iv = detect_static(t, f, w)
    start, end = iv[cols.START_INDEX].to_numpy(), iv[cols.END_INDEX].to_numpy()
    half = WINDOW // 2
    # the first and last rests reach the ends (the window is padded with the end values there)
    assert start.tolist() == [0, edge[4] + half, edge[6] + half]
    assert end.tolist() == [edge[1] - half + 1, edge[5] - half + 1, len(t)]
    assert iv[cols.DURATION_S].to_numpy()[1] == pytest.approx(5.0, abs=1.5 / RATE)
    # with a shorter minimum the 4 s rest's 2 s run is kept too
    iv2 = detect_static(t, f, w, StaticParams(min_duration_s=1.5))
    assert iv2[cols.START_INDEX].to_numpy().tolist() == [
        0,
        edge[2] + half,
        edge[4] + half,
        edge[6] + half,
    ]


def test_long_runs_keeps_runs_of_at_least_min_duration():
    mask = np.zeros(1000, dtype=bool)
    mask[10 : 10 + 175] = True  # 175 samples: 174 intervals of 1/60 s = 2.9 s
    mask[300 : 300 + 181] = True  # 3.0 s exactly
    mask[600 : 600 + 187] = True  # 3.1 s
    start, end = long_runs(stamps(1000), mask, 3.0)
    assert start.tolist() == [300, 600] and end.tolist() == [481, 787]
    assert long_runs(stamps(1000), mask, 0.0)[0].tolist() == [10, 300, 600]


def test_static_threshold_is_factor_times_the_noise_floor():
    """The threshold is ``factor`` (2) times the session's 5 % quantile of the moving variance,
    which here is the rest's a^2 exactly (rests fill more than 5 % of the time). A movement whose
    variance is 3 a^2 (1.5 times the threshold) is not rest; one of 1.5 a^2 (below it) is."""
    a = 0.01
    t, f, w, edge = _segments(
        [(20, a), (20, a * np.sqrt(3)), (20, a), (20, a * np.sqrt(1.5)), (20, a)]
    )
    mask = static_mask(f, w, RATE)
    half = WINDOW // 2
    inner = lambda k: slice(edge[k] + half, edge[k + 1] - half)  # noqa: E731
    assert not mask[inner(1)].any()
    assert mask[inner(3)].all()
    assert mask[inner(0)].all() and mask[inner(2)].all() and mask[inner(4)].all()
    # a factor of 1.4 rules out the 1.5 a^2 movement as well, one of 3.5 lets the 3 a^2 one in
    assert not static_mask(f, w, RATE, StaticParams(factor=1.4))[inner(3)].any()
    assert static_mask(f, w, RATE, StaticParams(factor=3.5))[inner(1)].all()


def test_static_floor_is_a_low_quantile_so_a_mostly_moving_drive_keeps_its_rests():
    """Rests fill 20 % of this drive: the 5 % quantile of the moving variance is still the
    rests' a^2 (the median would be the movement's, and everything would pass as rest)."""
    t, f, w, edge = _segments([(6, 0.01), (48, 1.0), (6, 0.01)])
    mask = static_mask(f, w, RATE)
    half = WINDOW // 2
    assert mask[: edge[1] - half].all() and mask[edge[2] + half :].all()
    assert not mask[edge[1] + half : edge[2] - half].any()


def test_static_detector_honours_allowed():
    t, f, w = _rest_move_rest(np.random.default_rng(2))
    allowed = np.ones(len(t), dtype=bool)
    allowed[int(45 * RATE) :] = False
    iv = detect_static(t, f, w, allowed=allowed)
    assert iv.num_rows == 2
    assert iv[cols.END_INDEX].to_numpy()[-1] == int(45 * RATE)


def test_reference_rest_mask_uses_the_coarser_of_threshold_and_resolution():
    """A speedometer read in 5 km/h steps (1.39 m/s): a reading of one step cannot tell a car
    creeping from one at rest, so it does not rule rest out; two steps do. A GPS speed of 0.1
    m/s resolution rules rest out above max_rest_speed (0.5 m/s). Readings come in pairs 1 s
    apart (two must say the car moves): a pair speaks from its second reading for as long as
    both are within 3 s (issue 13, item 5: a reading counts from its own stamp)."""
    t = stamps(int(60 * RATE))
    first = np.array([0, 1200, 2400])  # pairs 20 s apart
    marks = t[np.sort(np.concatenate([first, first + int(RATE)]))]
    step = 5 / 3.6

    def said(k):  # from the pair's second reading while its first is within 3 s
        return (t >= marks[2 * k + 1]) & (t - marks[2 * k] <= 3e9)

    def near(k):  # anywhere around the pair
        return (t >= marks[2 * k] - 3e9) & (t <= marks[2 * k + 1] + 3e9)

    coarse = reference_rest_mask(t, marks, np.repeat([0.0, step, 2 * step], 2), step)
    assert coarse[near(0)].all() and coarse[near(1)].all() and not coarse[said(2)].any()
    assert coarse[near(2) & ~said(2)].all()  # before the pair says it twice: rest allowed
    assert coarse[~(near(0) | near(1) | near(2))].all()  # nothing known: rest allowed
    fine = reference_rest_mask(t, marks, np.repeat([0.0, 0.6, 0.4], 2), 0.1)
    assert fine[near(0)].all() and not fine[said(1)].any() and fine[near(2)].all()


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
        "x_up",
        "y_down",
        None,
    ]


def test_six_position_formula_is_the_corrected_one():
    # E_up = (1 + SF) g + b, E_down = -(1 + SF) g + b  (DESIGN.md Errata)
    table = cols.STATIC_INTERVALS.table(
        {
            cols.START_INDEX: [0, 10],
            cols.END_INDEX: [10, 20],
            cols.START_NS: [0, 10],
            cols.END_NS: [9, 19],
            cols.DURATION_S: [1.0, 1.0],
            cols.SAMPLES: [10, 10],
            cols.POSITION: ["x_up", "x_down"],
            cols.REPETITION: [1, 1],
            cols.MEAN[0]: [1.01 * G + 0.3, -1.01 * G + 0.3],
            cols.MEAN[1]: [0.0, 0.0],
            cols.MEAN[2]: [0.0, 0.0],
            cols.STD[0]: [0.0, 0.0],
            cols.STD[1]: [0.0, 0.0],
            cols.STD[2]: [0.0, 0.0],
        }
    )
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


def test_correct_rotates_the_gyro_into_the_vehicle_frame():
    """A sensor pitched 2 deg (about y) sees the car's yaw rate 0.1 rad/s on its own z and x
    axes: w_sensor = R_y(2 deg) w_vehicle + bias. After the levelling rotation (the inverse of
    that pitch: the static gravity reading goes back onto z) the vehicle frame's rate is the
    yaw rate on z alone, and the bias is the mean over the static interval."""
    n = 1200
    t = stamps(n)
    pitch = np.radians(2.0)
    rot = np.array(
        [[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]]
    )
    static = np.arange(n) < 600
    w_vehicle = np.where(static[:, None], 0.0, [0.0, 0.0, 0.1])
    bias = np.array([0.01, -0.02, 0.005])
    w_sensor = w_vehicle @ rot.T + bias
    f_sensor = np.tile(rot @ [0.0, 0.0, G], (n, 1))
    out = correct(t, f_sensor, w_sensor, static, static, Calibration(np.zeros(3), np.zeros(3)), G)
    rate = np.column_stack([out.table[c].to_numpy() for c in cols.RATE])
    assert out.gyro_bias == pytest.approx(bias, abs=1e-12)
    np.testing.assert_allclose(rate, w_vehicle, rtol=0, atol=1e-12)


def test_integrate_paper_constant_acceleration_is_exact():
    n = 601
    t = stamps(n)
    ts = (t - t[0]) / 1e9
    out = integrate(t, np.full(n, 0.5), np.zeros(n, bool), "paper")
    assert out[cols.VELOCITY].to_numpy() == pytest.approx(0.5 * ts, abs=1e-12)
    assert out[cols.DISTANCE].to_numpy() == pytest.approx(0.25 * ts**2, abs=1e-9)


def _rest_drive_rest() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Rest 10 s, +1 m/s^2 for 10 s, -1 m/s^2 for 10 s, rest 10 s at 60 Hz: stamps, acceleration,
    static mask, the true velocity at each sample and the distance's error bound (m).

    The trapezoid rule sees each step of the sampled acceleration as a ramp over one sample
    interval, whose integral equals that of the step moved half an interval earlier: at every
    sample the exact integral is the velocity of the steps at 10 - dt/2, 20 - dt/2, 30 - dt/2 s
    (closed form below, 0 -> 10 m/s -> 0). The distance of that velocity is 100 m; the trapezoid
    of the velocity samples is off from it only at the three kinks, by slope change * dt^2 / 8
    each, at most (1 + 2 + 1) dt^2 / 8 = 1.4e-4 m in all.
    """
    t = stamps(int(40 * RATE) + 1)
    ts = (t - t[0]) / 1e9
    a = np.where((ts >= 10) & (ts < 20), 1.0, 0.0) - np.where((ts >= 20) & (ts < 30), 1.0, 0.0)
    static = (ts < 10) | (ts >= 30)
    u = ts + 0.5 / RATE
    v_true = np.clip(u - 10, 0, 10) - np.clip(u - 20, 0, 10)
    return t, a, static, v_true, 4 / 8 / RATE**2


def test_zupt_removes_a_constant_bias_exactly():
    t, a, static, v_true, kinks = _rest_drive_rest()
    bias = 0.05  # m/s^2: a constant bias makes the raw velocity drift by bias * t
    zupt = integrate(t, a + bias, static, "zupt")
    paper = integrate(t, a + bias, static, "paper")
    clean = integrate(t, a, static, "paper")
    np.testing.assert_allclose(clean[cols.VELOCITY].to_numpy(), v_true, rtol=0, atol=1e-9)
    # the drift is linear between the two rests, so ZUPT removes it exactly: v is the truth
    np.testing.assert_allclose(zupt[cols.VELOCITY].to_numpy(), v_true, rtol=0, atol=1e-9)
    assert zupt[cols.DISTANCE].to_numpy()[-1] == pytest.approx(100.0, abs=kinks)
    # zero velocity exactly on the static samples, and only there
    zero = zupt[cols.ZERO_VELOCITY].to_numpy(zero_copy_only=False)
    np.testing.assert_array_equal(zero, static)
    assert (zupt[cols.VELOCITY].to_numpy()[static] == 0).all()
    # the paper's plain integral keeps the drift: bias * T^2 / 2 = 40 m more over the 40 s
    # (the trapezoid integrates the bias's linear velocity exactly)
    assert paper[cols.DISTANCE].to_numpy()[-1] == pytest.approx(100.0 + bias * 40**2 / 2, abs=kinks)
    assert not paper[cols.ZERO_VELOCITY].to_numpy(zero_copy_only=False).any()
    with pytest.raises(ValueError):
        integrate(t, a, static, "magic")


def test_zupt_from_a_known_initial_velocity():
    """Recording starts at 5 m/s, constant, then brakes at -1 m/s^2 to rest; bias 0.02 m/s^2.
    With the known start the drift before the first rest is spread from the first sample (c = 0
    there), so the bias is removed exactly. The sampled brake acts from 10 - dt/2 s (see
    :func:`_rest_drive_rest`), so the distance is 5 (10 - dt/2) + 5^2 / 2 = 62.458 m, less the
    trapezoid's error at the two kinks (at most 2 dt^2 / 8)."""
    t = stamps(int(30 * RATE) + 1)
    ts = (t - t[0]) / 1e9
    a = np.where((ts >= 10) & (ts < 15), -1.0, 0.0)
    static = ts >= 15
    u = ts + 0.5 / RATE
    v_true = 5.0 - np.clip(u - 10, 0, 5)
    out = integrate(t, a + 0.02, static, "zupt", initial_velocity=5.0)
    np.testing.assert_allclose(out[cols.VELOCITY].to_numpy(), v_true, rtol=0, atol=1e-9)
    assert out[cols.DISTANCE].to_numpy()[-1] == pytest.approx(
        5 * (10 - 0.5 / RATE) + 12.5, abs=2 / 8 / RATE**2
    )


def test_per_axis_calibration_by_hand():
    """f = (f_raw - b) / (1 + SF): raw x 10.098 with b 0.2, SF 0.01 is (10.098 - 0.2) / 1.01 =
    9.8; raw y -9.6 with b 0.1, SF -0.02 is -9.7 / 0.98 = -9.897959..., raw z 0.3 with b 0.3 is 0."""
    cal = Calibration(np.array([0.2, 0.1, 0.3]), np.array([0.01, -0.02, 0.005]))
    got, kind = apply_calibration(np.array([[10.098, -9.6, 0.3]]), cal)
    assert kind == "per-axis"
    np.testing.assert_allclose(got, [[9.8, -9.7 / 0.98, 0.0]], rtol=0, atol=1e-12)


def test_compare_interpolates_and_reports_the_odometer_span():
    n = 601
    t = stamps(n)
    ts = (t - t[0]) / 1e9
    v = np.full(n, 10.0)
    s = 10.0 * ts
    speed = {topics.SPEEDOMETER: SpeedReadings(t[[30, 300]] + 5_000_000, [11.0, 7.0], 0.28, "op")}
    # the first odometer reading is 5 s before the first IMU frame: the span starts at the second
    odo = {
        topics.ODOMETER: DistanceReadings(
            [t[0] - 5 * 10**9, t[60], t[600], t[600] + 10**10],
            [900.0, 1000.0, 1100.0, 1200.0],
            100.0,
            "op",
        )
    }
    table = compare(t, v, s, speed, odo)
    assert table.num_rows == 6
    assert table[cols.ERROR].to_pylist()[:2] == pytest.approx([-1.0, 3.0])
    est = table[cols.ESTIMATE].to_pylist()
    assert est[2] is None and est[5] is None  # outside the IMU span
    assert est[3:5] == pytest.approx([0.0, 90.0])
    assert table[cols.REFERENCE].to_pylist()[2:] == pytest.approx([-100.0, 0.0, 100.0, 200.0])
    assert table[cols.RESOLUTION].to_pylist() == pytest.approx([0.28, 0.28, 100, 100, 100, 100])
    fig = figures(table, v, s)
    assert fig.rmse[topics.SPEEDOMETER] == pytest.approx(np.sqrt((1**2 + 3**2) / 2))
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
