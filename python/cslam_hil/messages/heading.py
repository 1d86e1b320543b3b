"""Heading, rate of turn and attitude: from gyrocompasses, FOG-based INS, autopilots."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from cslam_hil.messages.base import Message


class HeadingReference(enum.Enum):
    TRUE = "true"
    MAGNETIC = "magnetic"


@dataclass(frozen=True, slots=True, kw_only=True)
class Heading(Message):
    """Where the bow points: ``heading_rad`` clockwise from north in [0, 2π).

    Marine instruments report heading clockwise from north; the estimators use yaw
    counter-clockwise from east (ENU), given by :attr:`yaw_enu_rad`.
    """

    heading_rad: float | None  # None when the sentence had an empty field
    reference: HeadingReference = HeadingReference.TRUE
    valid: bool = True
    std_rad: float | None = None
    sentence: str = ""  # "HDT", "THS", "HDG", "HDM", "PASHR", ...
    talker: str = ""

    @property
    def yaw_enu_rad(self) -> float | None:
        """Yaw counter-clockwise from east, wrapped to (-π, π]."""
        if self.heading_rad is None:
            return None
        yaw = math.remainder(math.pi / 2.0 - self.heading_rad, 2.0 * math.pi)
        return math.pi if yaw == -math.pi else yaw


@dataclass(frozen=True, slots=True, kw_only=True)
class YawRate(Message):
    """Rate of turn about the body up axis, counter-clockwise positive (bow to port).

    NMEA ROT reports degrees per minute with bow-to-starboard positive; parsers flip it.
    """

    yaw_rate_radps: float | None
    valid: bool = True
    sentence: str = ""
    talker: str = ""


@dataclass(frozen=True, slots=True, kw_only=True)
class Attitude(Message):
    """Orientation of the body frame FRD relative to local NED, as intrinsic Z-Y-X Euler angles.

    This is the aviation/MAVLink convention: roll positive starboard down, pitch positive bow
    up, yaw clockwise from north. Rates are body rates about FRD axes. Any field the source
    does not give is None. ``time_boot_ns`` is the autopilot's boot clock when it has one.
    """

    roll_rad: float | None = None
    pitch_rad: float | None = None
    yaw_rad: float | None = None
    roll_rate_radps: float | None = None
    pitch_rate_radps: float | None = None
    yaw_rate_radps: float | None = None
    heave_m: float | None = None  # down positive
    roll_std_rad: float | None = None
    pitch_std_rad: float | None = None
    yaw_std_rad: float | None = None
    time_boot_ns: int | None = None
    source: str = ""  # "PASHR", "PD6", "ATTITUDE", ...


@dataclass(frozen=True, slots=True, kw_only=True)
class GlobalPosition(Message):
    """An autopilot's fused global position (MAVLink GLOBAL_POSITION_INT and similar).

    Velocities are in local NED as the autopilot gives them; ``heading_rad`` clockwise from
    north. ``time_boot_ns`` is the autopilot's boot clock.
    """

    lat_deg: float
    lon_deg: float
    alt_msl_m: float | None = None
    relative_alt_m: float | None = None
    velocity_ned_mps: tuple[float, float, float] | None = None
    heading_rad: float | None = None
    time_boot_ns: int | None = None
    source: str = ""
