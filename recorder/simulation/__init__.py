"""imulog.recorder.simulation: physically consistent sessions with known truth.

Conventions: vehicle frame x forward, y left, z up; the sensor frame is the vehicle frame turned
by the mounting rotation (columns: the sensor axes in the vehicle frame). SI units (m/s^2, rad/s,
m/s, m, T); times int64 ns since the Unix epoch (UTC). The accelerometer reports specific force:
+g on an axis that points up.

``simulate_calibration``, ``simulate_drive`` and ``simulate_paper`` are pure and return
:class:`SimulatedSession` objects; ``simulate(scenario, ...)`` picks one by name (for the CLI and
the device emulators); ``write_simulation`` writes one to ``<path>`` and ``<path>.truth.parquet``.
Drives on real roads (turns, hills, grade steps, bank, body pitch and roll, any mounting, long
drives with few stops) are :class:`DriveOptions` fields; ``ROAD_CASES`` / ``road_case`` name the
cases the ``ins`` method is tested on. The 3-D kinematics are in :mod:`.kinematics`, the road in
:mod:`.road`.
"""

from imulog.recorder.simulation.cases import ROAD_CASES, road_case
from imulog.recorder.simulation.drive_profile import drive_profile
from imulog.recorder.simulation.options import CalibrationOptions, Common, DriveOptions
from imulog.recorder.simulation.output import read_truth, truth_path, write_simulation
from imulog.recorder.simulation.references import ReferenceParameters
from imulog.recorder.simulation.scenarios import (
    PAPER_DRIVES,
    ROAD_TRUTH_COLUMNS,
    TRUTH_COLUMNS,
    TRUTH_METADATA_KEY,
    SimulatedSession,
    paper_drive_name,
    simulate,
    simulate_calibration,
    simulate_drive,
    simulate_paper,
)
from imulog.recorder.simulation.sensor_model import SensorParameters

__all__ = [
    "PAPER_DRIVES",
    "ROAD_CASES",
    "ROAD_TRUTH_COLUMNS",
    "TRUTH_COLUMNS",
    "TRUTH_METADATA_KEY",
    "CalibrationOptions",
    "Common",
    "DriveOptions",
    "ReferenceParameters",
    "SensorParameters",
    "SimulatedSession",
    "drive_profile",
    "paper_drive_name",
    "read_truth",
    "road_case",
    "simulate",
    "simulate_calibration",
    "simulate_drive",
    "simulate_paper",
    "truth_path",
    "write_simulation",
]
