"""Sample stamps: device time where the device has a clock, host time otherwise, always monotonic.

A sample's stamp is its *sample time* (``header.stamp``), in UTC ns. The host receive time of the
bytes (``log_time``) is later than the sample time by the transport latency, which jitters (USB
adapters batch bytes for 16 ms, the OS schedules the reader late). Two cases:

- The device has a clock (``device_time_ns``): ``stamp = device_time + offset`` where ``offset`` is
  the smallest ``host - device`` seen (the least-delayed sample sets it), allowed to grow by at most
  ``drift`` s/s so the stamps follow a device clock that runs slow. A jump of the device clock by
  more than ``resync_s`` (a reset, a wrap the driver missed) re-anchors it.
- It has none: the samples completed by one read share that read's host time; they are spread back
  from it by the nominal period (``1 / rate_hz``, or the rate measured over the last seconds),
  read by read (a stamp depends on the samples' host times, not on how the reads were fed).

With ``device_clock`` the offset is fixed at the first sample (and at each re-anchoring): the
stamps keep the device's spacing exactly, however its clock runs against the host's (an emulator
replaying a session faster than real time; a device whose clock the user trusts more).

Either way a stamp is at least 1 ns after the previous one. Dropped samples are counted from gaps in
``seq`` when the protocol has one (the driver counts those, see ``ParserStats.dropped_samples``)
and otherwise from gaps in device time longer than 1.5 periods.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

from imulog.recorder.drivers.base import ImuSample


class Stamper:
    """Assigns monotonic UTC stamps (ns) to the samples of one device.

    ``rate_hz`` is the nominal rate if known (None: measured). ``drift`` bounds how fast the
    device-to-host offset may grow (s per s). ``resync_s``: a device-clock step larger than this
    re-anchors the offset.
    """

    def __init__(
        self,
        rate_hz: float | None = None,
        drift: float = 1e-3,
        resync_s: float = 2.0,
        device_clock: bool = False,
    ) -> None:
        self.nominal_period_ns = None if not rate_hz else 1e9 / rate_hz
        self.drift = 0.0 if device_clock else drift
        self.device_clock = device_clock
        self.resync_ns = int(resync_s * 1e9)
        self.offset_ns: int | None = None
        self.last_stamp_ns: int | None = None
        self.last_host_ns: int | None = None
        self.last_device_ns: int | None = None
        self.dropped = 0
        self.resyncs = 0
        self._period_ns: float | None = None  # estimated from device time
        self._arrivals: deque[tuple[int, int]] = deque()  # (host_ns, cumulative count)
        self._count = 0

    # -- rate -----------------------------------------------------------------------------------
    def period_ns(self) -> float | None:
        """The sample period in use (ns): nominal, else measured; None before it is known."""
        if self.nominal_period_ns:
            return self.nominal_period_ns
        if self._period_ns:
            return self._period_ns
        if len(self._arrivals) >= 2:
            (h0, c0), (h1, c1) = self._arrivals[0], self._arrivals[-1]
            if c1 > c0 and h1 > h0:
                return (h1 - h0) / (c1 - c0)
        return None

    def rate_hz(self) -> float | None:
        """Measured (or nominal) sample rate (Hz)."""
        period = self.period_ns()
        return None if not period else 1e9 / period

    def _arrived(self, host_ns: int, n: int) -> None:
        self._count += n
        self._arrivals.append((host_ns, self._count))
        while len(self._arrivals) > 2 and host_ns - self._arrivals[0][0] > 5_000_000_000:
            self._arrivals.popleft()

    # -- stamps ---------------------------------------------------------------------------------
    def stamp_batch(self, samples: Sequence[ImuSample]) -> list[int]:
        """Stamps (UTC ns) for the samples one ``parser.feed`` returned, in order.

        The samples that share a host time (one read) are spread back from it; a feed may
        return the samples of more than one read (a WitMotion run ends with the next run's first
        packet), each read on its own. So the stamps depend on the samples' host times only, not
        on how the reads were fed: ``imulog reparse`` gets them back from the recorded log times.
        """
        out: list[int] = []
        start = 0
        for end in range(1, len(samples) + 1):
            if end < len(samples) and samples[end].host_ns == samples[start].host_ns:
                continue
            out.extend(self._stamp_read(samples[start:end]))
            start = end
        return out

    def _stamp_read(self, samples: Sequence[ImuSample]) -> list[int]:
        """Stamps for the samples of one read (one host time), in order."""
        out = []
        n = len(samples)
        period = self.period_ns() or 0.0
        for i, sample in enumerate(samples):
            if sample.device_time_ns is not None:
                stamp = self._from_device(
                    sample.host_ns, sample.device_time_ns, count_drops=sample.seq is None
                )
            else:
                stamp = int(sample.host_ns - (n - 1 - i) * period)
            if self.last_stamp_ns is not None and stamp <= self.last_stamp_ns:
                stamp = self.last_stamp_ns + 1
            self.last_stamp_ns = stamp
            self.last_host_ns = sample.host_ns
            out.append(stamp)
        self._arrived(samples[-1].host_ns, n)
        return out

    def _from_device(self, host_ns: int, device_ns: int, count_drops: bool = True) -> int:
        lag = host_ns - device_ns
        last = self.last_device_ns
        if self.offset_ns is None or last is None:
            self.offset_ns = lag
        else:
            step = device_ns - last
            if step < 0 or step > self.resync_ns:
                self.resyncs += 1
                self.offset_ns = lag
            else:
                if count_drops:
                    self._count_drops(step)
                if not self.device_clock:
                    elapsed = max(host_ns - (self.last_host_ns or host_ns), 0)
                    self.offset_ns = min(self.offset_ns + int(self.drift * elapsed), lag)
        self.last_device_ns = device_ns
        return device_ns + self.offset_ns

    def _count_drops(self, step_ns: int) -> None:
        if step_ns <= 0:
            return
        period = self._period_ns
        if period is None:
            self._period_ns = float(step_ns)
            return
        if step_ns > 1.5 * period:
            self.dropped += max(round(step_ns / period) - 1, 0)
        else:  # follow the device's own period slowly
            self._period_ns = 0.99 * period + 0.01 * step_ns
