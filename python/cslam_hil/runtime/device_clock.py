"""A sensor's own clock mapped onto the host's monotonic clock.

A device that stamps its data (a GNSS receiver's fix time, a DVL's time of validity) says
when it measured, to its clock. The host only knows when the bytes arrived: the
measurement time plus a delay that varies from message to message (serial transfer,
the device's own output scheduling, the host's scheduling). With the two stamps of every
message, ``arrival - device = offset + delay``, where ``offset`` is the (slowly drifting)
difference between the clocks and ``delay > 0``. The smallest ``arrival - device`` seen
over a recent window is the offset plus the smallest delay of that window, so

    t_host = device + min_window(arrival - device) - latency

is the measurement time on the host scale with the jitter of the delay removed, where
``latency`` is the configured fixed part of the delay (the fastest message's). The window
follows clock drift: a 20 ppm drift over a 30 s window is 0.6 ms.

A message whose ``arrival - device`` is farther than ``jump`` from the window's minimum is
timed by its arrival instead (counted): one such message is a stall of the host or the
link; three in a row are a jump of the device clock (a receiver resetting its time, a
stamp wrapping), and the window restarts at the third. Nothing here reads a clock.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

__all__ = ["DeviceClock", "DeviceClockStats"]

_JUMP_RUN = 3  # consecutive far messages that make a clock jump


@dataclass(slots=True)
class DeviceClockStats:
    """What the mapping did so far (reported in ``/health``)."""

    mapped: int = 0  # messages timed by their device stamp
    outliers: int = 0  # messages timed by arrival: too far from the mapping
    resets: int = 0  # device clock jumps: the window restarted
    last_delay_ns: int = 0  # arrival - device - offset of the last message (its jitter)


class DeviceClock:
    """Sliding-window minimum of ``arrival - device``; see the module docstring."""

    def __init__(self, window_ns: int, jump_ns: int) -> None:
        if window_ns <= 0:
            raise ValueError(f"window_ns must be > 0, got {window_ns}")
        if jump_ns <= 0:
            raise ValueError(f"jump_ns must be > 0, got {jump_ns}")
        self.window_ns = window_ns
        self.jump_ns = jump_ns
        # (arrival, arrival - device), values increasing from the front: the front is the
        # window's minimum (a monotonic queue, O(1) amortized per message).
        self._q: deque[tuple[int, int]] = deque()
        self._outside = 0  # consecutive messages far from the mapping
        self.stats = DeviceClockStats()

    @property
    def offset_ns(self) -> int | None:
        """The current ``min(arrival - device)``, None before the first message."""
        return self._q[0][1] if self._q else None

    def to_host(self, arrival_ns: int, device_ns: int) -> int | None:
        """The device stamp on the host scale (before subtracting the fixed latency), or
        None when the message is too far from the mapping (time it by its arrival)."""
        d = arrival_ns - device_ns
        q = self._q
        if q and abs(d - q[0][1]) > self.jump_ns:
            self.stats.outliers += 1
            self._outside += 1
            if self._outside >= _JUMP_RUN:
                q.clear()
                q.append((arrival_ns, d))
                self._outside = 0
                self.stats.resets += 1
            return None
        self._outside = 0
        while q and q[-1][1] >= d:
            q.pop()
        q.append((arrival_ns, d))
        while q[0][0] < arrival_ns - self.window_ns:
            q.popleft()
        offset = q[0][1]
        self.stats.mapped += 1
        self.stats.last_delay_ns = d - offset
        return device_ns + offset
