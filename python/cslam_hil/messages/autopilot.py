"""Autopilot state that has no sensor counterpart: local position and the autopilot's clocks.

Global position and attitude from an autopilot are :class:`GlobalPosition` and
:class:`Attitude` (``heading.py``); GNSS fixes are :class:`GpsFix`.
"""

from __future__ import annotations

from dataclasses import dataclass

from cslam_hil.messages.base import Message


@dataclass(frozen=True, slots=True, kw_only=True)
class LocalPosition(Message):
    """The autopilot's position in its local NED frame (MAVLink LOCAL_POSITION_NED).

    The origin is the autopilot's EKF origin, not ours; ``time_boot_ns`` its boot clock.
    """

    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]
    time_boot_ns: int | None = None
    system_id: int = 0
    source: str = ""


@dataclass(frozen=True, slots=True, kw_only=True)
class AutopilotTime(Message):
    """The autopilot's UNIX time and boot time at one instant (MAVLink SYSTEM_TIME).

    ``time_unix_ns`` is None until the autopilot knows UTC (from GNSS). A ``time_boot_ns``
    that goes backwards means the autopilot rebooted. Together with the host stamps this maps
    the autopilot's boot clock onto host time.
    """

    time_unix_ns: int | None
    time_boot_ns: int
    system_id: int = 0
