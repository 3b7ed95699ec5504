"""Noise characterisation: the overlapping Allan deviation of each sensor axis and the noise terms
of IEEE Std 952-1997 (Annex C) / IEEE Std 1554-2005 read from it.

Pure functions over arrays; no I/O (:mod:`imulog.pipeline.noise_session` reads sessions and
writes the outputs). Units: a rate signal ``y`` in its own unit ``u`` (m/s^2 for the
accelerometer, rad/s for the gyro) sampled at ``rate_hz``; averaging times ``tau`` in s; the
Allan deviation ``sigma(tau)`` in ``u``.

**Allan deviation.** ``allantools.oadev`` (NIST SP 1065 eqn (11)) of the rate samples taken as
frequency data: with the phase ``x_k = dt * sum_{i<k} (y_i - mean(y))`` and ``tau = m dt``::

    sigma^2(tau) = sum_{k=1}^{N_x - 2m} (x_{k+2m} - 2 x_{k+m} + x_k)^2 / (2 tau^2 (N_x - 2m))

at octave-spaced ``m = 1, 2, 4, ...`` up to ``(N - 1) / 2`` (``N`` rate samples, ``N_x = N + 1``
phase points; ``n = N_x - 2m`` terms). Several records of one sensor (the static holds of a
calibration) are pooled: their terms are summed, so ``sigma^2 = sum_h n_h sigma_h^2 / sum_h n_h``.

**Confidence interval.** From the equivalent degrees of freedom (EDF) of Greenhall & Riley
(2004), ``allantools.edf_greenhall`` (overlapping, unmodified, ``d = 2``), for the power-law noise
type ``alpha`` (rate PSD ``S_y(f) ~ f^alpha``: 0 white, -1 flicker, -2 random walk) identified at
each ``tau`` by the lag-1 autocorrelation of the ``m``-sample averages (Riley & Greenhall 2004,
NIST SP 1065 section 5.6, the method of ``allantools.autocorr_noise_id``) where there are at
least ``MIN_ACF_BLOCKS`` of them, by the B1 bias ratio (Barnes 1974, Howe 2000) where there are
fewer, and the chi-square interval (NIST SP 1065 eqn (45)) ``edf sigma^2 / chi2_{(1+-p)/2}(edf)``
(``allantools.confidence_interval``). Pooled records: Satterthwaite's EDF of the weighted mean,
``1 / sum_h (n_h / n)^2 / edf_h``.

**Noise terms** (IEEE 952 Annex C; two-sided PSD convention), each the straight line of fixed
slope in log-log through the points it dominates, weighted by their EDF:

- white noise ``N`` (velocity random walk m/s/sqrt(s) = m/s^2/sqrt(Hz); angle random walk
  rad/sqrt(s) = rad/s/sqrt(Hz)): slope -1/2, ``sigma = N / sqrt(tau)``, read at ``tau = 1 s``.
  The points used are the longest-weighted run of segments whose slope is within
  ``SLOPE_TOLERANCE`` of -1/2 (a sensor's low-pass filter flattens the shortest ``tau``).
- bias instability ``B`` (m/s^2, rad/s): the flat minimum, ``B = sigma_min / 0.664``
  (``0.664 = sqrt(2 ln 2 / pi)``), with the ``tau`` where it sits. When the curve still falls at
  the longest ``tau`` of the record, the minimum is not reached: ``B`` is not known (NaN) and the
  note gives ``sigma_last / 0.664`` as an upper bound. Without a flicker floor (white noise meeting
  random walk) the minimum is where the two cross, and ``B`` read there overstates the floor.
- rate random walk ``K`` (m/s^2/sqrt(s) = m/s^3/sqrt(Hz); rad/s/sqrt(s) = rad/s^2/sqrt(Hz)):
  slope +1/2, ``sigma = K sqrt(tau / 3)``, read at ``tau = 3 s``, through the points from one
  octave past the minimum on, after the white-noise line ``N^2 / tau`` is taken out of
  ``sigma^2`` (one octave past a crossing it is still a fifth of it). It needs the curve to rise
  past the minimum within the record; otherwise NaN and a note saying how long the record is.

Theory (:func:`theory_deviation`): ``sigma^2 = N^2/tau + (2 ln 2/pi) B^2 + K^2 tau/3``.

References: IEEE Std 952-1997 Annex C; IEEE Std 1554-2005; W. J. Riley, NIST SP 1065 (2008);
C. A. Greenhall & W. J. Riley, "Uncertainty of stability variances based on finite differences",
PTTI 2003; W. J. Riley & C. A. Greenhall, "Power law noise identification using the lag 1
autocorrelation", EFTF 2004; D. A. Howe et al., "Enhancements to GPS operations and clock
evaluations using a total Hadamard deviation", 2000 (B1 table).
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

from imulog.pipeline import columns as cols
from imulog.pipeline.errors import PipelineError
from imulog.pipeline.noise_model import NoiseModel
from imulog.schemas.units import STANDARD_GRAVITY

#: Confidence level of ``sigma_lo`` / ``sigma_hi`` (two-sided).
CONFIDENCE = 0.95
#: Fewest ``m``-sample averages for the lag-1 autocorrelation noise identification (Riley &
#: Greenhall 2004 recommend at least 30); below it the B1 ratio decides.
MIN_ACF_BLOCKS = 30
#: Most averages the lag-1 autocorrelation is taken over (the first ones): its estimate from
#: 65,536 of them is good to +-0.004, far inside the noise types' bands (0.25 wide in rho), and
#: more would only cost time (10 h at 100 Hz is 3,600,000 samples, at every tau).
MAX_ACF_POINTS = 1 << 16
#: Fewest averages for the B1 ratio; below it the noise type of the previous ``tau`` is kept.
MIN_B1_BLOCKS = 4
#: How far (in log-log slope) a segment may be from -1/2 and still count as white noise.
SLOPE_TOLERANCE = 0.2
#: Fewest equivalent degrees of freedom of a point that can be the minimum (bias instability):
#: at 20 its sigma is known to about +-16 % (1 sd); the last octaves of a record, with 2-15,
#: scatter so much that the lowest of them would make the minimum a matter of luck (on
#: two-hour records with a flicker floor, 20 halved the scatter of B that 10 gave).
MIN_EDF_MINIMUM = 20.0
#: How flat (in log-log slope) two consecutive segments must be to count as a flicker floor.
FLAT_SLOPE = 0.1
#: ``sigma_min = 0.664 B`` for flicker noise: sqrt(2 ln 2 / pi) (IEEE 952 Annex C, C.1.3).
FLICKER_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
#: Where the white-noise line and the random-walk line are read (s), IEEE 952 Annex C.
WHITE_TAU_S = 1.0
RANDOM_WALK_TAU_S = 3.0

#: The six axes, in order, with the unit of their samples.
ACCEL_AXES = ("acc_x", "acc_y", "acc_z")
GYRO_AXES = ("gyro_x", "gyro_y", "gyro_z")
AXES = ACCEL_AXES + GYRO_AXES
ACCEL_UNIT, GYRO_UNIT = "m/s^2", "rad/s"

#: Conversions to datasheet units.
SQRT_HOUR = 60.0  # sqrt(3600 s)
DEG_PER_RAD = 180.0 / math.pi
SECONDS_PER_HOUR = 3600.0

# ---- the allan.parquet table (its columns are defined with the others, in columns.py) ------------
ALLAN = cols.ALLAN
TAU, SENSOR_AXIS, UNIT = cols.TAU, cols.AXIS, cols.UNIT
SIGMA, SIGMA_LO, SIGMA_HI = cols.SIGMA, cols.SIGMA_LO, cols.SIGMA_HI
TERMS, EDF, NOISE_ALPHA = cols.TERMS, cols.EDF, cols.NOISE_ALPHA
#: Key of the allan.parquet metadata holding the noise document (:func:`noise_document`), JSON.
KEY_NOISE = "imulog.noise"


# ---- the Allan deviation -------------------------------------------------------------------------
@dataclass
class AllanCurve:
    """The overlapping Allan deviation of one axis: arrays of one length, one entry per ``tau``.

    ``tau`` s; ``sigma``, ``sigma_lo``, ``sigma_hi`` in the unit of the samples; ``terms`` the
    number of second differences; ``edf`` the equivalent degrees of freedom; ``alpha`` the noise
    type used for the EDF; ``confidence`` the interval's level; ``record_s`` the length of the
    longest record (s) and ``total_s`` of all of them; ``rate_hz`` the sample rate.
    """

    tau: np.ndarray
    sigma: np.ndarray
    sigma_lo: np.ndarray
    sigma_hi: np.ndarray
    terms: np.ndarray
    edf: np.ndarray
    alpha: np.ndarray
    confidence: float
    record_s: float
    total_s: float
    rate_hz: float


def octave_factors(n: int) -> np.ndarray:
    """Averaging factors ``m = 1, 2, 4, ...`` (int64) for ``n`` rate samples, up to the largest
    with at least two second differences (``n + 1 - 2m >= 2``, i.e. ``m <= (n - 1) / 2``)."""
    top = (n - 1) // 2
    if top < 1:
        return np.zeros(0, dtype=np.int64)
    return 2 ** np.arange(int(math.floor(math.log2(top))) + 1, dtype=np.int64)


def _block_means(y: np.ndarray, m: int) -> np.ndarray:
    k = len(y) // m
    return y[: k * m].reshape(k, m).mean(axis=1)


def _lag1(x: np.ndarray) -> float:
    """Lag-1 autocorrelation (Riley & Greenhall 2004 eqn (2)), vectorised ``allantools.ci.
    lag1_acf``."""
    d = x - x.mean()
    den = float(np.dot(d, d))
    return float(np.dot(d[:-1], d[1:])) / den if den > 0 else 0.0


def _detrend(x: np.ndarray) -> np.ndarray:
    """``x`` less its least-squares straight line over the index (``np.polyfit(t, x, 1)`` in
    closed form)."""
    k = len(x)
    t = np.arange(k, dtype=np.float64) - (k - 1) / 2.0
    mean = float(x.mean())
    slope = float(np.dot(t, x)) / float(np.dot(t, t)) if k > 1 else 0.0
    return x - (mean + slope * t)


def acf_noise_id(y: np.ndarray, m: int, dmax: int = 1) -> int:
    """Power-law noise type ``alpha`` (rate PSD ~ f^alpha) of the rate samples ``y`` (n,) at
    averaging factor ``m``, by the lag-1 autocorrelation of the ``m``-sample averages (Riley &
    Greenhall 2004; ``allantools.autocorr_noise_id`` for ``data_type="freq"``, vectorised): the
    averages are detrended (linear), then differenced until ``rho = r1 / (1 + r1) < 0.25`` or
    ``dmax`` differences (1 for frequency data and the Allan variance); ``alpha = -round(2 rho)
    - 2 d``.

    Raises:
        ValueError: fewer than ``MIN_ACF_BLOCKS`` averages.
    """
    return _acf_alpha(_block_means(np.asarray(y, dtype=np.float64), int(m)), dmax)


def _acf_alpha(means: np.ndarray, dmax: int = 1) -> int:
    """:func:`acf_noise_id` of the averages themselves (the first ``MAX_ACF_POINTS`` of them)."""
    if len(means) < MIN_ACF_BLOCKS:
        raise ValueError(f"{len(means)} averages: too few for the lag-1 noise id")
    x = _detrend(means[:MAX_ACF_POINTS])
    d = 0
    while True:
        r1 = _lag1(x)
        rho = r1 / (1.0 + r1)
        if rho < 0.25 or d >= dmax:
            return int(-1.0 * np.round(2 * rho) - 2.0 * d)
        x = np.diff(x)
        d += 1


def b1_noise_id(y: np.ndarray, m: int) -> int:
    """Noise type ``alpha`` in {0, -1, -2} of ``y`` (n,) at factor ``m`` from the B1 ratio of
    the ``m``-sample averages ``ybar`` (k of them): ``B1 = s^2(ybar) / sigma_A^2(ybar)`` against
    its expectation ``B1(k, mu)`` (``allantools.ci.b1_theory``) for ``mu = -1, 0, 1`` (``alpha =
    -mu - 1``), split at the geometric means (``allantools.ci.b1_boundary``)."""
    return _b1_alpha(_block_means(np.asarray(y, dtype=np.float64), int(m)))


def _b1_alpha(x: np.ndarray) -> int:
    """:func:`b1_noise_id` of the averages themselves."""
    from allantools import ci as allan_ci

    k = len(x)
    avar = 0.5 * float(np.mean(np.diff(x) ** 2))
    if not avar > 0:
        return 0
    ratio = float(np.var(x, ddof=1)) / avar
    mu = -1
    for hi in (0, 1):  # between mu = hi - 1 and hi
        lo_t, hi_t = allan_ci.b1_theory(k, hi - 1), allan_ci.b1_theory(k, hi)
        if ratio > math.sqrt(lo_t * hi_t):
            mu = hi
    return -mu - 1


def _edf(alpha: int, m: int, n_phase: int) -> float:
    """Greenhall's EDF of the overlapping Allan variance (``allantools.edf_greenhall``; its
    simple formula (NIST SP 1065 table 5) in the one case Greenhall's code leaves out)."""
    import allantools

    try:
        return float(
            allantools.edf_greenhall(
                alpha=alpha, d=2, m=int(m), N=int(n_phase), overlapping=True, modified=False
            )
        )
    except NotImplementedError:
        return float(allantools.edf_simple(n_phase, m, alpha))


def _noise_types(y: np.ndarray, ms: np.ndarray) -> np.ndarray:
    """The noise type at each factor of ``ms`` (increasing powers of two, from
    :func:`octave_factors`): lag-1 ACF, then B1, then the previous one. The ``2m``-sample means
    are the pairwise means of the ``m``-sample ones (``N // 2m`` of them, as directly), so all of
    them cost two passes over ``y`` rather than one per ``tau``."""
    out = np.zeros(len(ms), dtype=np.int64)
    previous = 0
    means, level = np.asarray(y, dtype=np.float64), 1
    for i, m in enumerate(ms):
        while level < m:
            k = len(means) // 2
            means = 0.5 * (means[0 : 2 * k : 2] + means[1 : 2 * k : 2])
            level *= 2
        if level != m:
            raise ValueError(f"averaging factors must be powers of two, got {m}")
        if len(means) >= MIN_ACF_BLOCKS:
            alpha = _acf_alpha(means)
        elif len(means) >= MIN_B1_BLOCKS:
            alpha = _b1_alpha(means)
        else:
            alpha = min(previous, 0)
        alpha = int(np.clip(alpha, -2, 2))
        out[i] = previous = alpha
    return out


def allan_deviation(
    records: np.ndarray | Sequence[np.ndarray], rate_hz: float, confidence: float = CONFIDENCE
) -> AllanCurve:
    """The overlapping Allan deviation of rate samples (see the module docstring).

    ``records``: one array (n,) of rate samples, or several records of one axis (pooled);
    ``rate_hz``: sample rate (Hz); ``confidence``: the interval's two-sided level.

    Raises:
        ValueError: no record with at least 3 samples, a non-finite sample, or a bad rate.
    """
    import allantools  # on first use: it loads scipy.stats (0.7 s)

    if isinstance(records, np.ndarray) and records.ndim == 1:
        records = [records]
    recs = [np.asarray(r, dtype=np.float64) for r in records]
    recs = [r for r in recs if len(r) >= 3]
    if not recs:
        raise ValueError("no record of at least 3 samples")
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate must be positive, got {rate_hz}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be between 0 and 1, got {confidence}")
    for r in recs:
        if not np.isfinite(r).all():
            raise ValueError("a sample is not finite")
    longest = max(recs, key=len)
    ms = octave_factors(len(longest))
    if len(ms) == 0:
        raise ValueError("no record of at least 3 samples")
    sum_sq = np.zeros(len(ms))
    terms = np.zeros(len(ms), dtype=np.int64)
    inv_edf_w = np.zeros(len(ms))  # sum_h n_h^2 / edf_h
    alpha = _noise_types(longest, ms)
    for r in recs:
        usable = ms[ms <= (len(r) - 1) // 2]
        if len(usable) == 0:
            continue
        taus, dev, _err, ns = allantools.oadev(
            r, rate=rate_hz, data_type="freq", taus=usable / rate_hz
        )
        idx = np.searchsorted(ms, np.rint(np.asarray(taus) * rate_hz).astype(np.int64))
        ns = np.asarray(ns, dtype=np.int64)
        sum_sq[idx] += ns * np.asarray(dev) ** 2
        terms[idx] += ns
        for j, i in enumerate(idx):
            inv_edf_w[i] += float(ns[j]) ** 2 / _edf(int(alpha[i]), int(ms[i]), len(r) + 1)
    keep = terms > 0
    ms, sum_sq, terms, inv_edf_w, alpha = (
        ms[keep],
        sum_sq[keep],
        terms[keep],
        inv_edf_w[keep],
        alpha[keep],
    )
    sigma = np.sqrt(sum_sq / terms)
    edf = terms.astype(np.float64) ** 2 / inv_edf_w
    lo = np.empty_like(sigma)
    hi = np.empty_like(sigma)
    for i in range(len(sigma)):
        lo[i], hi[i] = allantools.confidence_interval(float(sigma[i]), float(edf[i]), confidence)
    lengths = [len(r) for r in recs]
    return AllanCurve(
        tau=ms / rate_hz,
        sigma=sigma,
        sigma_lo=lo,
        sigma_hi=hi,
        terms=terms,
        edf=edf,
        alpha=alpha,
        confidence=confidence,
        record_s=max(lengths) / rate_hz,
        total_s=sum(lengths) / rate_hz,
        rate_hz=float(rate_hz),
    )


# ---- the noise terms -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Term:
    """One fitted noise term of one axis. ``value`` in the term's unit (NaN: not known);
    ``tau`` where it is read (s); ``tau_from``..``tau_to`` the points the fit used (s) and
    ``points`` how many; ``bound`` an upper bound when the value is not known (else NaN);
    ``note`` why it is not known, or what to keep in mind."""

    value: float = math.nan
    tau: float = math.nan
    tau_from: float = math.nan
    tau_to: float = math.nan
    points: int = 0
    bound: float = math.nan
    note: str = ""

    def to_dict(self) -> dict[str, object]:
        return {k: _json_number(v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class AxisTerms:
    """The IEEE 952 terms of one axis: ``white`` (N), ``bias_instability`` (B) and
    ``random_walk`` (K); units as in the module docstring."""

    white: Term
    bias_instability: Term
    random_walk: Term

    def to_dict(self) -> dict[str, object]:
        return {
            "white_noise": self.white.to_dict(),
            "bias_instability": self.bias_instability.to_dict(),
            "random_walk": self.random_walk.to_dict(),
        }


def _json_number(v: object) -> object:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, np.integer | np.floating):
        return _json_number(v.item())
    return v


def _fixed_slope(
    tau: np.ndarray, variance: np.ndarray, edf: np.ndarray, slope: float, at_tau: float
) -> float:
    """The line ``sigma = c tau^slope`` (log-log, fixed ``slope``) through the points, read at
    ``at_tau``: ``c^2`` is the EDF-weighted mean of ``variance / tau^(2 slope)`` (each point's
    relative variance is ``2 / edf``). Averaged as variances, not as logs: ``log sigma`` of a
    point with few degrees of freedom is biased low (by ``(psi(edf/2) - ln(edf/2)) / 2``,
    -13 % in sigma at 4 EDF), its variance is not."""
    c2 = float(np.sum(edf * variance * tau ** (-2.0 * slope)) / np.sum(edf))
    return float(math.sqrt(c2) * at_tau**slope)


def _white_run(slopes: np.ndarray, edf: np.ndarray) -> tuple[int, int] | None:
    """Point indices ``[i, j]`` (inclusive) of the longest run of segments with slope within
    ``SLOPE_TOLERANCE`` of -1/2 (the most octaves; of equal ones, the one whose points have the
    most EDF); ``None`` if no segment is. The longest, not the first: vibration or a sensor's
    filter can make a lone -1/2 segment among the shortest tau."""
    good = np.abs(slopes + 0.5) <= SLOPE_TOLERANCE
    best, best_w = None, (-1, -1.0)
    i = 0
    while i < len(good):
        if not good[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(good) and good[j + 1]:
            j += 1
        weight = (j - i + 1, float(edf[i : j + 2].sum()))
        if weight > best_w:
            best, best_w = (i, j + 1), weight
        i = j + 1
    return best


def _flat_floor(slopes: np.ndarray) -> bool:
    """Whether two consecutive segments are flat (slope within ``FLAT_SLOPE`` of 0): a flicker
    floor over at least two octaves. Where white noise meets a random walk with no floor
    between, only the one segment across the crossing is that flat."""
    flat = np.abs(slopes) <= FLAT_SLOPE
    return bool(np.any(flat[:-1] & flat[1:]))


def _floor_points(sigma: np.ndarray, edf: np.ndarray, k: int) -> tuple[int, int]:
    """Indices ``[a, b]`` of the floor around the minimum ``k``: the run of points, each with at
    least ``MIN_EDF_MINIMUM`` degrees of freedom, within two standard deviations (``ln sigma``
    has ``1 / sqrt(2 edf)``) of the floor's level, the slope-0 line through the run itself;
    grown from the minimum until it holds still. Anchored on the minimum alone, a noisy floor
    would read low (its lowest point is low by chance); where the minimum is only a crossing,
    its neighbours differ from it by more than their few percent and the run is the minimum."""
    a = b = k
    for _ in range(len(sigma)):
        level = math.log(
            _fixed_slope(np.ones(b - a + 1), sigma[a : b + 1] ** 2, edf[a : b + 1], 0.0, 1.0)
        )

        def agrees(j: int, level: float = level) -> bool:
            sd = 1.0 / math.sqrt(2.0 * edf[j])
            return bool(edf[j] >= MIN_EDF_MINIMUM and abs(math.log(sigma[j]) - level) <= 2 * sd)

        a2, b2 = k, k
        while a2 - 1 >= 0 and agrees(a2 - 1):
            a2 -= 1
        while b2 + 1 < len(sigma) and agrees(b2 + 1):
            b2 += 1
        if (a2, b2) == (a, b):
            break
        a, b = a2, b2
    return a, b


def _walk_beside_floor(
    tau: np.ndarray, rest: np.ndarray, edf: np.ndarray, sigma: np.ndarray, k: int
) -> Term | None:
    """The random walk ``K`` read from ``rest = F + K^2 tau / 3`` (``rest``: sigma^2 less the
    white line) fitted over the points from the minimum ``k`` on, with the floor ``F >= 0``
    beside it, weighted least squares (each ``sigma^2`` has variance ``2 sigma^4 / edf``);
    ``None`` with fewer than 3 points or no positive slope."""
    idx = np.arange(k, len(tau))
    if len(idx) < 3:
        return None
    w = edf[idx] / sigma[idx] ** 4
    a = np.column_stack([np.ones(len(idx)), tau[idx] / 3.0]) * np.sqrt(w)[:, None]
    (floor, k2), *_ = np.linalg.lstsq(a, rest[idx] * np.sqrt(w), rcond=None)
    if floor < 0:  # no floor after all: the slope alone
        k2 = float(np.sum(w * rest[idx] * tau[idx] / 3.0) / np.sum(w * (tau[idx] / 3.0) ** 2))
    if not k2 > 0:
        return None
    value = math.sqrt(k2) * math.sqrt(RANDOM_WALK_TAU_S / 3.0)
    return Term(
        value,
        RANDOM_WALK_TAU_S,
        float(tau[idx[0]]),
        float(tau[idx[-1]]),
        len(idx),
        note="fitted beside the flicker floor",
    )


def fit_terms(curve: AllanCurve, unit: str = "") -> AxisTerms:
    """The white noise, bias instability and rate random walk of one axis from its Allan curve
    (the method of the module docstring). ``unit`` (of the samples, e.g. ``m/s^2``) only words
    the notes."""
    tau, sigma, edf = curve.tau, curve.sigma, curve.edf
    ok = (sigma > 0) & np.isfinite(sigma)
    tau, sigma, edf, lo = tau[ok], sigma[ok], edf[ok], curve.sigma_lo[ok]
    longest = f"the longest tau is {tau[-1]:.3g} s" if len(tau) else "no tau"
    record = f"record {curve.record_s:.4g} s"
    if len(tau) < 2:
        note = f"too few points ({record}, {longest})"
        return AxisTerms(Term(note=note), Term(note=note), Term(note=note))
    lt, ls = np.log10(tau), np.log10(sigma)
    slopes = np.diff(ls) / np.diff(lt)

    # white noise: slope -1/2, read at 1 s
    run = _white_run(slopes, edf)
    if run is None:
        white = Term(note=f"no slope -1/2 region ({record}, {longest}): white noise not fitted")
        n_white = math.nan
    else:
        i, j = run
        n_white = _fixed_slope(
            tau[i : j + 1], sigma[i : j + 1] ** 2, edf[i : j + 1], -0.5, WHITE_TAU_S
        )
        white = Term(
            n_white,
            WHITE_TAU_S,
            float(tau[i]),
            float(tau[j]),
            j - i + 1,
            note=""
            if j - i > 1
            else f"white noise from one octave only ({tau[i]:.3g}-"
            f"{tau[j]:.3g} s): the curve has no clear slope -1/2 region",
        )

    # bias instability: the flat minimum / 0.664, once the curve has left the white-noise line
    eligible = np.flatnonzero(edf >= MIN_EDF_MINIMUM)
    k = int(eligible[np.argmin(sigma[eligible])]) if len(eligible) else int(np.argmin(sigma))
    rises = bool(np.any(lo[k + 1 :] > sigma[k]))  # some later point significantly above it
    if run is not None:
        beyond = np.arange(len(tau)) > run[1]
        departed = bool(np.any(beyond & (lo > n_white / np.sqrt(tau))))
    else:
        departed = k < len(sigma) - 1 and rises
    floor = _flat_floor(slopes)
    # the floor: the well-measured points around the minimum whose interval reaches it; its
    # level is their slope-0 line (the lowest point alone would be biased low on a noisy floor)
    a, b = _floor_points(sigma, edf, k)
    level = _fixed_slope(tau[a : b + 1], sigma[a : b + 1] ** 2, edf[a : b + 1], 0.0, 1.0)
    # the minimum is established when the curve rises significantly after it, or is flat on
    # both sides of it (two octaves of flat segments or of floor points, or the segments at it)
    flat_here = 0 < k < len(sigma) - 1 and slopes[k - 1] > -0.25 and slopes[k] > -0.25
    established = rises or floor or flat_here or b - a >= 2
    bound = float(level / FLICKER_FACTOR)
    at_most = (
        f"bias instability not known, at most {bound:.3g} {unit} (sigma {level:.3g} "
        f"/ 0.664 at {tau[k]:.3g} s); a longer record would show the floor"
    )
    if not departed:
        bias = Term(
            bound=bound,
            tau=float(tau[k]),
            note=f"the Allan deviation is still on the white-noise line ({record}, "
            f"{longest}): {at_most}",
        )
    elif not established:
        bias = Term(
            bound=bound,
            tau=float(tau[k]),
            note=f"the Allan deviation leaves the white-noise line but still falls at "
            f"the longest well-measured tau ({record}, {longest}): {at_most}",
        )
    else:
        note = (
            ""
            if floor or not math.isfinite(n_white)
            else (
                "no flat floor seen over two octaves (slopes within 0.1 of 0): where the minimum is "
                "only white noise meeting a random walk, B read there overstates any flicker floor"
            )
        )
        bias = Term(bound, float(tau[k]), float(tau[a]), float(tau[b]), b - a + 1, note=note)

    # rate random walk: slope +1/2, with the white-noise line taken out (and a flicker floor,
    # where there is one, fitted beside it)
    walk = None
    if bias.points and rises:
        white_var = n_white**2 / tau if math.isfinite(n_white) else np.zeros_like(tau)
        rest = sigma**2 - white_var
        walk = _walk_beside_floor(tau, rest, edf, sigma, k) if floor else None
        if walk is None:
            after = np.flatnonzero((tau >= 2.0 * tau[k] * (1 - 1e-9)) & (rest > 0))
            if len(after) >= 2:
                k_walk = _fixed_slope(tau[after], rest[after], edf[after], 0.5, RANDOM_WALK_TAU_S)
                walk = Term(
                    k_walk,
                    RANDOM_WALK_TAU_S,
                    float(tau[after[0]]),
                    float(tau[after[-1]]),
                    len(after),
                )
    if walk is None:
        walk = Term(
            note=f"no slope +1/2 rise past the minimum ({record}, {longest}): rate "
            f"random walk not seen; it shows only where tau is well past the "
            f"minimum, so the record must be several times longer than that"
        )
    return AxisTerms(white, bias, walk)


def theory_deviation(
    tau: np.ndarray, white: float = 0.0, bias_instability: float = 0.0, random_walk: float = 0.0
) -> np.ndarray:
    """IEEE 952 Annex C: ``sigma(tau) = sqrt(N^2/tau + (2 ln 2/pi) B^2 + K^2 tau/3)`` for white
    noise ``N`` (u/sqrt(Hz)), bias instability ``B`` (u) and rate random walk ``K`` (u/sqrt(s)),
    ``tau`` (s); same unit ``u`` as the terms."""
    tau = np.asarray(tau, dtype=np.float64)
    return np.sqrt(
        white**2 / tau + FLICKER_FACTOR**2 * bias_instability**2 + random_walk**2 * tau / 3.0
    )


# ---- six axes ------------------------------------------------------------------------------------
@dataclass
class Characterisation:
    """The Allan curve and the terms of each of :data:`AXES`, the noise model, and notes.
    ``records``: (start, end) sample indices of the records used, in the arrays given."""

    curves: dict[str, AllanCurve]
    terms: dict[str, AxisTerms]
    model: NoiseModel
    rate_hz: float
    records: list[tuple[int, int]]
    notes: list[str] = field(default_factory=list)


def _largest(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return max(finite) if finite else math.nan


def reduce_axes(terms: dict[str, AxisTerms], source: str = "") -> NoiseModel:
    """The noise model of the sensor: each figure the largest of its three axes (the
    conservative choice for a filter's process noise); NaN where no axis has it."""

    def big(axes: tuple[str, ...], attr: str) -> float:
        return _largest([getattr(terms[a], attr).value for a in axes if a in terms])

    return NoiseModel(
        accelerometer_noise_density=big(ACCEL_AXES, "white"),
        accelerometer_random_walk=big(ACCEL_AXES, "random_walk"),
        accelerometer_bias_instability=big(ACCEL_AXES, "bias_instability"),
        gyroscope_noise_density=big(GYRO_AXES, "white"),
        gyroscope_random_walk=big(GYRO_AXES, "random_walk"),
        gyroscope_bias_instability=big(GYRO_AXES, "bias_instability"),
        source=source,
    )


def characterise(
    specific_force: np.ndarray,
    angular_rate: np.ndarray,
    rate_hz: float,
    records: Sequence[tuple[int, int]] | None = None,
    source: str = "",
    confidence: float = CONFIDENCE,
    threads: int | None = None,
) -> Characterisation:
    """Allan curves and noise terms of the six axes of one IMU.

    ``specific_force`` (n, 3) m/s^2 and ``angular_rate`` (n, 3) rad/s, raw, sampled evenly at
    ``rate_hz``; ``records``: the ``[start, end)`` sample ranges to use, pooled (default: all of
    it, one record); ``source`` goes into the model; ``threads``: axes computed at once
    (default: one per core).

    Raises:
        ValueError: the arrays do not match, no record has 3 samples, or a sample is not finite.
    """
    f = np.asarray(specific_force, dtype=np.float64)
    w = np.asarray(angular_rate, dtype=np.float64)
    if f.shape != w.shape or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"specific_force {f.shape} and angular_rate {w.shape} must be (n, 3)")
    spans = [(0, len(f))] if records is None else [(int(a), int(b)) for a, b in records]
    spans = [(a, b) for a, b in spans if b - a >= 3]
    if not spans:
        raise ValueError("no record of at least 3 samples")
    columns = [
        (name, unit, data[:, i])
        for data, names, unit in ((f, ACCEL_AXES, ACCEL_UNIT), (w, GYRO_AXES, GYRO_UNIT))
        for i, name in enumerate(names)
    ]

    def one(column: np.ndarray) -> AllanCurve:
        column = np.ascontiguousarray(column)
        return allan_deviation([column[a:b] for a, b in spans], rate_hz, confidence)

    # numpy lets go of the GIL in its array loops: the axes run side by side on the cores
    workers = max(1, min(len(columns), threads if threads is not None else os.cpu_count() or 1))
    if workers == 1:
        found = [one(c) for _, _, c in columns]
    else:
        with cf.ThreadPoolExecutor(max_workers=workers) as pool:
            found = list(pool.map(one, [c for _, _, c in columns]))
    curves = {name: curve for (name, _, _), curve in zip(columns, found, strict=True)}
    terms = {name: fit_terms(curves[name], unit) for name, unit, _ in columns}
    notes = []
    for label, axes in (("accelerometer", ACCEL_AXES), ("gyro", GYRO_AXES)):
        for what in ("white", "bias_instability", "random_walk"):
            missing = [a for a in axes if not math.isfinite(getattr(terms[a], what).value)]
            if missing and len(missing) < 3:
                notes.append(
                    f"{label} {what.replace('_', ' ')}: not known on "
                    f"{', '.join(missing)}; the model takes the largest of the others"
                )
    return Characterisation(curves, terms, reduce_axes(terms, source), float(rate_hz), spans, notes)


# ---- tables and documents ------------------------------------------------------------------------
def allan_table(result: Characterisation, metadata: dict[str, str] | None = None) -> pa.Table:
    """The ``allan`` table (:data:`ALLAN`) of a characterisation, one row per axis and tau."""
    data: dict[str, list] = {c.name: [] for c in ALLAN.columns}
    for name in AXES:
        c = result.curves[name]
        k = len(c.tau)
        data[TAU] += c.tau.tolist()
        data[SENSOR_AXIS] += [name] * k
        data[UNIT] += [ACCEL_UNIT if name in ACCEL_AXES else GYRO_UNIT] * k
        data[SIGMA] += c.sigma.tolist()
        data[SIGMA_LO] += c.sigma_lo.tolist()
        data[SIGMA_HI] += c.sigma_hi.tolist()
        data[TERMS] += c.terms.tolist()
        data[EDF] += c.edf.tolist()
        data[NOISE_ALPHA] += c.alpha.tolist()
    return ALLAN.table(data, metadata)


def datasheet(name: str, terms: AxisTerms) -> dict[str, float]:
    """One axis's terms in datasheet units: accelerometer VRW m/s/sqrt(h), B micro-g and m/s^2;
    gyro ARW deg/sqrt(h), B deg/h, K deg/h/sqrt(h)."""
    n, b, k = terms.white.value, terms.bias_instability.value, terms.random_walk.value
    if name in ACCEL_AXES:
        return {
            "vrw_m_s_sqrt_h": n * SQRT_HOUR,
            "bias_instability_ug": b / STANDARD_GRAVITY * 1e6,
            "random_walk_m_s2_sqrt_h": k * SQRT_HOUR,
        }
    return {
        "arw_deg_sqrt_h": n * DEG_PER_RAD * SQRT_HOUR,
        "bias_instability_deg_h": b * DEG_PER_RAD * SECONDS_PER_HOUR,
        "random_walk_deg_h_sqrt_h": k * DEG_PER_RAD * SECONDS_PER_HOUR * SQRT_HOUR,
    }


def noise_document(result: Characterisation, record: dict[str, object] | None = None) -> dict:
    """The noise model as JSON-able data: the six Kalibr ``imu.yaml`` keys (and ``update_rate``,
    ``rostopic``) at the top, then the per-axis terms (SI and datasheet units), what record it
    was measured on and the notes. Unknown figures are ``null``."""
    axes = {}
    for name in AXES:
        t = result.terms[name]
        axes[name] = {
            **t.to_dict(),
            "datasheet": {k: _json_number(v) for k, v in datasheet(name, t).items()},
        }
    doc = result.model.to_dict()
    doc.update(
        {
            "update_rate": result.rate_hz,
            "rostopic": "/imu/data_raw",
            "reduction": "each figure is the largest of the sensor's three axes",
            "confidence": next(iter(result.curves.values())).confidence,
            "record": record or {},
            "axes": axes,
            "notes": result.notes,
        }
    )
    return doc


def document_json(doc: dict) -> str:
    """``doc`` as the JSON text written to files (NaN as null)."""
    return json.dumps(_clean(doc), indent=2) + "\n"


def _clean(value: object) -> object:
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return _json_number(value)


def check_record(where: str, stamp_ns: np.ndarray) -> tuple[float, list[str]]:
    """The sample rate (Hz, median) of a record's int64 ns stamps and notes on its gaps (the
    Allan deviation takes the samples as evenly spaced).

    Raises:
        PipelineError: fewer than 3 samples, or stamps that do not increase.
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    if len(stamp_ns) < 3:
        raise PipelineError(where, f"only {len(stamp_ns)} IMU sample(s) in the record")
    dt = np.diff(stamp_ns)
    median = float(np.median(dt))
    if not median > 0:
        raise PipelineError(where, "IMU stamps do not increase")
    notes = []
    gaps = dt > 1.5 * median
    if gaps.any():
        notes.append(
            f"{int(gaps.sum())} gap(s) in the IMU stamps (largest {dt.max() / 1e9:.3g} "
            f"s): the samples are taken as evenly spaced at {1e9 / median:.4g} Hz"
        )
    return 1e9 / median, notes
