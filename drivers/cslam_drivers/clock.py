"""The clock a source stamps arrivals with.

Only the runtime's clock module reads the host clocks; it is passed to sources, so a replay
can substitute recorded time and reproduce a run exactly. Anything with a ``now()`` returning
a :class:`~cslam_hil.messages.Stamp` (host monotonic and host UTC nanoseconds read at the same
instant) fits.
"""

from __future__ import annotations

from typing import Protocol

from cslam_hil.messages import Stamp

__all__ = ["Clock"]


class Clock(Protocol):
    """Reads the host clocks: ``now().host_mono_ns`` and ``now().host_utc_ns``."""

    def now(self) -> Stamp:
        """Both host clocks read at (as near as possible) the same instant."""
        ...
