"""The only place in cslam-hil that reads a clock.

Everything else receives :class:`~cslam_hil.messages.Stamp` values or asks a :class:`Clock`.
Live, :class:`WallClock` reads the host's monotonic and UTC clocks. In a replay,
:class:`ReplayClock` returns the stamps that were recorded, set by the replay driver before
each recorded event is fed, so every decision the runtime takes from time (reorder release,
timeouts, publish rate) happens exactly as it did live.
"""

from __future__ import annotations

import time
from typing import Protocol

from cslam_hil.messages import Stamp

__all__ = ["Clock", "ReplayClock", "WallClock"]


class Clock(Protocol):
    """Source of host time: monotonic (ordering, latency, timeouts) and UTC (log times)."""

    def now(self) -> Stamp:
        """Both host clocks, read together."""
        ...

    def monotonic_ns(self) -> int:
        """Host monotonic time alone (cheaper; for latency measurements and sleeps)."""
        ...


class WallClock:
    """The host's CLOCK_MONOTONIC and CLOCK_REALTIME."""

    def now(self) -> Stamp:
        return Stamp(host_mono_ns=time.monotonic_ns(), host_utc_ns=time.time_ns())

    def monotonic_ns(self) -> int:
        return time.monotonic_ns()


class ReplayClock:
    """Time as it was recorded: it only moves when the replay driver sets it.

    Setting a time earlier than the current one is refused (a recorded log is replayed in
    its recorded event order, so a step back means a corrupt log or a driver bug).
    """

    def __init__(self, start: Stamp | None = None) -> None:
        self._now = start if start is not None else Stamp(host_mono_ns=0, host_utc_ns=0)

    def set(self, stamp: Stamp) -> None:
        if stamp.host_mono_ns < self._now.host_mono_ns:
            raise ValueError(
                f"replay clock cannot go back: {stamp.host_mono_ns} < {self._now.host_mono_ns}"
            )
        self._now = stamp

    def now(self) -> Stamp:
        return self._now

    def monotonic_ns(self) -> int:
        return self._now.host_mono_ns
