"""ELM327: PID decoders from hex literals, reply parsing, the client against the emulator."""

from __future__ import annotations

import pytest

from imulog.recorder.references.elm327 import (
    INIT_COMMANDS,
    Elm327Client,
    Elm327Emulator,
    classify,
    decode_odometer,
    decode_speed,
    find_pid_data,
    reply_lines,
    supports,
)
from imulog.schemas import topics
from imulog.schemas.errors import DeviceError


def test_readme_vectors() -> None:
    assert decode_odometer(bytes.fromhex("00 01 E2 40")) == pytest.approx(12345.6e3)
    data = find_pid_data(reply_lines(b"410D32\r\r"), 0x0D)
    assert data is not None and decode_speed(data) == pytest.approx(50 / 3.6)
    lines = reply_lines(b"41 A6 00 01 E2 40 \r\r")
    assert decode_odometer(find_pid_data(lines, 0xA6)) == pytest.approx(12_345_600.0)


@pytest.mark.parametrize(
    "raw",
    [
        b"010D\r41 0D 32 \r\r",  # echo on, spaces on
        b"SEARCHING...\r410D32\r\r",
        b"\x00410D32\r\n\r\n",
        b"7E8 03 41 0D 32\r\r",  # headers on (11-bit CAN)
        b"18DAF11003410D32\r\r",  # 29-bit CAN header
        b"BUS INIT: ...OK\r410D32\r\r",
        b"410D32\r410D32\r\r",  # two ECUs
    ],
)
def test_speed_reply_forms(raw: bytes) -> None:
    data = find_pid_data(reply_lines(raw, "010D"), 0x0D)
    assert data == b"\x32"


@pytest.mark.parametrize(
    ("raw", "status"),
    [
        (b"NO DATA\r\r", "NO DATA"),
        (b"SEARCHING...\rUNABLE TO CONNECT\r\r", "UNABLE TO CONNECT"),
        (b"STOPPED\r\r", "STOPPED"),
        (b"?\r\r", "?"),
        (b"CAN ERROR\r\r", "CAN ERROR"),
        (b"BUFFER FULL\r\r", "BUFFER FULL"),
        (b"BUS INIT: ...ERROR\r\r", "UNABLE TO CONNECT"),
        (b"410D32\r\r", None),
    ],
)
def test_status_replies(raw: bytes, status: str | None) -> None:
    assert classify(reply_lines(raw)) == status


def test_bitmaps() -> None:
    assert supports(0x00080001, 0x00, 0x0D)
    assert not supports(0x00080001, 0x00, 0x0C)
    assert supports(0x04000000, 0xA0, 0xA6)
    assert not supports(0x04000000, 0x00, 0xA6)


def run(client: Elm327Client, emu: Elm327Emulator, steps: int, t0: int = 0):
    """Drive client and emulator: 10 ms per exchange; returns (commands, readings, end time)."""
    t, cmds, readings = t0, [], []
    for _ in range(steps):
        cmd = client.next_command(t)
        if cmd is None:
            t = max(t + 10_000_000, client.not_before_ns)
            continue
        assert cmd.endswith(b"\r") and cmd.strip()  # never an empty line
        cmds.append(cmd.decode().strip())
        t += 10_000_000
        reply = emu.feed(cmd)
        assert reply.endswith(b">")
        for i in range(0, len(reply), 3):  # the reply arrives in pieces
            readings += client.feed(reply[i : i + 3], t)
    return cmds, readings, t


def test_client_against_emulator() -> None:
    emu = Elm327Emulator(speed_mps=50 / 3.6, odometer_m=12_345_600.0)
    client = Elm327Client(odometer_every=5)
    cmds, readings, _ = run(client, emu, 40)
    assert cmds[: len(INIT_COMMANDS)] == list(INIT_COMMANDS)
    assert cmds[len(INIT_COMMANDS) : len(INIT_COMMANDS) + 2] == ["0100", "01A0"]
    speeds = [r for r in readings if r.topic == topics.OBD_SPEED]
    dist = [r for r in readings if r.topic == topics.ODOMETER]
    assert len(speeds) + len(dist) == len(readings)
    assert speeds and all(s.value == pytest.approx(50 / 3.6) for s in speeds)
    assert all(s.resolution == pytest.approx(1 / 3.6) for s in speeds)
    assert all(r.source == "obd" and r.stamp_ns == r.host_ns for r in readings)
    assert dist and dist[0].value == pytest.approx(12_345_600.0)
    assert dist[0].resolution == 100.0
    assert len(speeds) == 4 * len(dist) or len(speeds) - 4 * len(dist) < 5
    assert client.stats.errors == 0 and client.stats.timeouts == 0


def test_atz_is_followed_by_a_wait() -> None:
    client = Elm327Client(reset_wait_s=1.0)
    assert client.next_command(0) == b"ATZ\r"
    client.feed(b"ATZ\r\r\rELM327 v1.5\r\r>", 100)
    assert client.next_command(500_000_000) is None
    assert client.next_command(1_000_000_100) == b"ATE0\r"


def test_no_odometer_and_engine_off() -> None:
    emu = Elm327Emulator(speed_mps=10.0, odometer_supported=False, engine_on=False)
    client = Elm327Client(odometer_every=2, retry_s=0.5)
    cmds, readings, t = run(client, emu, 30)
    assert readings == [] and client.state == "bitmap00"  # asks 0100 again, slowly
    assert cmds.count("0100") >= 2
    emu.engine_on = True
    cmds, readings, _ = run(client, emu, 30, t)
    assert client.odometer_supported is False
    assert "01A6" not in cmds and "01A61" not in cmds
    assert readings and all(r.topic == topics.OBD_SPEED for r in readings)
    emu.engine_on = False
    _, readings, _ = run(client, emu, 5, t + 10**9)
    assert readings == [] and client.stats.no_data > 0


def test_reply_count_falls_back_when_refused() -> None:
    client = Elm327Client()
    client.state = "poll"
    client.odometer_supported = False
    assert client.next_command(0) == b"010D1\r"
    client.feed(b"?\r\r>", 1)
    assert client.next_command(2) == b"010D\r"
    assert client.feed(b"41 0D 64\r\r>", 3)[0].value == pytest.approx(100 / 3.6)


def test_stopped_and_errors_are_counted_and_polling_continues() -> None:
    client = Elm327Client(reply_count=False)
    client.state = "poll"
    client.odometer_supported = False
    replies = (b"STOPPED\r\r>", b"CAN ERROR\r\r>", b"BUFFER FULL\r\r>", b"NO DATA\r\r>")
    for k, reply in enumerate(replies):
        t = 10**10 * (k + 1)  # CAN ERROR waits retry_s before the next poll
        assert client.next_command(t) == b"010D\r"
        assert client.feed(reply, t) == []
    assert client.stats.errors == 3 and client.stats.no_data == 1
    assert client.next_command(10**11) == b"010D\r"


def test_speed_not_supported_raises() -> None:
    client = Elm327Client("/dev/ttyUSB1")
    client.state = "bitmap00"
    client.next_command(0)
    with pytest.raises(DeviceError, match="ttyUSB1.*0x0D"):
        client.feed(b"41 00 80 00 00 00\r\r>", 1)


def test_timeout_restarts_and_buffer_bounded() -> None:
    client = Elm327Client(max_reply=512)
    client.next_command(0)
    for _ in range(100):
        client.feed(b"x" * 100, 1)
        assert len(client.buf) <= 612
    assert client.deadline_ns is not None
    client.on_timeout(client.deadline_ns + 1)
    assert client.stats.timeouts == 1
    assert client.next_command(client.deadline_ns or 10**10) == b"ATZ\r"


def test_emulator_behaviour() -> None:
    emu = Elm327Emulator(speed_mps=27.9 / 3.6)
    assert emu.feed(b"ATZ\r") == b"ATZ\r\n\r\nELM327 v1.5\r\n\r\n>"
    assert emu.feed(b"ATE0\r").endswith(b"OK\r\n\r\n>")
    assert emu.feed(b"ATL0\r") == b"OK\r\r>"
    assert emu.feed(b"010D\r") == b"SEARCHING...\r41 0D 1C \r\r>"
    assert emu.feed(b"\r") == b"41 0D 1C \r\r>"  # a bare CR repeats the last command
    emu.feed(b"ATS0\r")
    assert emu.feed(b"01 0D\r") == b"410D1C\r\r>"
    assert emu.feed(b"ATXYZ\r") == b"?\r\r>"
    assert emu.feed(b"0100\r") == b"4100" + b"00080001" + b"\r\r>"
