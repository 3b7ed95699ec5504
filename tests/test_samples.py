"""The committed samples are what the simulator makes: regenerate them and compare exactly."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from imulog.recorder.simulation import truth_path
from imulog.schemas.reader import read_session

SAMPLES = Path(__file__).resolve().parent.parent / "samples"
NAMES = ["calibration", "drive_40kmh", "drive_60kmh", "drive_75kmh"]


def _make_samples():
    spec = importlib.util.spec_from_file_location("make_samples", SAMPLES / "make_samples.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.make_samples


def _assert_same_arrays(a, b, where):
    for name in vars(a):
        left, right = getattr(a, name), getattr(b, name)
        if isinstance(left, np.ndarray):
            np.testing.assert_array_equal(left, right, err_msg=f"{where}.{name}")
        else:
            assert left == right, f"{where}.{name}"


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
    assert meta_a == meta_b
    truth_a = pq.read_table(truth_path(SAMPLES / f"{name}.mcap"))
    truth_b = pq.read_table(truth_path(regenerated[name]))
    assert truth_a.equals(truth_b)
    assert truth_a.schema.metadata == truth_b.schema.metadata
