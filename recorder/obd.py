"""The ELM327 runner: owns the adapter's port, writes what the sans-I/O client asks for, queues
what it reads and the readings the client makes of it.

An ELM327 is request/response, so unlike the IMU its runner must write; it still never interprets a
byte itself (:class:`imulog.recorder.references.Elm327Client` does). Polls are spaced at least
``min_interval_s`` apart (an adapter on CAN answers 5-20 queries a second; a faster emulator must
not flood the file). A vanished port is reopened with backoff like any other
(:class:`~imulog.recorder.ports.PortReader`), and the adapter is initialised again.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import serial

from imulog.recorder.ports import MAX_READ, Chunk, PortReader
from imulog.schemas.errors import DeviceError


class ObdFailed:
    """The adapter (or the car) cannot give speed: ``reason``. The OBD runner stops; the
    recording goes on."""

    def __init__(self, port: str, reason: str) -> None:
        self.port = port
        self.reason = reason


class ObdPoller(PortReader):
    """Polls an ELM327 on ``spec`` until ``stop`` is set (see the module docstring).

    ``sink`` receives :class:`Chunk` (raw replies), the client's
    :class:`~imulog.recorder.references.Reading` objects, :class:`PortLost`/:class:`PortRestored`
    and :class:`ObdFailed`.
    """

    def __init__(
        self,
        spec: str,
        sink: Callable[[Any], None],
        stop: Any,
        *,
        baudrate: int = 38400,
        min_interval_s: float = 0.05,
        client_options: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(spec, sink, stop, baudrate=baudrate, name=f"obd {spec}", **kwargs)
        self.min_interval_ns = int(min_interval_s * 1e9)
        self.client_options = client_options or {}
        self.client: Any = None

    def _new_client(self) -> Any:
        from imulog.recorder.references import Elm327Client

        return Elm327Client(self.spec, **self.client_options)

    def _run(self) -> None:
        if self.port is None:
            self.open_first()
        self.client = self._new_client()
        last_sent = 0
        while not self.stop.is_set():
            port = self.port
            assert port is not None
            now = self.clock.now()
            try:
                if now - last_sent >= self.min_interval_ns:
                    cmd = self.client.next_command(now)
                    if cmd:
                        port.write(cmd)
                        last_sent = now
                data = port.read(min(max(port.in_waiting, 1), MAX_READ))
            except (serial.SerialException, OSError) as err:
                if not self._recover(err):
                    return
                self.client = self._new_client()
                continue
            host_ns = self.clock.now()
            if data:
                self.bytes_read += len(data)
                self.sink(Chunk(self.spec, host_ns, data))
                try:
                    readings = self.client.feed(data, host_ns)
                except DeviceError as err:
                    self.sink(ObdFailed(self.spec, err.reason))
                    return
                for reading in readings:
                    self.sink(reading)
            deadline = self.client.deadline_ns
            if deadline is not None and host_ns > deadline:
                self.client.on_timeout(host_ns)


__all__ = ["ObdFailed", "ObdPoller"]
