"""Noise characterisation (issue 15): the Allan deviation against allantools itself, the fitted
noise terms against simulated static sessions of known noise, and the noise model file.

Truth is the simulator's: its sensor model draws white noise of a known density and a bias
random walk of a known coefficient (stepping at every sample), and
:func:`~imulog.recorder.simulation.static_session.expected_allan_deviation` gives the Allan curve
of that process exactly (white ``N^2/tau``, random walk ``q (2m^2 + 1) / (6m)``, flicker from its
spectrum). None of these numbers comes from the code under test.
"""

from __future__ import annotations

import json
import math

import allantools
import numpy as np
import pytest

from imulog.pipeline import noise as nz
from imulog.pipeline.noise_model import NoiseModel, NoiseModelError
from imulog.recorder.simulation import sensor_model as sm
from imulog.recorder.simulation.static_session import (
    StaticOptions,
    expected_allan_deviation,
    simulate_static,
    with_sensor,
)

RATE = 100.0
HOURS = 2.0
#: Known noise of the simulated sensor: white noise densities (the simulator's defaults) and bias
#: random walks strong enough that the +1/2 slope spans seven octaves of a two-hour record (the
#: white and random-walk lines cross at tau = sqrt(3) N / K = 15 s).
ACC_N, ACC_K = 2.6e-3, 3.0e-4  # m/s^2/sqrt(Hz), m/s^2/sqrt(s)
GYRO_N, GYRO_K = 3.873e-4, 4.5e-5  # rad/s/sqrt(Hz), rad/s/sqrt(s)
SEEDS = (0, 1, 2)


def _options(seed: int, hours: float = HOURS) -> StaticOptions:
    return with_sensor(
        StaticOptions(static_s=hours * 3600.0, rate_hz=RATE, seed=seed),
        noise_density=ACC_N,
        bias_random_walk=ACC_K,
        gyro_noise_density=GYRO_N,
        gyro_bias_random_walk=GYRO_K,
        bias_instability=0.0,
        gyro_bias_instability=0.0,
        bias_random_walk_step_s=0.0,
    )


@pytest.fixture(scope="module")
def characterised() -> list[tuple[StaticOptions, nz.Characterisation]]:
    """Three two-hour static sessions at 100 Hz (720,000 samples each), characterised."""
    out = []
    for seed in SEEDS:
        opts = _options(seed)
        imu = simulate_static(opts).session.imu
        out.append((opts, nz.characterise(imu.specific_force, imu.angular_rate, RATE)))
    return out


def _truth(name: str) -> tuple[float, float]:
    return (ACC_N, ACC_K) if name in nz.ACCEL_AXES else (GYRO_N, GYRO_K)


def test_white_noise_within_5_percent(characterised) -> None:
    """VRW / ARW, the -1/2 line read at 1 s. Its points have 10^3-10^5 degrees of freedom, so the
    statistical error is below 0.5 % (over 60 simulated axes the largest error was 0.19 %); 5 % is
    the issue's requirement."""
    for _opts, result in characterised:
        for name in nz.AXES:
            white = result.terms[name].white
            assert white.value == pytest.approx(_truth(name)[0], rel=0.05), name
            assert white.tau == 1.0 and white.points >= 5


def test_random_walk_within_25_percent(characterised) -> None:
    """The rate random walk, the +1/2 line read at 3 s. It rests on the last octaves of the
    record, with few degrees of freedom: over 60 simulated axes (ten seeds) its error scattered
    by 8 % (1 sd, mean -0.4 %), the largest 22 %; 25 % is the issue's requirement, 3 sd."""
    for _opts, result in characterised:
        for name in nz.AXES:
            walk = result.terms[name].random_walk
            assert walk.value == pytest.approx(_truth(name)[1], rel=0.25), name
            assert walk.tau == 3.0 and walk.points >= 4


def test_theory_curve_inside_the_confidence_intervals(characterised) -> None:
    """The simulated process's exact Allan curve lies inside the 95 % intervals at >= 90 % of the
    points. The points of one curve are correlated (overlapping averages), so one axis can fall
    to 80 %; pooled over 18 curves (342 points) the fraction is 0.95 +- 0.02, and it was 0.949
    over 60 curves."""
    inside = []
    for opts, result in characterised:
        for name in nz.AXES:
            curve = result.curves[name]
            assert curve.confidence == 0.95
            sensor = "accelerometer" if name in nz.ACCEL_AXES else "gyroscope"
            theory = expected_allan_deviation(curve.tau, opts)[sensor]
            inside.append((theory >= curve.sigma_lo) & (theory <= curve.sigma_hi))
    fraction = float(np.mean(np.concatenate(inside)))
    assert fraction >= 0.90, fraction


def test_theory_formula_against_its_definition() -> None:
    """IEEE 952 Annex C: each term alone, at the tau where it is read."""
    assert nz.theory_deviation(np.array([1.0]), white=2e-3)[0] == pytest.approx(2e-3)
    assert nz.theory_deviation(np.array([7.0]), bias_instability=1e-3)[0] == pytest.approx(
        0.6643e-3, rel=1e-4
    )
    assert nz.theory_deviation(np.array([3.0]), random_walk=5e-5)[0] == pytest.approx(5e-5)


# ---- allantools itself ---------------------------------------------------------------------------
def _arrays() -> list[tuple[np.ndarray, float]]:
    rng = np.random.default_rng(11)
    white = rng.standard_normal(50_001) * 0.02 + 9.81
    walk = np.cumsum(rng.standard_normal(12_345)) * 1e-4 + rng.standard_normal(12_345) * 1e-3
    flicker = sm.flicker_noise(rng, 8_192, 1e-3, 198.6)[:, 0] + 0.5
    return [(white, 100.0), (walk, 60.0), (flicker, 198.6)]


@pytest.mark.parametrize("case", range(3))
def test_sigma_equals_allantools_oadev(case: int) -> None:
    """Our wrapping of ``allantools.oadev`` (rate samples as frequency data, octave tau): the
    same sigma at the same tau, to 1e-9 relative, and the same number of terms."""
    y, rate = _arrays()[case]
    curve = nz.allan_deviation(y, rate)
    taus, dev, _err, ns = allantools.oadev(y, rate=rate, data_type="freq", taus="octave")
    np.testing.assert_allclose(curve.tau, taus, rtol=1e-12)
    np.testing.assert_allclose(curve.sigma, dev, rtol=1e-9)
    np.testing.assert_array_equal(curve.terms, ns)


def test_pooled_records_are_the_terms_of_each() -> None:
    """Several records: sigma^2 = sum n_h sigma_h^2 / sum n_h, with allantools on each record."""
    rng = np.random.default_rng(3)
    records = [
        rng.standard_normal(n) * 0.01 + offset
        for n, offset in ((3000, 9.8), (2000, -9.8), (1500, 0.0))
    ]
    curve = nz.allan_deviation(records, 60.0)
    for i, tau in enumerate(curve.tau):
        num = den = 0.0
        for r in records:
            if round(tau * 60.0) <= (len(r) - 1) // 2:
                _t, dev, _e, ns = allantools.oadev(r, rate=60.0, data_type="freq", taus=[tau])
                num += ns[0] * dev[0] ** 2
                den += ns[0]
        assert curve.sigma[i] == pytest.approx(math.sqrt(num / den), rel=1e-9)
        assert curve.terms[i] == den


def test_confidence_interval_is_allantools_for_the_noise_type() -> None:
    """sigma_lo / sigma_hi are ``allantools.confidence_interval`` with Greenhall's EDF
    (``allantools.edf_greenhall``, overlapping, d = 2) for the noise type of each tau."""
    y, rate = _arrays()[1]
    curve = nz.allan_deviation(y, rate, confidence=0.9)
    for i, tau in enumerate(curve.tau):
        m = int(round(tau * rate))
        edf = allantools.edf_greenhall(
            alpha=int(curve.alpha[i]), d=2, m=m, N=len(y) + 1, overlapping=True, modified=False
        )
        lo, hi = allantools.confidence_interval(curve.sigma[i], edf, 0.9)
        assert curve.edf[i] == pytest.approx(edf, rel=1e-12)
        assert (curve.sigma_lo[i], curve.sigma_hi[i]) == pytest.approx((lo, hi), rel=1e-12)


@pytest.mark.parametrize("kind", ["white", "flicker", "walk"])
def test_noise_id_equals_allantools(kind: str) -> None:
    """The vectorised lag-1 noise identification gives allantools' ``autocorr_noise_id``
    (frequency data, d_max = 1) noise type, and the right one for the simulated noise."""
    rng = np.random.default_rng(5)
    n = 4096
    y = {
        "white": rng.standard_normal(n),
        "flicker": sm.flicker_noise(rng, n, 1.0, 1.0)[:, 0],
        "walk": np.cumsum(rng.standard_normal(n)),
    }[kind]
    expected = {"white": 0, "flicker": -1, "walk": -2}[kind]
    for m in (1, 2, 4, 8):
        ours = nz.acf_noise_id(y, m)
        theirs = allantools.autocorr_noise_id(y, m, data_type="freq", dmin=0, dmax=1)[0]
        assert ours == theirs, (kind, m)
    assert nz.acf_noise_id(y, 1) == expected


# ---- bias instability and short records ----------------------------------------------------------
def test_flicker_floor_gives_the_bias_instability() -> None:
    """White noise plus a flicker bias (two hours): B = minimum / 0.664 near the simulated B,
    and the simulator's exact curve inside the intervals. The floor is read over its
    well-measured points (20+ degrees of freedom), whose sigma is known to +-16 % or better:
    over twenty seeds B came out 5 % high on average (12 % sd), between -18 % and +25 %, and
    one of the twenty did not establish its minimum; the tolerance is 30 %."""
    rng = np.random.default_rng(21)
    n, b = int(HOURS * 3600 * RATE), 1e-3
    y = sm.white_noise(rng, n, ACC_N, RATE)[:, 0] + sm.flicker_noise(rng, n, b, RATE)[:, 0]
    curve = nz.allan_deviation(y, RATE)
    terms = nz.fit_terms(curve, "m/s^2")
    assert terms.bias_instability.value == pytest.approx(b, rel=0.30)
    assert 5.0 < terms.bias_instability.tau < 2000.0
    assert math.isnan(terms.random_walk.value)  # no random walk simulated, none found
    assert terms.white.value == pytest.approx(ACC_N, rel=0.05)
    theory = np.sqrt(ACC_N**2 / curve.tau + sm.flicker_allan_variance(curve.tau, n, b, RATE))
    assert np.mean((theory >= curve.sigma_lo) & (theory <= curve.sigma_hi)) >= 0.85


def test_a_short_record_says_what_it_cannot_fit() -> None:
    """Fifty seconds of white noise (the length of the IMU-TK rest): white noise is there, the
    curve never leaves the white line, so neither bias instability nor random walk is known,
    and the notes say why, naming the record length."""
    rng = np.random.default_rng(8)
    y = rng.standard_normal(5000) * ACC_N * math.sqrt(RATE)
    terms = nz.fit_terms(nz.allan_deviation(y, RATE), "m/s^2")
    assert terms.white.value == pytest.approx(ACC_N, rel=0.05)
    assert math.isnan(terms.bias_instability.value)
    assert terms.bias_instability.bound > 0
    assert "record 50 s" in terms.bias_instability.note
    assert "not known" in terms.bias_instability.note
    assert math.isnan(terms.random_walk.value)
    assert "record 50 s" in terms.random_walk.note and "random walk" in terms.random_walk.note


def test_bad_input_raises_value_error() -> None:
    with pytest.raises(ValueError, match="3 samples"):
        nz.allan_deviation(np.zeros(2), 100.0)
    with pytest.raises(ValueError, match="finite"):
        nz.allan_deviation(np.array([0.0, np.nan, 1.0, 2.0]), 100.0)
    with pytest.raises(ValueError, match="rate"):
        nz.allan_deviation(np.zeros(10), 0.0)


# ---- the model -----------------------------------------------------------------------------------
def test_model_is_the_largest_axis() -> None:
    def axis(n: float, k: float) -> nz.AxisTerms:
        return nz.AxisTerms(nz.Term(n), nz.Term(), nz.Term(k))

    terms = {
        "acc_x": axis(1.0, math.nan),
        "acc_y": axis(3.0, 2.0),
        "acc_z": axis(2.0, 5.0),
        "gyro_x": axis(0.1, math.nan),
        "gyro_y": axis(0.3, math.nan),
        "gyro_z": axis(0.2, math.nan),
    }
    model = nz.reduce_axes(terms, "here")
    assert model.accelerometer_noise_density == 3.0
    assert model.accelerometer_random_walk == 5.0
    assert model.gyroscope_noise_density == pytest.approx(0.3)
    assert math.isnan(model.gyroscope_random_walk) and math.isnan(model.gyroscope_bias_instability)
    assert model.source == "here"


def test_model_json_round_trip_in_kalibr_keys(tmp_path) -> None:
    model = NoiseModel(
        accelerometer_noise_density=2.6e-3,
        gyroscope_noise_density=3.9e-4,
        gyroscope_random_walk=4.5e-5,
        source="bench",
    )
    path = tmp_path / "noise.json"
    path.write_text(model.to_json())
    data = json.loads(path.read_text())
    kalibr = (
        "accelerometer_noise_density",
        "accelerometer_random_walk",
        "gyroscope_noise_density",
        "gyroscope_random_walk",
    )
    for key in kalibr:  # Kalibr's imu.yaml keys
        assert key in data
    assert data["accelerometer_random_walk"] is None  # unknown: null, not NaN
    loaded = NoiseModel.load(path)
    assert loaded.accelerometer_noise_density == 2.6e-3
    assert loaded.gyroscope_random_walk == 4.5e-5
    assert math.isnan(loaded.accelerometer_random_walk)
    assert loaded.source == str(path)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("not json", "is not JSON"),
        ("[1, 2]", "not a JSON object"),
        ('{"format": "x"}', "holds none of the noise figures"),
        ('{"gyroscope_noise_density": -1}', "non-negative number"),
        ('{"gyroscope_noise_density": "big"}', "non-negative number"),
    ],
)
def test_bad_model_files_name_the_file(tmp_path, content: str, match: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(NoiseModelError, match=match) as err:
        NoiseModel.load(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(NoiseModelError, match="is a folder"):
        NoiseModel.load(tmp_path)
