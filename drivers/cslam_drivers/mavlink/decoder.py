"""MAVLink byte streams into our messages: GNSS fixes, attitude, global and local position.

The mapping keeps the autopilot's frames (NED, FRD, clockwise-from-north) as the message
types document them; the one conversion to our ENU convention happens downstream. Messages
we do not map are still framed and counted (and available through ``on_frame``).

| MAVLink | message |
|---|---|
| GPS_RAW_INT, GPS2_RAW, GPS_INPUT | GpsFix (sentence = MAVLink name) |
| GLOBAL_POSITION_INT | GlobalPosition |
| ATTITUDE, ATTITUDE_QUATERNION, AHRS2 | Attitude (source = MAVLink name) |
| LOCAL_POSITION_NED | LocalPosition |
| SCALED_IMU, SCALED_IMU2, SCALED_IMU3, HIGHRES_IMU | ImuSample |
| SYSTEM_TIME | AutopilotTime |
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from cslam_drivers.framing import DecoderStats
from cslam_drivers.mavlink.protocol import MavlinkFrame, MavlinkFramer
from cslam_hil.messages import (
    Attitude,
    AutopilotTime,
    FixMode,
    FixQuality,
    GlobalPosition,
    GpsFix,
    ImuSample,
    LocalPosition,
    Message,
    Stamp,
)

__all__ = ["MavlinkDecoder", "MavlinkOptions"]

_UNIX_2001_US = 978_307_200_000_000  # time_usec above this is UNIX time, below boot time
_G_MPS2 = 9.80665
_GPS_EPOCH_UNIX_S = 315_964_800  # 1980-01-06
# GPS - UTC leap seconds: (first UNIX second it applies, offset). Announced ~6 months ahead.
_GPS_LEAP_S = (
    (1136073600, 14),
    (1230768000, 15),
    (1341100800, 16),
    (1435708800, 17),
    (1483228800, 18),
)

# GPS_FIX_TYPE -> (quality, mode)
_FIX = {
    0: (FixQuality.INVALID, FixMode.UNKNOWN),  # NO_GPS
    1: (FixQuality.INVALID, FixMode.NO_FIX),
    2: (FixQuality.GPS, FixMode.FIX_2D),
    3: (FixQuality.GPS, FixMode.FIX_3D),
    4: (FixQuality.DGPS, FixMode.FIX_3D),
    5: (FixQuality.RTK_FLOAT, FixMode.FIX_3D),
    6: (FixQuality.RTK_FIXED, FixMode.FIX_3D),
    7: (FixQuality.GPS, FixMode.FIX_3D),  # STATIC
    8: (FixQuality.GPS, FixMode.FIX_3D),  # PPP
}


@dataclass(frozen=True, slots=True)
class MavlinkOptions:
    """Options of the MAVLink stream decoder."""

    dialect: str = "ardupilotmega"  # pymavlink.dialects.v20.<dialect>
    system_id: int | None = None  # keep only messages from this system (None: all)
    component_id: int | None = None  # and this component (None: all)

    def validate(self) -> None:
        if not self.dialect.isidentifier():
            raise ValueError(f"dialect must be a module name, got {self.dialect!r}")
        for name, value in (("system_id", self.system_id), ("component_id", self.component_id)):
            if value is not None and not 0 <= value <= 255:
                raise ValueError(f"{name} must be in 0..255 or None, got {value}")


def _unix_ns(time_usec: int) -> int | None:
    return time_usec * 1000 if time_usec >= _UNIX_2001_US else None


def _gps_week_to_unix_ns(week: int, week_ms: int) -> int | None:
    if week <= 0:
        return None
    gps_s = week * 604800 + week_ms // 1000
    unix_s = gps_s + _GPS_EPOCH_UNIX_S
    leap = 0
    for start, offset in _GPS_LEAP_S:
        if unix_s - offset >= start:
            leap = offset
    return (unix_s - leap) * 1_000_000_000 + (week_ms % 1000) * 1_000_000


def _none_if(value: int, unknown: int, scale: float) -> float | None:
    return None if value == unknown else value * scale


def _gps_raw(m: Any, s: Stamp, name: str) -> Message:
    quality, mode = _FIX.get(int(m.fix_type), (None, FixMode.UNKNOWN))
    alt_ellipsoid = getattr(m, "alt_ellipsoid", 0)
    return GpsFix(
        host_mono_ns=s.host_mono_ns,
        host_utc_ns=s.host_utc_ns,
        device_ns=_unix_ns(m.time_usec),
        lat_deg=m.lat * 1e-7,
        lon_deg=m.lon * 1e-7,
        alt_msl_m=m.alt * 1e-3,
        geoid_separation_m=(alt_ellipsoid - m.alt) * 1e-3 if alt_ellipsoid else None,
        quality=quality,
        mode=mode,
        num_satellites=None if m.satellites_visible == 255 else m.satellites_visible,
        hdop=_none_if(m.eph, 0xFFFF, 0.01),
        speed_mps=_none_if(m.vel, 0xFFFF, 0.01),
        track_true_deg=_none_if(m.cog, 0xFFFF, 0.01),
        sentence=name,
    )


def _gps_input(m: Any, s: Stamp, name: str) -> Message:
    quality, mode = _FIX.get(int(m.fix_type), (None, FixMode.UNKNOWN))
    ignore = int(m.ignore_flags)
    horizontal_velocity = not ignore & 8
    device_ns = _unix_ns(m.time_usec) or _gps_week_to_unix_ns(m.time_week, m.time_week_ms)
    return GpsFix(
        host_mono_ns=s.host_mono_ns,
        host_utc_ns=s.host_utc_ns,
        device_ns=device_ns,
        lat_deg=m.lat * 1e-7,
        lon_deg=m.lon * 1e-7,
        alt_msl_m=None if ignore & 1 else float(m.alt),
        quality=quality,
        mode=mode,
        num_satellites=None if m.satellites_visible == 255 else m.satellites_visible,
        hdop=None if ignore & 2 else float(m.hdop),
        speed_mps=math.hypot(m.vn, m.ve) if horizontal_velocity else None,
        track_true_deg=(math.degrees(math.atan2(m.ve, m.vn)) % 360.0)
        if horizontal_velocity
        else None,
        sentence=name,
    )


def _global_position(m: Any, s: Stamp, name: str) -> Message:
    return GlobalPosition(
        host_mono_ns=s.host_mono_ns,
        host_utc_ns=s.host_utc_ns,
        lat_deg=m.lat * 1e-7,
        lon_deg=m.lon * 1e-7,
        alt_msl_m=m.alt * 1e-3,
        relative_alt_m=m.relative_alt * 1e-3,
        velocity_ned_mps=(m.vx * 0.01, m.vy * 0.01, m.vz * 0.01),
        heading_rad=None if m.hdg == 0xFFFF else math.radians(m.hdg * 0.01),
        time_boot_ns=m.time_boot_ms * 1_000_000,
        source=name,
    )


def _attitude(
    m: Any,
    s: Stamp,
    name: str,
    roll: float | None = None,
    pitch: float | None = None,
    yaw: float | None = None,
) -> Message:
    """ATTITUDE (angles in the message) or, with the angles given, ATTITUDE_QUATERNION."""
    return Attitude(
        host_mono_ns=s.host_mono_ns,
        host_utc_ns=s.host_utc_ns,
        roll_rad=float(m.roll) if roll is None else roll,
        pitch_rad=float(m.pitch) if pitch is None else pitch,
        yaw_rad=float(m.yaw) if yaw is None else yaw,
        roll_rate_radps=float(m.rollspeed),
        pitch_rate_radps=float(m.pitchspeed),
        yaw_rate_radps=float(m.yawspeed),
        time_boot_ns=m.time_boot_ms * 1_000_000,
        source=name,
    )


def _attitude_quaternion(m: Any, s: Stamp, name: str) -> Message:
    # Z-Y-X intrinsic Euler angles of the unit quaternion (w, x, y, z) rotating FRD into NED.
    w, x, y, z = float(m.q1), float(m.q2), float(m.q3), float(m.q4)
    return _attitude(
        m,
        s,
        name,
        roll=math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)),
        pitch=math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x)))),
        yaw=math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)),
    )


def _ahrs2(m: Any, s: Stamp, name: str) -> Message:
    return Attitude(
        host_mono_ns=s.host_mono_ns,
        host_utc_ns=s.host_utc_ns,
        roll_rad=float(m.roll),
        pitch_rad=float(m.pitch),
        yaw_rad=float(m.yaw),
        source=name,
    )


def _local_position(m: Any, s: Stamp, name: str) -> Message:
    return LocalPosition(
        host_mono_ns=s.host_mono_ns,
        host_utc_ns=s.host_utc_ns,
        position_ned_m=(float(m.x), float(m.y), float(m.z)),
        velocity_ned_mps=(float(m.vx), float(m.vy), float(m.vz)),
        time_boot_ns=m.time_boot_ms * 1_000_000,
        system_id=m.get_srcSystem(),
        source=name,
    )


def _scaled_imu(m: Any, s: Stamp, name: str) -> Message:
    return ImuSample(
        host_mono_ns=s.host_mono_ns,
        host_utc_ns=s.host_utc_ns,
        angular_rate_radps=(m.xgyro * 1e-3, m.ygyro * 1e-3, m.zgyro * 1e-3),
        acceleration_mps2=(
            m.xacc * 1e-3 * _G_MPS2,
            m.yacc * 1e-3 * _G_MPS2,
            m.zacc * 1e-3 * _G_MPS2,
        ),
        temperature_c=None if getattr(m, "temperature", 0) == 0 else m.temperature * 0.01,
        source=name,
    )


def _highres_imu(m: Any, s: Stamp, name: str) -> Message:
    return ImuSample(
        host_mono_ns=s.host_mono_ns,
        host_utc_ns=s.host_utc_ns,
        device_ns=_unix_ns(m.time_usec),
        angular_rate_radps=(float(m.xgyro), float(m.ygyro), float(m.zgyro)),
        acceleration_mps2=(float(m.xacc), float(m.yacc), float(m.zacc)),
        temperature_c=float(m.temperature),
        source=name,
    )


def _system_time(m: Any, s: Stamp, name: str) -> Message:
    return AutopilotTime(
        host_mono_ns=s.host_mono_ns,
        host_utc_ns=s.host_utc_ns,
        time_unix_ns=m.time_unix_usec * 1000 if m.time_unix_usec else None,
        time_boot_ns=m.time_boot_ms * 1_000_000,
        system_id=m.get_srcSystem(),
    )


_MAPPERS: dict[str, Callable[[Any, Stamp, str], Message]] = {
    "GPS_RAW_INT": _gps_raw,
    "GPS2_RAW": _gps_raw,
    "GPS_INPUT": _gps_input,
    "GLOBAL_POSITION_INT": _global_position,
    "ATTITUDE": _attitude,
    "ATTITUDE_QUATERNION": _attitude_quaternion,
    "AHRS2": _ahrs2,
    "LOCAL_POSITION_NED": _local_position,
    "SCALED_IMU": _scaled_imu,
    "SCALED_IMU2": _scaled_imu,
    "SCALED_IMU3": _scaled_imu,
    "HIGHRES_IMU": _highres_imu,
    "SYSTEM_TIME": _system_time,
}

MAPPED_MESSAGES: tuple[str, ...] = tuple(_MAPPERS)


class MavlinkDecoder:
    """A :class:`~cslam_drivers.framing.StreamDecoder` for MAVLink v1/v2 byte streams.

    ``stats.frames`` counts every good frame, mapped or not. ``on_frame``, when given, sees
    every good frame (HEARTBEAT, STATUSTEXT, ...) for callers that need more than the mapped
    messages.
    """

    def __init__(
        self,
        options: MavlinkOptions | None = None,
        on_frame: Callable[[MavlinkFrame], None] | None = None,
        dialect: ModuleType | None = None,
    ) -> None:
        self.options = options or MavlinkOptions()
        self.options.validate()
        self._framer = MavlinkFramer(dialect if dialect is not None else self.options.dialect)
        self._on_frame = on_frame
        self.stats: DecoderStats = self._framer.stats
        self.frames_by_name: dict[str, int] = {}

    def feed(self, data: bytes, stamp: Stamp) -> list[Message]:
        return self._map(self._framer.feed(data), stamp)

    def flush(self, stamp: Stamp) -> list[Message]:
        return self._map(self._framer.flush(), stamp)

    def _map(self, frames: list[MavlinkFrame], stamp: Stamp) -> list[Message]:
        out: list[Message] = []
        for frame in frames:
            if self.options.system_id is not None and frame.system_id != self.options.system_id:
                continue
            if (
                self.options.component_id is not None
                and frame.component_id != self.options.component_id
            ):
                continue
            name: str = frame.message.get_type()
            self.frames_by_name[name] = self.frames_by_name.get(name, 0) + 1
            if self._on_frame is not None:
                self._on_frame(frame)
            mapper = _MAPPERS.get(name)
            if mapper is not None:
                out.append(mapper(frame.message, stamp, name))
        return out
