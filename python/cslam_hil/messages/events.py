"""What the boat's core hands out and takes in besides sensor messages.

- :class:`EstimateOut`: one published estimate (to the autopilot, the recording).
- Link events, from the fleet link (the fusion node) to the boat's core:
  :class:`CloseSubmapEvent` and :class:`OriginEvent`. They are recorded on ``/link/in`` as
  JSON objects with a ``kind`` (``link_event_json``) and read back by a replay
  (``link_event_from_json``), so a replay applies them at the same point of the events.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = [
    "CloseSubmapEvent",
    "EstimateOut",
    "LinkEvent",
    "OriginEvent",
    "link_event_from_json",
    "link_event_json",
]


@dataclass(frozen=True, slots=True)
class EstimateOut:
    """One published estimate, in the local tangent plane (ENU, body FLU).

    The global pose is the sub-map's origin composed with the filter's pose in it
    (``pose_local``, ``covariance_local``).
    """

    time_ns: int  # measurement time the filter is at (host monotonic scale)
    host_utc_ns: int  # UTC of the event that produced it
    pose: tuple[float, float, float]  # x east, y north, yaw ccw from east
    covariance: tuple[float, ...]  # 3x3 row-major
    velocity_body_mps: tuple[float, float]
    yaw_rate_radps: float
    degraded: bool
    submap: int
    trigger_sensor: str  # the sensor whose update caused it; "" for the rate timer
    trigger_mono_ns: int | None  # arrival of the measurement that caused it (latency)
    # What the recording adds (the core fills them; an output needs none of them):
    host_mono_ns: int = 0  # host monotonic time of the event that produced it
    pose_local: tuple[float, ...] = ()  # x, y, yaw in the sub-map
    covariance_local: tuple[float, ...] = ()  # 3x3 row-major
    origin: tuple[float, ...] = ()  # the sub-map's origin in the plane: x, y, yaw
    num_features: int = 0

    @property
    def time_utc_ns(self) -> int:
        """The measurement time on the UTC scale (scoring against GNSS or truth)."""
        return self.host_utc_ns - (self.host_mono_ns - self.time_ns)


@dataclass(frozen=True, slots=True)
class CloseSubmapEvent:
    """Close the current sub-map now (CLSF fusion time); the core returns the closed one.

    ``round``: the fusion round asking (the radio link numbers them); None when the asker
    has no rounds (the desk rig's in-memory link).
    """

    round: int | None = None


@dataclass(frozen=True, slots=True)
class OriginEvent:
    """The fused estimate of sub-map ``submap``'s origin (x, y, yaw in the plane, with its
    3x3 row-major covariance) replaces the boat's own; ignored when ``submap`` is no longer
    the current sub-map."""

    submap: int
    origin: tuple[float, float, float]
    covariance: tuple[float, ...]
    round: int | None = None


LinkEvent = CloseSubmapEvent | OriginEvent


def link_event_json(event: LinkEvent) -> dict[str, Any]:
    """The event as recorded on ``/link/in`` (before the stamps are added)."""
    if isinstance(event, CloseSubmapEvent):
        obj: dict[str, Any] = {"kind": "close_submap"}
    else:
        obj = {
            "kind": "origin",
            "submap": event.submap,
            "origin": list(event.origin),
            "covariance": list(event.covariance),
        }
    if event.round is not None:
        obj["round"] = event.round
    return obj


def link_event_from_json(obj: dict[str, Any]) -> LinkEvent:
    """The inverse of :func:`link_event_json`; ValueError for an unknown ``kind`` or a
    malformed event."""
    kind = obj.get("kind")
    rnd = obj.get("round")
    if rnd is not None and not isinstance(rnd, int):
        raise ValueError(f"link event round must be an integer, got {rnd!r}")
    if kind == "close_submap":
        return CloseSubmapEvent(rnd)
    if kind == "origin":
        try:
            origin = tuple(float(v) for v in obj["origin"])
            cov = tuple(float(v) for v in obj["covariance"])
            submap = obj["submap"]
        except (KeyError, TypeError) as exc:
            raise ValueError(f"malformed origin link event: {exc}") from None
        if len(origin) != 3 or len(cov) != 9 or not isinstance(submap, int):
            raise ValueError("an origin link event needs submap, 3 origin and 9 covariance values")
        return OriginEvent(submap, (origin[0], origin[1], origin[2]), cov, rnd)
    raise ValueError(f"unknown link event kind {kind!r}")
