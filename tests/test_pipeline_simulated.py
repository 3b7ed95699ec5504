"""The pipeline against simulated truth: the calibration sample, the paper drives, held-out drives.

Every tolerance is derived from the simulated sensor's error budget (its white noise, its bias
random walk, the sample counts) and stated where it is used; no expected number comes from the
code under test.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imulog.pipeline import columns as cols
from imulog.pipeline.drive import process_drive
from imulog.pipeline.estimate import calibrate_session
from imulog.pipeline.params import Params, StaticParams
from imulog.recorder.simulation import (
    PAPER_DRIVES,
    CalibrationOptions,
    DriveOptions,
    SensorParameters,
    paper_drive_name,
    read_truth,
    simulate_calibration,
    simulate_drive,
)
from imulog.recorder.simulation.sensor_model import TABLE1_BIAS, TABLE1_BIAS_DEVIATION
from imulog.schemas.events import POSITIONS
from imulog.schemas.reader import read_session
from tests.conftest import SAMPLES

WINDOW_S = StaticParams().window_s


def _runs(flag: np.ndarray) -> list[tuple[int, int]]:
    padded = np.concatenate(([False], flag, [False])).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


def _hold_truth(truth, reps: int) -> dict[tuple[str, int], tuple[np.ndarray, int]]:
    """Mean true bias (3,) over each hold and its length, keyed by (position, repetition); holds
    are the truth's runs of not-moving samples, in the simulator's position order."""
    still = ~truth["moving"].to_numpy(zero_copy_only=False)
    holds = _runs(still)
    assert len(holds) == reps * len(POSITIONS)
    bias = np.column_stack([truth[f"bias_{a}"].to_numpy() for a in "xyz"])
    out = {}
    for k, (a, b) in enumerate(holds):
        out[(POSITIONS[k % 6], k // 6 + 1)] = (bias[a:b].mean(axis=0), b - a)
    return out


def _expected(holds, reps: int, g: float, sigma: float, rate: float, matrix: np.ndarray):
    """True values and standard errors of the estimator.

    For axis i and repetition r, E_up = K_ii g + b_up + e_up and E_down = -K_ii g + b_down + e_down,
    where b_up, b_down are the true (drifting) biases averaged over each hold and e the mean of
    n white-noise samples of standard deviation sigma (Var sigma^2 / n). Hence, with R repetitions,

      bias = mean_r (E_up + E_down)/2          truth mean_r (b_up + b_down)/2
                                               SE^2 = sum_r sigma^2 (1/n_up + 1/n_down) / 4 / R^2
      K_ij = mean_r (E_i(j_up) - E_i(j_down)) / (2 g)
                                               truth K_ij + mean_r (b_i(j_up) - b_i(j_down)) / (2 g)
                                               SE^2 = sum_r sigma^2 (1/n_up + 1/n_down) / (4 g^2) / R^2

    n is the samples the estimator averages: each hold less about one detector window at its ends,
    so n >= (hold length - window) and we use that lower bound (a slightly larger SE).
    """
    bias, bias_se = np.zeros(3), np.zeros(3)
    k_true, k_se = matrix.copy(), np.zeros((3, 3))
    for j, axis in enumerate("xyz"):
        for r in range(1, reps + 1):
            b_up, n_up = holds[(f"{axis}_up", r)]
            b_down, n_down = holds[(f"{axis}_down", r)]
            inv = 1 / (n_up - WINDOW_S * rate) + 1 / (n_down - WINDOW_S * rate)
            bias[j] += (b_up[j] + b_down[j]) / 2 / reps
            bias_se[j] += sigma**2 * inv / 4 / reps**2
            k_true[:, j] += (b_up - b_down) / (2 * g) / reps
            k_se[:, j] += sigma**2 * inv / (4 * g**2) / reps**2
    return bias, np.sqrt(bias_se), k_true, np.sqrt(k_se)


def test_calibration_sample_within_three_standard_errors():
    session = read_session(SAMPLES / "calibration.mcap")
    truth, meta = read_truth(SAMPLES / "calibration.mcap")
    reps = meta["scenario"]["repetitions"]
    cal = calibrate_session(session)
    assert cal.repetitions.tolist() == [reps] * 3
    assert cal.gravity == pytest.approx(meta["gravity"], abs=1e-9)
    k = np.asarray(meta["sensor"]["scale_misalignment_matrix"])
    bias, bias_se, k_true, k_se = _expected(
        _hold_truth(truth, reps),
        reps,
        meta["gravity"],
        meta["accel_noise_std_per_sample"],
        meta["rate_hz"],
        k,
    )
    sf_true = np.diag(k_true) - 1
    assert np.all(np.abs(cal.bias - bias) < 3 * bias_se), (cal.bias - bias) / bias_se
    assert np.all(np.abs(cal.scale_factor - sf_true) < 3 * np.diag(k_se)), (
        cal.scale_factor - sf_true
    ) / np.diag(k_se)
    assert np.all(np.abs(cal.matrix - k_true) < 3 * k_se), (cal.matrix - k_true) / k_se
    assert np.all(np.abs(cal.matrix_bias - bias) < 3 * bias_se)
    # and against the published Table 1: the simulated day's turn-on offset has Table 1's
    # deviation, and the bias walks (2e-5 m/s^2/sqrt(s)) over the ~40 min session
    walk = meta["sensor"]["bias_random_walk"] * np.sqrt(session.duration_s)
    tol = 4 * np.hypot(TABLE1_BIAS_DEVIATION, walk)
    assert np.all(np.abs(cal.bias - np.array(TABLE1_BIAS)) < tol)


def test_misalignment_terms_recovered():
    mis = [[1.0, 0.012, -0.008], [0.004, 1.0, 0.015], [-0.01, 0.006, 1.0]]
    opts = CalibrationOptions(
        seed=7,
        repetitions=2,
        hold_s=15.0,
        rotation_s=3.0,
        sensor=SensorParameters(misalignment=mis),
    )
    sim = simulate_calibration(opts)
    meta = _meta(sim.truth)
    cal = calibrate_session(sim.session)
    k = np.asarray(meta["sensor"]["scale_misalignment_matrix"])
    bias, bias_se, k_true, k_se = _expected(
        _hold_truth(sim.truth, 2),
        2,
        meta["gravity"],
        meta["accel_noise_std_per_sample"],
        meta["rate_hz"],
        k,
    )
    assert np.all(np.abs(cal.matrix - k_true) < 3 * k_se), (cal.matrix - k_true) / k_se
    assert np.all(np.abs(cal.matrix_bias - bias) < 3 * bias_se)
    # the per-axis model cannot see the cross-axis terms; the full model's residual is noise-sized
    assert cal.residual.max() < 5 * meta["accel_noise_std_per_sample"] / np.sqrt(15 * 60 / 2)


def _meta(truth) -> dict:
    import json

    return json.loads(truth.schema.metadata[b"imulog.truth"])


# ---- drives ------------------------------------------------------------------------------------
def _error_budget(truth, meta, method: str, ref_samples: int) -> float:
    """4-sigma distance error (m) of the estimate from the simulated error sources, plus the
    deterministic projection of a constant grade (alignment levels the sensor, so the distance
    integrated is the horizontal one, ``D cos(grade)``).

    - white noise sigma per sample: velocity random walk q = sigma / sqrt(rate) (m/s/sqrt(s));
      over a movement of T s the distance error has variance q^2 T^3 / 3 (plain integral), or
      q^2 T^3 / 12 when zero velocity is known at both ends (integral of a Brownian bridge);
    - bias random walk s (m/s^2/sqrt(s)): variance at most s^2 T^5 / 20 (double integral of a
      random walk);
    - paper only: the in-run bias is the mean of ref_samples samples (SE sigma / sqrt(N)), and a
      bias error db integrates to db T^2 / 2 over the T s after the reference interval.
    """
    sigma, rate = meta["accel_noise_std_per_sample"], meta["rate_hz"]
    q, walk = sigma / np.sqrt(rate), meta["sensor"]["bias_random_walk"]
    moving = truth["moving"].to_numpy(zero_copy_only=False)
    t = (truth["stamp_ns"].to_numpy() - truth["stamp_ns"][0].as_py()) / 1e9
    if method == "zupt":
        legs = [t[b - 1] - t[a] for a, b in _runs(moving)]
        var = sum(q**2 * T**3 / 12 + walk**2 * T**5 / 20 for T in legs)
    else:
        T = t[-1] - ref_samples / rate
        var = q**2 * T**3 / 3 + walk**2 * T**5 / 20 + (sigma / np.sqrt(ref_samples) * T**2 / 2) ** 2
    distance = truth["distance"].to_numpy()[-1]
    grade = np.radians(abs(meta["scenario"].get("grade_deg", 0.0)))
    return distance * (1 - np.cos(grade)) + 4 * np.sqrt(var)


@pytest.fixture(scope="module")
def sample_calibration():
    return calibrate_session(read_session(SAMPLES / "calibration.mcap"))


@pytest.mark.parametrize("method", ["paper", "zupt"])
@pytest.mark.parametrize(("speed", "odometer"), PAPER_DRIVES)
def test_paper_drives_distance_against_truth(sample_calibration, speed, odometer, method):
    path = SAMPLES / f"{paper_drive_name(speed)}.mcap"
    truth, meta = read_truth(path)
    out = process_drive(read_session(path), sample_calibration, Params(method=method))
    true_distance = truth["distance"].to_numpy()[-1]
    assert true_distance == pytest.approx(odometer, abs=1e-6)
    error = out.summary[cols.DISTANCE] - true_distance
    ref = int(out.tables[cols.CORRECTED.name][cols.STATIC].to_numpy(zero_copy_only=False)[:].sum())
    assert abs(error) < _error_budget(truth, meta, method, ref // 2)
    if method == "zupt":
        assert abs(error) < 0.005 * true_distance  # the aim: within 0.5 %


HELD_OUT = [
    dict(seed=101, tilt_deg=3.0, roll_deg=-2.0),
    dict(seed=102, grade_deg=2.0),
    dict(seed=103, stops=2),
    dict(seed=104, speed_kmh=60.0, distance_m=900.0, grade_deg=-1.5, tilt_deg=-2.0, stops=1),
]


@pytest.mark.parametrize("method", ["paper", "zupt"])
@pytest.mark.parametrize(
    "options", HELD_OUT, ids=lambda o: "-".join(f"{k}={v}" for k, v in o.items())
)
def test_held_out_drives_within_error_budget(sample_calibration, options, method):
    opts = dataclasses.replace(DriveOptions(day=3, static_s=30.0, end_static_s=15.0), **options)
    sim = simulate_drive(opts)
    meta = _meta(sim.truth)
    out = process_drive(sim.session, sample_calibration, Params(method=method))
    true_distance = sim.truth["distance"].to_numpy()[-1]
    error = out.summary[cols.DISTANCE] - true_distance
    # the reference interval is the first rest: at least static_s less one detector window
    ref = int((opts.static_s - WINDOW_S) * opts.rate_hz)
    budget = _error_budget(sim.truth, meta, method, ref)
    assert abs(error) < budget, (error, budget)
    if method == "zupt":
        assert out.summary[cols.STATIC_COUNT] == opts.stops + 2  # start, stops, end


def test_static_detector_alone_finds_the_true_rest(sample_calibration):
    """Without the phase marks, the detector still finds every rest and never a moving sample
    (the true ``moving`` flag), losing at most about one window at each end of each rest."""
    sim = simulate_drive(DriveOptions(seed=105, day=2, static_s=30.0, stops=1))
    out = process_drive(sim.session, sample_calibration, Params(use_events=False))
    static = out.tables[cols.CORRECTED.name][cols.STATIC].to_numpy(zero_copy_only=False)
    moving = sim.truth["moving"].to_numpy(zero_copy_only=False)
    assert not (static & moving).any()
    rests = _runs(~moving)
    assert out.summary[cols.STATIC_COUNT] == len(rests) == 3
    missed = int((~static & ~moving).sum())
    assert missed <= len(rests) * 2 * WINDOW_S * sim.session.metadata.rate_hz


def test_no_calibration_falls_back_to_in_run_bias_and_says_so():
    sim = simulate_drive(DriveOptions(seed=106, day=2, static_s=30.0))
    out = process_drive(sim.session, None, Params())
    assert out.summary[cols.CALIBRATION_SOURCE] == "in-run"
    assert any("in-run bias" in n for n in out.notes)
    # without the scale factor correction the distance is off by about -SF_x (0.43 %) at most
    true_distance = sim.truth["distance"].to_numpy()[-1]
    sf_x = abs(_meta(sim.truth)["sensor"]["scale_factor"][0])
    assert abs(out.summary[cols.DISTANCE] / true_distance - 1) < sf_x + 0.003
