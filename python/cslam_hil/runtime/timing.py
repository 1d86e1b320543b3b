"""When a measurement was taken, and how long its estimate took to leave.

A message carries the host stamps of the read that completed it. The time the filter uses
is the arrival minus the sensor's configured latency; a sensor timed by its own clock
(``time_source = "device"``) gets its device stamp mapped onto the host clock instead
(device_clock.py), when it has one that agrees with the mapping. Several frames of one read
(a FOG read every few ms) were measured one nominal sample period apart, the last one
just before the read returned: spacing them by ``1 / rate_hz`` de-jitters a sensor without
a clock of its own.

:class:`LatencyMeter` measures, when asked to, the time from a measurement's arrival to
its estimate having left (the outputs' send); it reads a clock, so nothing it measures
feeds back into the state.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from cslam_hil.config import SensorConfig
from cslam_hil.messages import GpsErrorEstimate, GpsFix, Message
from cslam_hil.runtime.device_clock import DeviceClock

__all__ = ["LatencyMeter", "MeasurementTiming", "device_stamp"]


def device_stamp(m: Message) -> int | None:
    """The stamp a device put on a message, on one scale per sensor: a GNSS sentence's
    UTC time of day (fixes and error estimates of an epoch share it; the date comes only
    with some sentences, and the wrap at midnight is a clock jump to the mapping),
    otherwise ``device_ns``."""
    if isinstance(m, (GpsFix, GpsErrorEstimate)) and m.time_of_day_ns is not None:
        return m.time_of_day_ns
    return m.device_ns


class MeasurementTiming:
    """Measurement times of the configured sensors (see the module docstring)."""

    def __init__(self, sensors: Mapping[str, SensorConfig]) -> None:
        self.latency_ns = {n: int(s.latency_ms * 1e6) for n, s in sensors.items()}
        # Sensors timed by their own clock (time_source = "device").
        self.clocks: dict[str, DeviceClock] = {
            n: DeviceClock(int(s.clock_window_s * 1e9), int(s.clock_jump_ms * 1e6))
            for n, s in sensors.items()
            if s.time_source == "device"
        }
        self.spacing_ns = {
            n: int(1e9 / s.rate_hz) if s.rate_hz > 0 else 0 for n, s in sensors.items()
        }

    def times(self, sensor: str, inputs: Sequence[Message], spacing_ns: int) -> list[int]:
        """The measurement time of each of one read's ``inputs``, ``spacing_ns`` apart."""
        latency = self.latency_ns[sensor]
        n = len(inputs)
        clock = self.clocks.get(sensor)  # None: timed by arrival (the 1 kHz FOG's case)
        if n == 1 and clock is None:  # the common case, a read's one input
            return [inputs[0].host_mono_ns - latency]
        out = [
            msg.host_mono_ns - latency - (n - 1 - i) * spacing_ns for i, msg in enumerate(inputs)
        ]
        if clock is not None:
            for i, msg in enumerate(inputs):
                device_ns = device_stamp(msg)
                mapped = None if device_ns is None else clock.to_host(msg.host_mono_ns, device_ns)
                if mapped is not None:
                    out[i] = mapped - latency
        return out

    def status(self) -> dict[str, Any]:
        """The device clock mappings, for ``/health`` (empty without such sensors)."""
        return {
            name: {
                "offset_ns": c.offset_ns,
                "last_delay_ms": c.stats.last_delay_ns / 1e6,
                "mapped": c.stats.mapped,
                "outliers": c.stats.outliers,
                "resets": c.stats.resets,
            }
            for name, c in self.clocks.items()
        }


class LatencyMeter:
    """Arrival -> estimate sent, per trigger sensor, in ns (``clock``: host monotonic)."""

    def __init__(self, clock: Callable[[], int]) -> None:
        self.clock = clock
        self.latencies_ns: dict[str, list[int]] = {}

    def sent(self, trigger: str, trigger_mono_ns: int) -> None:
        self.latencies_ns.setdefault(trigger, []).append(self.clock() - trigger_mono_ns)
