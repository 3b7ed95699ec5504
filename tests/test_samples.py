"""The committed samples are what the simulator makes: regenerate them and compare.

Everything that is not a float must match exactly: the int64 stamps (sample and receive times),
the strings (event kinds, labels and texts, reading sources), the bool ``moving`` flag, shapes,
column names and types, the session metadata, and the truth parameters' keys, ints and strings.

Floats must match to ``FLOAT_TOL`` of the scale of their array (its largest magnitude), not bit
for bit. Why that tolerance:

- The last bits of a computed float depend on the CPU. numpy picks its SIMD loops when it is
  imported (SSE, AVX2, AVX-512; on an AVX-512 CPU its float64 ``arcsin``, ``sin``, ``exp`` ...
  are Intel's SVML, elsewhere numpy's own or libm's), and OpenBLAS picks its matrix kernels
  (``@``, ``einsum``) by CPU. Each path is accurate to a few ulps, but the paths differ: on an
  Intel Xeon the calibration truth's ``pitch`` (an ``arcsin``) comes out 1 ulp (2.2e-16) off the
  committed file, made on an AMD EPYC, in 149 rows.
- Such an error is relative to the operands, whose size is the array's (|R| <= 1 for a rotation,
  g for a specific force, the cruise speed for a velocity), not to the value itself: a component
  that should be 0 comes out as 1e-17 on one CPU and 0 on another. So the tolerance is absolute,
  scaled by the array (an ulp count such as ``assert_array_max_ulp`` fails on that 1e-17).
- It grows along the chain of operations that makes a value. The longest chain is the truth
  distance: two cumulative trapezoids over the ~10^4 samples of a drive, of an acceleration made
  with ``sin``. A few ulps on each sample of the acceleration add up to at most
  n * few ulps * a_max * dt = few ulps * a_max * T, about 10 few ulps of the velocity scale for
  a drive ten times longer than its acceleration, and as much again for the distance: of order
  10^2 ulps (a random walk of the errors gives much less, ~sqrt(n) ulps of one sample).
- 1e-12 is about 4500 ulps (eps = 2.2e-16): above that worst case with a wide margin, and still
  ~10^9 times below anything the simulator models (its smallest effect, the 0.02 m/s^2 white
  noise, is 2e-3 of g). A change of seed, parameter or model moves values by far more, so this
  test fails until the samples are regenerated (``test_the_comparison_still_sees_a_change``).
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from imulog.recorder.simulation import truth_path
from imulog.schemas.reader import read_session

SAMPLES = Path(__file__).resolve().parent.parent / "samples"
NAMES = ["calibration", "drive_40kmh", "drive_60kmh", "drive_75kmh"]
TRUTH_KEY = b"imulog.truth"

#: A regenerated float may differ from the committed one by this much of its array's scale
#: (the largest magnitude in the array): about 4500 ulps, see the module docstring.
FLOAT_TOL = 1e-12


def _make_samples():
    spec = importlib.util.spec_from_file_location("make_samples", SAMPLES / "make_samples.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.make_samples


def _assert_close(committed, fresh, where: str) -> None:
    """Floats within ``FLOAT_TOL`` of the committed array's scale; anything else exactly."""
    committed, fresh = np.asarray(committed), np.asarray(fresh)
    assert committed.shape == fresh.shape, f"{where}: shape {committed.shape} != {fresh.shape}"
    assert committed.dtype == fresh.dtype, f"{where}: dtype {committed.dtype} != {fresh.dtype}"
    if np.issubdtype(committed.dtype, np.floating):
        scale = float(np.max(np.abs(committed), initial=0.0, where=np.isfinite(committed)))
        np.testing.assert_allclose(
            fresh, committed, rtol=0, atol=FLOAT_TOL * scale, err_msg=where, strict=True
        )
    else:  # stamps, counts, flags, strings
        np.testing.assert_array_equal(fresh, committed, err_msg=where, strict=True)


def _assert_same_arrays(a, b, where: str) -> None:
    assert vars(a).keys() == vars(b).keys(), where
    for name in vars(a):
        left, right = getattr(a, name), getattr(b, name)
        if isinstance(left, np.ndarray):
            _assert_close(left, right, f"{where}.{name}")
        else:
            assert left == right, f"{where}.{name}"


def _assert_same_json(a, b, where: str) -> None:
    """The truth parameters: same keys, ints, strings and bools; floats (drawn or computed, e.g.
    ``gravity`` is a ``sin`` of the latitude) within ``FLOAT_TOL`` of their scale."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for key in a:
            _assert_same_json(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list) and a and all(type(x) is float for x in a):  # a vector
        assert isinstance(b, list) and all(type(x) is float for x in b), where
        _assert_close(np.asarray(a), np.asarray(b), where)
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same_json(x, y, f"{where}[{k}]")
    elif type(a) is float:
        assert type(b) is float, where
        _assert_close(np.float64(a), np.float64(b), where)
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


def _assert_same_truth(committed: pa.Table, fresh: pa.Table, where: str) -> None:
    assert committed.schema.remove_metadata() == fresh.schema.remove_metadata(), where
    for name in committed.column_names:
        _assert_close(
            committed[name].to_numpy(zero_copy_only=False),
            fresh[name].to_numpy(zero_copy_only=False),
            f"{where}.{name}",
        )
    meta_a, meta_b = committed.schema.metadata or {}, fresh.schema.metadata or {}
    assert meta_a.keys() == meta_b.keys(), where
    for key in meta_a:
        if key == TRUTH_KEY:
            _assert_same_json(json.loads(meta_a[key]), json.loads(meta_b[key]), f"{where}:truth")
        else:
            assert meta_a[key] == meta_b[key], f"{where}:{key!r}"


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory):
    out = tmp_path_factory.mktemp("samples")
    return {p.stem: p for p in _make_samples()(out)}


def test_samples_are_committed_and_small():
    total = sum(p.stat().st_size for p in SAMPLES.iterdir() if p.is_file())
    assert total < 16e6
    for name in NAMES:
        assert (SAMPLES / f"{name}.mcap").is_file()
        assert truth_path(SAMPLES / f"{name}.mcap").is_file()


@pytest.mark.parametrize("name", NAMES)
def test_regenerated_sample_equals_the_committed_one(regenerated, name):
    assert sorted(regenerated) == NAMES
    committed = read_session(SAMPLES / f"{name}.mcap")
    fresh = read_session(regenerated[name])
    for part in ("imu", "mag", "events"):
        _assert_same_arrays(getattr(committed, part), getattr(fresh, part), f"{name}.{part}")
    assert committed.speed.keys() == fresh.speed.keys()
    assert committed.distance.keys() == fresh.distance.keys()
    for topic in committed.speed:
        _assert_same_arrays(committed.speed[topic], fresh.speed[topic], f"{name}{topic}")
    for topic in committed.distance:
        _assert_same_arrays(committed.distance[topic], fresh.distance[topic], f"{name}{topic}")
    meta_a, meta_b = committed.metadata, fresh.metadata
    meta_a.imulog_version = meta_b.imulog_version = ""
    assert meta_a == meta_b  # copies of the scenario's options and text: exact
    _assert_same_truth(
        pq.read_table(truth_path(SAMPLES / f"{name}.mcap")),
        pq.read_table(truth_path(regenerated[name])),
        f"{name}.truth",
    )


def test_the_comparison_still_sees_a_change():
    """The tolerance lets a few ulps through and nothing a simulator change could make: 1e-9 of
    the scale (a millionth of the sensor noise), one ns on a stamp, a flipped flag, a changed
    parameter all fail."""
    truth = pq.read_table(truth_path(SAMPLES / "calibration.mcap"))
    pitch = truth["pitch"].to_numpy()
    scale = np.abs(pitch).max()
    few_ulps = pitch + 4 * np.spacing(pitch)
    few_ulps[pitch == 0] = 4 * np.finfo(float).eps * scale  # 0 on one CPU, ~1e-16 on another
    _assert_close(pitch, few_ulps, "pitch")
    with pytest.raises(AssertionError):
        _assert_close(pitch, pitch + 1e-9 * scale * (np.arange(len(pitch)) == 7), "pitch")
    stamps = truth["stamp_ns"].to_numpy()
    with pytest.raises(AssertionError):
        _assert_close(stamps, stamps + (np.arange(len(stamps)) == 7), "stamp_ns")
    moving = truth["moving"].to_numpy(zero_copy_only=False)
    with pytest.raises(AssertionError):
        _assert_close(moving, moving ^ (np.arange(len(moving)) == 7), "moving")
    params = json.loads(truth.schema.metadata[TRUTH_KEY])
    changed = json.loads(truth.schema.metadata[TRUTH_KEY])
    changed["gravity"] *= 1 + 4 * float(np.finfo(float).eps)
    _assert_same_json(params, changed, "truth")
    changed["scenario"]["seed"] += 1
    with pytest.raises(AssertionError):
        _assert_same_json(params, changed, "truth")
    changed = json.loads(truth.schema.metadata[TRUTH_KEY])
    changed["turn_on_bias"][1] += 1e-9
    with pytest.raises(AssertionError):
        _assert_same_json(params, changed, "truth")
