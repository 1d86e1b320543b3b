"""Puts sensor messages in measurement-time order before the estimator sees them.

Each message enters with its measurement time on the host monotonic time scale
(``time_ns``: the arrival stamp, corrected by the sensor's configured latency or mapped from
its device clock) and its arrival time. Sensors deliver with different delays, so a message
is held until no other sensor can still deliver something older:

- every sensor ``s`` has a configured ``max_delay_ns`` (how long after a measurement its data
  can arrive, transport and framing included); at host time ``now`` its *watermark* is
  ``max(latest time_ns seen from s, now - max_delay_ns)``: nothing older can still come;
- the oldest held message is released when its time is at or below the watermark of every
  other live sensor (sensors marked not live, e.g. silent past their timeout, do not hold
  others back), or when it has been held ``max_wait_ns`` (the bound on the wait).

Late-data policy (a message older than the last one already released, which the filter
cannot go back to): if it is late by at most ``late_tolerance_ns`` it is released at once
with its time raised to the last released time and counted as ``late_clamped`` (for the
inputs of a surface craft, a few milliseconds of skew cost less than the lost sample);
otherwise it is dropped and counted as ``late_dropped``. Decisions depend only on the order
of calls and the ``now`` values given, so a replay with recorded clocks reproduces them.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field
from typing import Generic, TypeVar

__all__ = ["Released", "ReorderBuffer", "ReorderOptions", "ReorderStats"]

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class ReorderOptions:
    """Bounds of the reorder buffer."""

    # A message is never held longer than this after it arrived, nanoseconds.
    max_wait_ns: int = 50_000_000
    # Lateness (behind the last released time) up to which late data is still used, ns.
    late_tolerance_ns: int = 20_000_000

    def validate(self) -> None:
        if self.max_wait_ns < 0:
            raise ValueError("max_wait_ns must be >= 0")
        if self.late_tolerance_ns < 0:
            raise ValueError("late_tolerance_ns must be >= 0")


@dataclass(slots=True)
class ReorderStats:
    """Counters of one buffer; monotonically increasing."""

    pushed: int = 0
    released_by_watermark: int = 0
    released_by_timeout: int = 0
    late_clamped: int = 0
    late_dropped: int = 0
    max_hold_ns: int = 0
    late_by_sensor: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Released(Generic[T]):
    """A message leaving the buffer, with the measurement time the estimator must use."""

    sensor: str
    time_ns: int
    item: T
    late: bool


@dataclass(order=True, slots=True)
class _Held(Generic[T]):
    time_ns: int
    seq: int
    arrival_ns: int = field(compare=False)
    sensor: str = field(compare=False)
    item: T = field(compare=False)


class ReorderBuffer(Generic[T]):
    """Time-ordering buffer over named sensors (see the module docstring for the rules)."""

    def __init__(self, max_delay_ns: dict[str, int], options: ReorderOptions | None = None):
        self.options = options if options is not None else ReorderOptions()
        self.options.validate()
        for name, delay in max_delay_ns.items():
            if delay < 0:
                raise ValueError(f"max_delay_ns[{name!r}] must be >= 0")
        self._max_delay_ns = dict(max_delay_ns)
        self._latest_ns: dict[str, int] = {}
        self._live: dict[str, bool] = dict.fromkeys(max_delay_ns, True)
        self._heap: list[_Held[T]] = []
        self._seq = 0
        self._released_ns: int | None = None
        self.stats = ReorderStats()

    def __len__(self) -> int:
        return len(self._heap)

    def set_live(self, sensor: str, live: bool) -> None:
        """Mark a sensor as delivering (holds others back) or silent (does not)."""
        self._require(sensor)
        self._live[sensor] = live

    def push(self, sensor: str, time_ns: int, arrival_ns: int, item: T) -> list[Released[T]]:
        """Add a message; returns it at once when it is late (clamped), else nothing.

        Call :meth:`pop_ready` after pushing to collect what has become releasable.
        """
        self._require(sensor)
        self.stats.pushed += 1
        previous = self._latest_ns.get(sensor)
        if previous is None or time_ns > previous:
            self._latest_ns[sensor] = time_ns
        if self._released_ns is not None and time_ns < self._released_ns:
            self.stats.late_by_sensor[sensor] = self.stats.late_by_sensor.get(sensor, 0) + 1
            if self._released_ns - time_ns <= self.options.late_tolerance_ns:
                self.stats.late_clamped += 1
                return [Released(sensor, self._released_ns, item, late=True)]
            self.stats.late_dropped += 1
            return []
        self._seq += 1
        heapq.heappush(self._heap, _Held(time_ns, self._seq, arrival_ns, sensor, item))
        return []

    def pop_ready(self, now_ns: int) -> list[Released[T]]:
        """Release, in time order, every held message that can no longer be overtaken."""
        out: list[Released[T]] = []
        while self._heap:
            top = self._heap[0]
            held_ns = now_ns - top.arrival_ns
            if held_ns >= self.options.max_wait_ns:
                self.stats.released_by_timeout += 1
            elif top.time_ns <= self._watermark(now_ns, exclude=top.sensor):
                self.stats.released_by_watermark += 1
            else:
                break
            heapq.heappop(self._heap)
            self.stats.max_hold_ns = max(self.stats.max_hold_ns, held_ns)
            self._released_ns = top.time_ns
            out.append(Released(top.sensor, top.time_ns, top.item, late=False))
        return out

    def flush(self) -> list[Released[T]]:
        """Release everything held, in time order (end of stream)."""
        out: list[Released[T]] = []
        while self._heap:
            top = heapq.heappop(self._heap)
            self._released_ns = top.time_ns
            out.append(Released(top.sensor, top.time_ns, top.item, late=False))
        return out

    def _watermark(self, now_ns: int, exclude: str) -> int:
        mark: int | None = None
        for name, delay in self._max_delay_ns.items():
            if name == exclude or not self._live[name]:
                continue
            bound = now_ns - delay
            latest = self._latest_ns.get(name)
            w = bound if latest is None or latest < bound else latest
            mark = w if mark is None or w < mark else mark
        return now_ns if mark is None else mark

    def _require(self, sensor: str) -> None:
        if sensor not in self._max_delay_ns:
            raise ValueError(f"unknown sensor {sensor!r}; configured: {sorted(self._max_delay_ns)}")
