"""The estimate as a GNSS receiver's fix: the fields of MAVLink's GPS_INPUT.

For an autopilot set to take its "GPS" from the companion computer (ArduPilot
GPS1_TYPE = 14), the estimate goes out as GPS_INPUT. What each field carries and why:

- ``lat``, ``lon``: the estimate's east/north through the frame's local tangent plane, in
  1e-7 degrees; ``alt``: the origin's altitude above mean sea level (a surface craft's
  filter estimates no height).
- ``horiz_accuracy``: the 1-sigma along the major axis of the position covariance ellipse,
  m. ArduPilot's EKF uses the value as the fix's standard deviation, so the worst direction
  is the honest one.
- ``hdop``: the horizontal DRMS, sqrt(var_e + var_n), over a configured range error
  (``dop_uere_m``), as a DOP is position error over range error; ``vdop`` and
  ``vert_accuracy`` from the fixed vertical variance the output reports for ODOMETRY too.
- ``vn``, ``ve``: the body velocity turned into the plane; no vertical velocity and no
  speed accuracy (the filter has no velocity state): both flagged in ``ignore_flags``, so
  ArduPilot uses its own velocity noise instead of a made-up figure.
- ``yaw``: heading clockwise from north in centidegrees, 36000 for north (0 means "none").
- ``time_week``, ``time_week_ms``: GPS time of the measurement (UTC + leap seconds from
  1980-01-06); ArduPilot uses them, with fix_type >= 3, to correct the transport jitter.
- ``fix_type``: 3 (3D) normally, 1 (no fix) while the estimate is degraded, so the
  autopilot stops fusing it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cslam_hil.config import GpsInputConfig
from cslam_hil.messages import EstimateOut
from cslam_hil.runtime.geodesy import LocalTangentPlane

__all__ = [
    "IGNORE_SPEED_ACCURACY",
    "IGNORE_VEL_VERT",
    "GpsInputFields",
    "gps_input_fields",
    "gps_week_time",
    "horizontal_sigma_major",
    "velocity_north_east",
]

# GPS_INPUT_IGNORE_FLAGS (common.xml)
IGNORE_VEL_VERT = 16
IGNORE_SPEED_ACCURACY = 32
_GPS_EPOCH_UNIX_S = 315_964_800  # 1980-01-06T00:00:00Z
_WEEK_MS = 7 * 86_400_000
_FIX_3D = 3
_NO_FIX = 1


@dataclass(frozen=True, slots=True)
class GpsInputFields:
    """GPS_INPUT's fields, in its units (pymavlink's ``gps_input_encode`` order)."""

    time_usec: int
    gps_id: int
    ignore_flags: int
    time_week_ms: int
    time_week: int
    fix_type: int
    lat: int
    lon: int
    alt: float
    hdop: float
    vdop: float
    vn: float
    ve: float
    vd: float
    speed_accuracy: float
    horiz_accuracy: float
    vert_accuracy: float
    satellites_visible: int
    yaw: int

    def encode_args(self) -> tuple[int | float, ...]:
        return (
            self.time_usec,
            self.gps_id,
            self.ignore_flags,
            self.time_week_ms,
            self.time_week,
            self.fix_type,
            self.lat,
            self.lon,
            self.alt,
            self.hdop,
            self.vdop,
            self.vn,
            self.ve,
            self.vd,
            self.speed_accuracy,
            self.horiz_accuracy,
            self.vert_accuracy,
            self.satellites_visible,
            self.yaw,
        )


def gps_week_time(utc_ns: int, leap_seconds: int) -> tuple[int, int]:
    """(GPS week, milliseconds of the week) of a UTC instant."""
    gps_ms = (utc_ns // 1_000_000) - _GPS_EPOCH_UNIX_S * 1000 + leap_seconds * 1000
    return gps_ms // _WEEK_MS, gps_ms % _WEEK_MS


def horizontal_sigma_major(cov3: tuple[float, ...]) -> float:
    """sqrt of the larger eigenvalue of the east/north block of the 3x3 (e, n, psi)
    covariance: the 1-sigma along the ellipse's major axis, m."""
    a, b, d = cov3[0], cov3[1], cov3[4]
    half = 0.5 * (a - d)
    return math.sqrt(max(0.0, 0.5 * (a + d) + math.hypot(half, b)))


def velocity_north_east(est: EstimateOut) -> tuple[float, float]:
    """The body velocity (forward, port) in the plane as (north, east), m/s."""
    u, v = est.velocity_body_mps
    c, s = math.cos(est.pose[2]), math.sin(est.pose[2])
    return s * u + c * v, c * u - s * v


def gps_input_fields(
    est: EstimateOut,
    plane: LocalTangentPlane,
    cfg: GpsInputConfig,
    altitude_m: float,
    vertical_variance_m2: float,
) -> GpsInputFields:
    """GPS_INPUT for ``est``; see the module docstring for each field."""
    e, n, psi = est.pose
    lat, lon, _ = plane.to_geodetic(e, n, 0.0)
    cov = est.covariance
    drms = math.sqrt(max(0.0, cov[0] + cov[4]))
    sigma_v = math.sqrt(vertical_variance_m2)
    vn, ve = velocity_north_east(est)
    yaw_cd = round(math.degrees(math.pi / 2 - psi) * 100.0) % 36000
    utc_ns = est.time_utc_ns
    week, week_ms = gps_week_time(utc_ns, cfg.leap_seconds)
    return GpsInputFields(
        time_usec=utc_ns // 1000,
        gps_id=cfg.gps_id,
        ignore_flags=IGNORE_VEL_VERT | IGNORE_SPEED_ACCURACY,
        time_week_ms=week_ms,
        time_week=week,
        fix_type=_NO_FIX if est.degraded else _FIX_3D,
        lat=round(lat * 1e7),
        lon=round(lon * 1e7),
        alt=altitude_m,
        hdop=drms / cfg.dop_uere_m,
        vdop=sigma_v / cfg.dop_uere_m,
        vn=vn,
        ve=ve,
        vd=0.0,
        speed_accuracy=0.0,
        horiz_accuracy=horizontal_sigma_major(cov),
        vert_accuracy=sigma_v,
        satellites_visible=cfg.satellites_visible,
        yaw=yaw_cd or 36000,
    )
