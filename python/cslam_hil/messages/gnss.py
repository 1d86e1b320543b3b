"""GNSS messages: position fixes, their error estimates, dilution of precision, time."""

from __future__ import annotations

import enum
from dataclasses import dataclass

from cslam_hil.messages.base import Message


class FixQuality(enum.IntEnum):
    """GGA fix quality indicator (NMEA 0183 field 6), also used for fixes from other sources."""

    INVALID = 0
    GPS = 1
    DGPS = 2
    PPS = 3
    RTK_FIXED = 4
    RTK_FLOAT = 5
    DEAD_RECKONING = 6
    MANUAL = 7
    SIMULATION = 8


class FixMode(enum.IntEnum):
    """Dimension of the fix, numbered as gpsd's TPV ``mode`` and GSA field 2."""

    UNKNOWN = 0
    NO_FIX = 1
    FIX_2D = 2
    FIX_3D = 3


class FaaMode(enum.Enum):
    """NMEA 2.3+ mode indicator (RMC/VTG/GLL/GNS); it overrides the RMC A/V status."""

    AUTONOMOUS = "A"
    DIFFERENTIAL = "D"
    ESTIMATED = "E"
    RTK_FLOAT = "F"
    MANUAL = "M"
    NOT_VALID = "N"
    PRECISE = "P"
    RTK_INTEGER = "R"
    SIMULATED = "S"


@dataclass(frozen=True, slots=True, kw_only=True)
class GpsFix(Message):
    """One position report of a GNSS receiver.

    Each field is None when the source did not report it in this message (an RMC has no
    altitude, a GGA no speed). ``device_ns`` is the fix epoch in UTC nanoseconds when the date
    is known (from this sentence or an earlier RMC/ZDA); ``time_of_day_ns`` is the UTC time of
    day, always there when the source gives a time. ``std_*_m`` are 1-sigma position errors
    from a GST of the same epoch when one preceded this fix.
    """

    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_msl_m: float | None = None  # above mean sea level (geoid)
    geoid_separation_m: float | None = None  # ellipsoid height = alt_msl_m + geoid_separation_m
    quality: FixQuality | None = None
    mode: FixMode = FixMode.UNKNOWN
    faa_mode: FaaMode | None = None
    num_satellites: int | None = None
    hdop: float | None = None
    std_east_m: float | None = None
    std_north_m: float | None = None
    std_up_m: float | None = None
    speed_mps: float | None = None  # speed over ground
    track_true_deg: float | None = None  # course over ground, clockwise from true north
    magnetic_variation_deg: float | None = None  # east positive
    dgps_age_s: float | None = None
    dgps_station: int | None = None
    time_of_day_ns: int | None = None  # UTC nanoseconds since midnight
    sentence: str = ""  # what reported it: "GGA", "RMC", "GLL", "GNS", "GPS_RAW_INT", ...
    talker: str = ""  # NMEA talker ("GP", "GN", ...), empty for other sources

    @property
    def valid(self) -> bool:
        """A usable horizontal position: present, and neither invalid nor unfixed."""
        if self.lat_deg is None or self.lon_deg is None:
            return False
        if self.quality is FixQuality.INVALID or self.mode is FixMode.NO_FIX:
            return False
        return self.faa_mode is not FaaMode.NOT_VALID


@dataclass(frozen=True, slots=True, kw_only=True)
class GpsErrorEstimate(Message):
    """Pseudorange error statistics (NMEA GST): 1-sigma errors of the fix of that epoch."""

    time_of_day_ns: int | None = None
    rms_range_residual_m: float | None = None
    std_semi_major_m: float | None = None
    std_semi_minor_m: float | None = None
    semi_major_orientation_deg: float | None = None  # clockwise from true north
    std_lat_m: float | None = None  # north
    std_lon_m: float | None = None  # east
    std_alt_m: float | None = None
    talker: str = ""


@dataclass(frozen=True, slots=True, kw_only=True)
class GpsDop(Message):
    """Active satellites and dilution of precision (NMEA GSA)."""

    mode: FixMode = FixMode.UNKNOWN
    automatic: bool | None = None  # A = automatic 2D/3D selection, M = manual
    satellites_used: tuple[int, ...] = ()
    pdop: float | None = None
    hdop: float | None = None
    vdop: float | None = None
    system_id: int | None = None  # NMEA 4.11: 1 GPS, 2 GLONASS, 3 Galileo, 4 BeiDou, ...
    talker: str = ""


@dataclass(frozen=True, slots=True, kw_only=True)
class GpsVelocity(Message):
    """Course and speed over ground without a position (NMEA VTG)."""

    speed_mps: float | None = None
    track_true_deg: float | None = None
    track_magnetic_deg: float | None = None
    faa_mode: FaaMode | None = None
    talker: str = ""


@dataclass(frozen=True, slots=True, kw_only=True)
class GpsTime(Message):
    """UTC date and time from the receiver (NMEA ZDA); ``device_ns`` is that instant."""

    local_zone_offset_min: int | None = None  # local = UTC + offset
    talker: str = ""
