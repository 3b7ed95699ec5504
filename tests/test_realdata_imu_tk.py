"""IMU-TK Xsens multi-position recording (shared/realdata): static poses and the Tedaldi et al.
(ICRA 2014) calibration, held against the README's interval list, offsets and g."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import REPO, SHARED

from imulog.cli.main import cli
from imulog.pipeline import columns as cols
from imulog.pipeline.calibration import Calibration
from imulog.pipeline.multiposition import calibrate_session_multiposition
from imulog.recorder.offline.csv_session import import_csv
from imulog.schemas.writer import write_session

DATA = SHARED / "realdata" / "imu_tk_xsens_multiposition"
MAPPING = REPO / "mappings" / "imu_tk_xsens_multiposition.toml"
pytestmark = pytest.mark.skipif(
    not DATA.is_dir(),
    reason=f"{DATA} not found: the shared real recordings are not beside the repository",
)

G_IMU_TK = 9.81744  # README: gravity magnitude of IMU-TK's example
#: README "Segments": the poses after the initial rest (0-52 s), in seconds
README_POSES = [
    (55, 64),
    (68, 76),
    (80, 89),
    (93, 103),
    (106, 113),
    (117, 125),
    (129, 135),
    (139, 147),
    (153, 161),
    (165, 172),
    (177, 188),
    (193, 204),
    (208, 212),
    (216, 221),
    (225, 231),
    (235, 239),
    (245, 251),
    (255, 261),
    (267, 276),
    (280, 285),
    (290, 296),
    (304, 310),
    (316, 322),
    (327, 336),
    (340, 347),
    (351, 358),
    (362, 371),
    (375, 387),
    (393, 402),
    (406, 414),
    (417, 426),
    (431, 442),
    (446, 457),
    (461, 468),
    (475, 483),
    (488, 494),
    (498, 508),
]
NOMINAL = 0.00025 * 9.80665  # the mapping's nominal m/s^2 per count


@pytest.fixture(scope="module")
def result():
    return calibrate_session_multiposition(import_csv(MAPPING, DATA), gravity=G_IMU_TK)


def test_static_poses_match_readme(result) -> None:
    t = result.intervals
    mid = (t[cols.START_NS].to_numpy() + t[cols.END_NS].to_numpy()) / 2e9
    assert len(README_POSES) == 37
    assert t.num_rows == 38  # the initial rest + 37 poses
    assert mid[0] < 52 and t[cols.DURATION_S][0].as_py() > 45
    for a, b in README_POSES:
        assert np.sum((mid > a - 1) & (mid < b + 1)) == 1, (a, b)


def test_magnitude_is_g_in_every_pose(result) -> None:
    assert result.rms_before > 0.3  # the raw counts' offsets: magnitudes differ between poses
    assert result.rms_after < 0.005
    assert np.abs(result.residual_after).max() < 0.02


def test_offsets_near_readme(result) -> None:
    """README: per-axis offsets about +350, +520 and -500 counts from 32768."""
    offset_counts = result.bias / NOMINAL
    np.testing.assert_allclose(offset_counts, [350, 520, -500], atol=120)
    # README: 1 g is roughly 3600-4600 counts away from 32768 on each axis
    counts_per_g = G_IMU_TK / (result.scale * NOMINAL)
    assert np.all((counts_per_g > 3600) & (counts_per_g < 4600))


def test_calibrate_cli_multiposition(tmp_path) -> None:
    """``imulog calibrate --method multiposition --gravity``: the README's 38 static intervals (the
    initial rest and 37 poses), the residual before and after, and a file ``process`` accepts."""
    path = tmp_path / "imu_tk.mcap"
    write_session(path, import_csv(MAPPING, DATA))
    out = tmp_path / "cal.json"
    result = CliRunner().invoke(
        cli,
        [
            "calibrate",
            str(path),
            "--method",
            "multiposition",
            "--gravity",
            str(G_IMU_TK),
            "-o",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "38 static poses" in result.output and f"g = {G_IMU_TK:.6f}" in result.output
    after = float(result.output.split("), after ")[1].split()[0])
    assert after < 0.005
    cal = Calibration.load_file(out)
    assert cal.method == "multi-position" and cal.has_matrix
    np.testing.assert_allclose(cal.matrix_bias / NOMINAL, [350, 520, -500], atol=120)
