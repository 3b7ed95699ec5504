"""The reference sources through real ptys: an ELM327 adapter and an NMEA GPS emulated from a
session's speed, recorded next to the IMU into the same file."""

from __future__ import annotations

import numpy as np
from recorder_support import ThreadedRecording, emulator_for, synthetic_session, wait_until

from imulog.recorder.recording import RecordConfig
from imulog.recorder.simulation.emulator import ElmResponder, Emulator, nmea_frames, speed_at
from imulog.schemas import topics
from imulog.schemas.reader import read_session

KNOT = 1852.0 / 3600.0


def _ramp(session):
    """Speed ramping 0 -> 30 m/s over the session."""
    t = session.imu.stamp_ns[[0, -1]]
    return t, np.array([0.0, 30.0])


def test_obd_and_gps_sources(tmp_path):
    session = synthetic_session(n=600)  # 10 s of session, 1 s at 10x
    track = _ramp(session)
    imu = emulator_for("imucsv", session, rate=10.0)
    gps_frames = nmea_frames(session, track, rate_hz=2.0)
    gps = Emulator(gps_frames, rate=10.0)
    gps.start_serving()
    elm = ElmResponder(track, int(session.imu.stamp_ns[0]), odometer_km=12345.6)
    obd = Emulator([], rate=10.0, responder=elm)
    obd.start_serving()
    out = tmp_path / "refs.mcap"
    try:
        config = RecordConfig(
            output=out,
            device=imu.address,
            protocol="imucsv",
            gps=gps.address,
            obd=obd.address,
            obd_options={"reset_wait_s": 0.05, "odometer_every": 5},
        )
        with ThreadedRecording(config) as rec:
            wait_until(lambda: gps.done.is_set() and imu.done.is_set(), 10, "IMU and GPS sent")
            wait_until(lambda: rec.recorder.sink.last_speed is not None, 5, "a speed reading")
            rec.stop()
    finally:
        for emu in (imu, gps, obd):
            emu.stop()
    assert rec.error is None, rec.error
    got = read_session(out)
    assert len(got.imu) == len(session.imu)

    # GPS: one reading per RMC epoch (VTG attached to it), the speed sent in knots (3 decimals).
    gps_speed = got.speed[topics.GPS_SPEED]
    sent = np.array(
        [max(speed_at(track, int(session.imu.stamp_ns[0]) + t), 0.0) for t, _ in gps_frames]
    )
    assert len(gps_speed) == len(sent)
    np.testing.assert_allclose(gps_speed.speed, sent, atol=0.0005 * KNOT + 1e-9)
    assert set(gps_speed.source) == {"gps"}

    # OBD: whole km/h of the ramp, never decreasing, resolution 1 km/h; the odometer in 0.1 km.
    obd_speed = got.speed[topics.OBD_SPEED]
    assert len(obd_speed) >= 5
    kmh = obd_speed.speed * 3.6
    np.testing.assert_allclose(kmh, np.round(kmh), atol=1e-9)
    assert np.all(np.diff(kmh) >= 0) and kmh.max() <= 108.0 + 1e-9
    np.testing.assert_allclose(obd_speed.resolution, 1 / 3.6)
    assert np.all(np.diff(obd_speed.stamp_ns) > 0)
    odo = got.distance[topics.ODOMETER]
    assert len(odo) >= 1
    assert np.all((odo.distance >= 12_345_600.0) & (odo.distance < 12_345_600.0 + 400.0))
    np.testing.assert_allclose(odo.resolution, 100.0)
    # Raw bytes of every port are kept, named by port.
    raw_ports = set(read_session(out, raw_bytes=True).raw_bytes.port)
    assert raw_ports == {imu.address, gps.address, obd.address}
