"""Remake the README's screenshots of the rerun views with rerun's own headless viewer.

    python scripts/screenshot.py                 # docs/images/drive_view.png, folder_view.png,
                                                 #   ins_drive_view.png

It processes ``samples/`` (the paper's calibration and three drives, simulated) into a temporary
folder with the default parameters, saves the view of ``drive_40kmh`` and of the whole folder as
``.rrd`` files exactly as ``imulog view OUT/drive_40kmh --save FILE.rrd`` does, opens each in a
headless viewer (``rerun.experimental.ViewerClient.spawn(headless=True)``) and writes what the
viewer paints (1920x1080) as PNG.

``ins_drive_view.png`` is the VehSense real trip (``../shared/realdata``, imported with its
mapping in ``mappings/``) processed with ``--method ins``: the same view, opened on its last
``INS_WINDOW_S`` (stop-and-go driving, where the +-2 sigma bands are wide enough to read at a
glance; the view itself opens on the whole drive). Without that data it is left as it is.

The headless viewer renders with Vulkan; without a GPU it needs a software rasteriser, on Debian
or Ubuntu ``apt-get install -y mesa-vulkan-drivers`` (Mesa's lavapipe). Without it the viewer
stops at startup with "No graphics adapter was found".
"""

from __future__ import annotations

import argparse
import dataclasses
import socket
import sys
import tempfile
import time
from pathlib import Path

from rerun.experimental import ViewerClient

from imulog.pipeline.params import Params
from imulog.pipeline.runner import process_folder
from imulog.recorder.csv_import import import_csv
from imulog.schemas.writer import write_session
from imulog.viewers import drive
from imulog.viewers.blueprint import drive_blueprint
from imulog.viewers.spawn import Output, Target
from imulog.viewers.view import view

REPO = Path(__file__).resolve().parents[1]
#: Seconds to wait for a recording to load, then for the viewer to settle (fonts, layout).
LOAD_TIMEOUT_S = 30.0
SETTLE_S = 3.0
#: The real drive of ins_drive_view.png (a folder of ../shared/realdata, and its mapping).
INS_DRIVE = "vehsense_phone_obd_2018-08-04"
#: The span of it the screenshot opens on (s since its first sample).
INS_WINDOW_S = (360.0, 585.0)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def screenshot(client: ViewerClient, rrd: Path, png: Path) -> None:
    """Open ``rrd`` in the viewer alone, wait until it is loaded, and save what it shows."""
    if client.get_state().recordings:
        client.close("all")
    client.open(str(rrd))
    deadline = time.monotonic() + LOAD_TIMEOUT_S
    while client.get_state().loading and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(SETTLE_S)
    state = client.get_state()
    problems = [f"{v.name}: {r.summary}" for v in state.views for r in v.reports]
    if problems:
        print(f"warning: {rrd.name}: " + "; ".join(problems), file=sys.stderr)
    png.parent.mkdir(parents=True, exist_ok=True)
    png.write_bytes(client.take_screenshot())
    print(f"wrote {png} ({len(state.views)} views)")


def save_ins_drive(data_dir: Path, tmp: Path, rrd: Path) -> bool:
    """Import the real drive in ``data_dir`` with its mapping, process it with ``--method ins``
    and save its view, opened on ``INS_WINDOW_S``, as ``rrd``; ``False`` when the data is not
    here."""
    mapping = REPO / "mappings" / f"{INS_DRIVE}.toml"
    if not data_dir.is_dir() or not mapping.is_file():
        print(f"note: {data_dir} not found: ins_drive_view.png left as it is", file=sys.stderr)
        return False
    sessions = tmp / "ins"
    sessions.mkdir()
    write_session(sessions / "vehsense.mcap", import_csv(mapping, data_dir))
    report = process_folder(sessions, tmp / "ins_out", Params(method="ins"))
    if report.failed:
        print(f"error: {report.failed[0].path}: {report.failed[0].reason}", file=sys.stderr)
        return False
    data = drive.load_drive_folder(tmp / "ins_out" / "vehsense")
    layout = dataclasses.replace(data.layout(), window_s=INS_WINDOW_S)
    with Output(Target.save(rrd), drive.APPLICATION_ID, data.drive_id,
                drive_blueprint(layout)) as out:  # fmt: skip
        drive.log_drive(out.rec, data)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=Path, default=REPO / "samples")
    parser.add_argument("--drive", default="drive_40kmh", help="drive id below the samples")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "images")
    parser.add_argument("--realdata", type=Path, default=REPO.parent / "shared" / "realdata",
                        help="folder holding the real drive of ins_drive_view.png")  # fmt: skip
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="imulog-screenshot-") as tmp:
        results = Path(tmp) / "out"
        simulated = Path(tmp) / "in"  # the simulated paper sessions only, not samples/real/
        simulated.mkdir()
        for session in sorted(args.samples.resolve().glob("*.mcap")):
            (simulated / session.name).symlink_to(session)
        report = process_folder(simulated, results)
        if report.failed:
            print(f"error: {report.failed[0].path}: {report.failed[0].reason}", file=sys.stderr)
            return 1
        shots = [(results / args.drive, args.out / "drive_view.png"),
                 (results, args.out / "folder_view.png")]  # fmt: skip
        files = []
        for path, png in shots:
            rrd = Path(tmp) / f"{png.stem}.rrd"
            view(path, Target.save(rrd))
            files.append((rrd, png))
        rrd = Path(tmp) / "ins_drive_view.rrd"
        if save_ins_drive(args.realdata / INS_DRIVE, Path(tmp), rrd):
            files.append((rrd, args.out / "ins_drive_view.png"))
        for rrd, png in files:
            # a viewer each: a viewer keeps the layout of the first recording of an application
            # id it has seen (rerun's active blueprint), and the drives' layouts differ
            client = ViewerClient.spawn(headless=True, port=free_port(), hide_welcome_screen=True)
            try:
                screenshot(client, rrd, png)
            finally:
                client.quit()
    return 0


if __name__ == "__main__":
    sys.exit(main())
