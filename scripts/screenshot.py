"""Remake the README's screenshots of the rerun views with rerun's own headless viewer.

    python scripts/screenshot.py                 # docs/images/drive_view.png, folder_view.png,
                                                 #   ins_drive_view.png, comma2k19_view.png,
                                                 #   live_view.png
    python scripts/screenshot.py --only comma2k19_view   # just that one

It processes ``samples/`` (the paper's calibration and three drives, simulated, and the real
comma2k19 minute: the README's main job) into a temporary folder with the default parameters,
saves the view of ``drive_40kmh``, of the real minute and of the whole folder as
``.rrd`` files exactly as ``imulog view OUT/drive_40kmh --save FILE.rrd`` does, opens each in a
headless viewer (``rerun.experimental.ViewerClient.spawn(headless=True)``) and writes what the
viewer paints (1920x1080) as PNG.

``ins_drive_view.png`` is the VehSense real trip (``../shared/realdata``, imported with its
mapping in ``mappings/``) processed with ``--method ins``: the same view, opened on its last
``INS_WINDOW_S`` (stop-and-go driving, where the +-2 sigma bands are wide enough to read at a
glance; the view itself opens on the whole drive). Without that data it is left as it is.

``comma2k19_view.png`` is the real highway minute (``samples/real/``). ``live_view.png`` is ``imulog record --view`` 25 s
into a recording: the first 25 s of ``samples/drive_40kmh.mcap`` given to the live view as the
recorder gives it frames (its velocity plot waits for 10 s at rest, then starts).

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
from imulog.recorder.offline.csv_session import import_csv
from imulog.schemas import topics
from imulog.schemas.reader import read_session
from imulog.schemas.writer import write_session
from imulog.viewers import drive
from imulog.viewers.blueprint import drive_blueprint
from imulog.viewers.live import LiveView
from imulog.viewers.results import load_drive_folder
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
#: The real drive of comma2k19_view.png, in samples/real/.
REAL_DRIVE = "comma2k19_rav4_seg40.mcap"
#: How far into the recording live_view.png is (s).
LIVE_S = 25.0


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
    data = load_drive_folder(tmp / "ins_out" / "vehsense")
    layout = dataclasses.replace(data.layout(), window_s=INS_WINDOW_S)
    with Output(
        Target.save(rrd), drive.APPLICATION_ID, data.drive_id, drive_blueprint(layout)
    ) as out:
        drive.log_drive(out.rec, data)
    return True


def save_live(session_path: Path, rrd: Path) -> None:
    """The live view ``imulog record --view`` shows ``LIVE_S`` into a recording of
    ``session_path``: its first ``LIVE_S`` of frames given to a :class:`LiveView` in the
    recorder's batches (0.1 s), saved as ``rrd``."""
    session = read_session(session_path)
    imu = session.imu
    end = int(imu.stamp_ns[0] + LIVE_S * 1e9)
    keep = imu.stamp_ns <= end
    stamp, force, rate = imu.stamp_ns[keep], imu.specific_force[keep], imu.angular_rate[keep]
    live = LiveView(session_path.stem, Target.save(rrd), period_s=3600.0)  # flushed by hand
    step = max(int(round(0.1 * len(stamp) / LIVE_S)), 1)
    for k in range(0, len(stamp), step):
        live.add_frames(stamp[k : k + step], force[k : k + step], rate[k : k + step])
        live.flush()
    speed = session.speed.get(topics.SPEEDOMETER)
    if speed is not None:
        sel = speed.stamp_ns <= end
        live.add_speed(topics.SPEEDOMETER, speed.stamp_ns[sel], speed.speed[sel])
    live.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=Path, default=REPO / "samples")
    parser.add_argument("--drive", default="drive_40kmh", help="drive id below the samples")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "images")
    parser.add_argument(
        "--realdata",
        type=Path,
        default=REPO.parent / "shared" / "realdata",
        help="folder holding the real drive of ins_drive_view.png",
    )
    parser.add_argument(
        "--only",
        action="append",
        metavar="NAME",
        help="make only this screenshot (its file name without .png; again for more)",
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="imulog-screenshot-") as tmp:
        results = Path(tmp) / "out"
        # what the README's main job makes: the paper's sessions and the real minute
        report = process_folder(args.samples.resolve(), results)
        if report.failed:
            print(f"error: {report.failed[0].path}: {report.failed[0].reason}", file=sys.stderr)
            return 1
        shots = [
            (results / args.drive, args.out / "drive_view.png"),
            (results, args.out / "folder_view.png"),
        ]
        files = []
        wanted = set(args.only or ())

        def want(png: Path) -> bool:
            return not wanted or png.stem in wanted

        for path, png in shots:
            if want(png):
                rrd = Path(tmp) / f"{png.stem}.rrd"
                view(path, Target.save(rrd))
                files.append((rrd, png))
        rrd = Path(tmp) / "ins_drive_view.rrd"
        png = args.out / "ins_drive_view.png"
        if want(png) and save_ins_drive(args.realdata / INS_DRIVE, Path(tmp), rrd):
            files.append((rrd, png))
        png = args.out / "comma2k19_view.png"
        real = results / "real" / Path(REAL_DRIVE).stem
        if want(png) and real.is_dir():
            rrd = Path(tmp) / f"{png.stem}.rrd"
            view(real, Target.save(rrd))
            files.append((rrd, png))
        png = args.out / "live_view.png"
        rrd = Path(tmp) / "live_view.rrd"
        if want(png):
            save_live(args.samples / f"{args.drive}.mcap", rrd)
            files.append((rrd, png))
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
