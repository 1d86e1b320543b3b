"""Per-sensor health: rate, age of the last message, parse errors, resyncs, timeouts.

The monitor is fed by the fusion loop (bytes and messages as they arrive, the decoders'
counters, transport open/close events) and evaluated on every tick. A sensor silent past
its timeout, or whose transport is closed, is not OK; when a sensor the estimate depends on
(GPS for absolute position, the velocity and yaw sources for dead reckoning) is not OK the
estimate is *degraded* and the reason says what that means ("gps0 silent for 3.2 s: dead
reckoning"). State changes come back from :meth:`HealthMonitor.evaluate` as events, which
the daemon logs, records and sends as MAVLink STATUSTEXT.

All times are host monotonic nanoseconds handed in by the caller (see runtime/clock.py).
"""

from __future__ import annotations

import enum
from collections import deque
from dataclasses import dataclass, field

from cslam_drivers.framing import DecoderStats
from cslam_hil.runtime.consistency import NisMonitor

__all__ = ["HealthChange", "HealthMonitor", "SensorHealth", "SensorState"]

_RATE_WINDOW_NS = 2_000_000_000


class SensorState(enum.Enum):
    WAITING = "waiting"  # configured, nothing decoded yet
    OK = "ok"
    SILENT = "silent"  # no message for longer than the timeout
    DISCONNECTED = "disconnected"  # transport closed or failed (unplugged, connection lost)


@dataclass(slots=True)
class SensorHealth:
    """What the monitor knows about one sensor."""

    name: str
    role: str
    timeout_ns: int
    state: SensorState = SensorState.WAITING
    messages: int = 0
    bytes_in: int = 0
    parse_errors: int = 0
    resyncs: int = 0
    skipped_bytes: int = 0
    timeouts: int = 0  # transitions into SILENT
    disconnects: int = 0
    late_dropped: int = 0
    last_message_ns: int | None = None
    connected: bool = True
    _arrivals: deque[int] = field(default_factory=deque)

    def rate_hz(self, now_ns: int) -> float:
        """Messages per second over the last two seconds."""
        while self._arrivals and now_ns - self._arrivals[0] > _RATE_WINDOW_NS:
            self._arrivals.popleft()
        if len(self._arrivals) < 2:
            return 0.0
        span = self._arrivals[-1] - self._arrivals[0]
        return (len(self._arrivals) - 1) * 1e9 / span if span > 0 else 0.0

    def age_ns(self, now_ns: int) -> int | None:
        return None if self.last_message_ns is None else now_ns - self.last_message_ns

    def as_dict(self, now_ns: int) -> dict[str, object]:
        age = self.age_ns(now_ns)
        return {
            "name": self.name,
            "role": self.role,
            "state": self.state.value,
            "rate_hz": round(self.rate_hz(now_ns), 3),
            "age_s": None if age is None else round(age * 1e-9, 3),
            "messages": self.messages,
            "bytes": self.bytes_in,
            "parse_errors": self.parse_errors,
            "resyncs": self.resyncs,
            "skipped_bytes": self.skipped_bytes,
            "timeouts": self.timeouts,
            "disconnects": self.disconnects,
            "late_dropped": self.late_dropped,
        }


@dataclass(frozen=True, slots=True)
class HealthChange:
    """A state transition of one sensor or of the estimate as a whole."""

    time_ns: int
    subject: str  # sensor name, or "estimate"
    old: str
    new: str
    text: str
    severity: int  # MAVLink MAV_SEVERITY: 2 critical, 4 warning, 6 info


# Roles whose loss degrades the estimate, and what the estimate does without them.
_CONSEQUENCE = {
    "gps": "dead reckoning",
    "velocity": "velocity lost, position uncertainty grows fast",
    "yaw_rate": "yaw rate lost",
    "heading": "no absolute heading",
    "laser": "no feature updates",
}


class HealthMonitor:
    """Tracks every configured sensor; see the module docstring."""

    def __init__(self, sensors: dict[str, tuple[str, int]]) -> None:
        """``sensors`` maps name -> (role, timeout_ns)."""
        for name, (_role, timeout) in sensors.items():
            if timeout <= 0:
                raise ValueError(f"timeout of sensor {name!r} must be > 0")
        self.sensors = {
            name: SensorHealth(name=name, role=role, timeout_ns=timeout)
            for name, (role, timeout) in sensors.items()
        }
        self._start_ns: int | None = None
        self.degraded = False
        self.reason = "starting"
        # The estimate's own consistency: NIS of its absolute updates (on_nis).
        self.consistency = NisMonitor()

    def on_bytes(self, sensor: str, count: int, now_ns: int) -> None:
        self._started(now_ns)
        self.sensors[sensor].bytes_in += count

    def on_message(self, sensor: str, now_ns: int) -> None:
        s = self.sensors[sensor]
        s.messages += 1
        s.last_message_ns = now_ns
        s._arrivals.append(now_ns)

    def on_decoder_stats(self, sensor: str, stats: DecoderStats) -> None:
        s = self.sensors[sensor]
        s.parse_errors = stats.errors
        s.resyncs = stats.resyncs
        s.skipped_bytes = stats.skipped_bytes

    def on_late_dropped(self, sensor: str) -> None:
        self.sensors[sensor].late_dropped += 1

    def on_disconnect(self, sensor: str, now_ns: int) -> None:
        s = self.sensors[sensor]
        if s.connected:
            s.disconnects += 1
        s.connected = False

    def on_connect(self, sensor: str, now_ns: int) -> None:
        self._started(now_ns)
        self.sensors[sensor].connected = True

    def on_nis(self, t_ns: int, nis: float, dof: int, accepted: bool) -> None:
        """An absolute update's NIS at its measurement time (see runtime/consistency.py)."""
        self.consistency.add(t_ns, nis, dof, accepted)

    def evaluate(self, now_ns: int) -> list[HealthChange]:
        """Update states from the time elapsed; returns the transitions since last call."""
        self._started(now_ns)
        changes: list[HealthChange] = []
        for s in self.sensors.values():
            old = s.state
            if not s.connected:
                new = SensorState.DISCONNECTED
            elif s.last_message_ns is None:
                assert self._start_ns is not None
                new = (
                    SensorState.SILENT
                    if now_ns - self._start_ns > s.timeout_ns
                    else SensorState.WAITING
                )
            elif now_ns - s.last_message_ns > s.timeout_ns:
                new = SensorState.SILENT
            else:
                new = SensorState.OK
            if new is not old:
                s.state = new
                if new is SensorState.SILENT:
                    s.timeouts += 1
                changes.append(self._sensor_change(s, old, new, now_ns))
        degraded, reason = self._overall(now_ns)
        if degraded != self.degraded or (degraded and reason != self.reason):
            changes.append(
                HealthChange(
                    time_ns=now_ns,
                    subject="estimate",
                    old="degraded" if self.degraded else "ok",
                    new="degraded" if degraded else "ok",
                    text=("DEGRADED: " + reason) if degraded else "estimate OK: all sensors live",
                    severity=4 if degraded else 6,
                )
            )
        self.degraded, self.reason = degraded, reason
        return changes

    def snapshot(self, now_ns: int) -> dict[str, object]:
        return {
            "degraded": self.degraded,
            "reason": self.reason,
            "sensors": [s.as_dict(now_ns) for s in self.sensors.values()],
            "consistency": self.consistency.as_dict(),
        }

    def _started(self, now_ns: int) -> None:
        if self._start_ns is None:
            self._start_ns = now_ns

    def _overall(self, now_ns: int) -> tuple[bool, str]:
        reasons = []
        for s in self.sensors.values():
            if s.state in (SensorState.SILENT, SensorState.DISCONNECTED):
                age = s.age_ns(now_ns)
                what = (
                    "disconnected"
                    if s.state is SensorState.DISCONNECTED
                    else ("never heard" if age is None else f"silent {age * 1e-9:.1f} s")
                )
                reasons.append(f"{s.name} {what}: {_CONSEQUENCE.get(s.role, 'no data')}")
        if self.consistency.inconsistent:
            reasons.append(self.consistency.reason)
        return (bool(reasons), "; ".join(reasons) if reasons else "ok")

    @staticmethod
    def _sensor_change(
        s: SensorHealth, old: SensorState, new: SensorState, now_ns: int
    ) -> HealthChange:
        if new is SensorState.OK:
            text, severity = f"{s.name} OK", 6
        elif new is SensorState.SILENT:
            text, severity = f"{s.name} silent > {s.timeout_ns * 1e-9:.1f} s", 4
        elif new is SensorState.DISCONNECTED:
            text, severity = f"{s.name} disconnected", 2
        else:
            text, severity = f"{s.name} waiting", 6
        return HealthChange(now_ns, s.name, old.value, new.value, text, severity)
