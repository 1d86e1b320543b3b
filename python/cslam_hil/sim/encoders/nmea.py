"""NMEA 0183 sentences as a GNSS receiver and a gyrocompass send them.

The fields of each sentence; its framing (``$``, ``*HH`` checksum, CR LF) is the driver's
(:func:`cslam_drivers.gps.protocol.encode_nmea`). Latitude ``ddmm.mmmmm``, longitude
``dddmm.mmmmm`` with hemisphere letters. Without a fix a receiver keeps sending its
sentences with empty position fields, GGA quality 0 and RMC status V (what real receivers
do in an outage, and what the parser must handle).
"""

from __future__ import annotations

import math
import time

from cslam_drivers.gps.protocol import encode_nmea
from cslam_hil.sim.sensors import GpsReading, HeadingReading

__all__ = [
    "encode_gga",
    "encode_gps_epoch",
    "encode_gst",
    "encode_hdt",
    "encode_rmc",
    "encode_rot",
]

KNOTS_PER_MPS = 3600.0 / 1852.0


def _utc_fields(utc_ns: int) -> tuple[str, str]:
    """(hhmmss.ss, ddmmyy) of a UTC time in nanoseconds."""
    sec, ns = divmod(utc_ns, 1_000_000_000)
    tm = time.gmtime(sec)
    hundredths = ns // 10_000_000
    return (
        f"{tm.tm_hour:02d}{tm.tm_min:02d}{tm.tm_sec:02d}.{hundredths:02d}",
        f"{tm.tm_mday:02d}{tm.tm_mon:02d}{tm.tm_year % 100:02d}",
    )


def _lat(lat_deg: float) -> tuple[str, str]:
    a = abs(lat_deg)
    d = int(a)
    m = (a - d) * 60.0
    if round(m, 5) >= 60.0:  # rounding must not print 60 minutes
        d, m = d + 1, 0.0
    return f"{d:02d}{m:08.5f}", "N" if lat_deg >= 0 else "S"


def _lon(lon_deg: float) -> tuple[str, str]:
    a = abs(lon_deg)
    d = int(a)
    m = (a - d) * 60.0
    if round(m, 5) >= 60.0:
        d, m = d + 1, 0.0
    return f"{d:03d}{m:08.5f}", "E" if lon_deg >= 0 else "W"


def encode_gga(r: GpsReading, utc_ns: int, talker: str = "GP") -> bytes:
    hms, _ = _utc_fields(utc_ns)
    if not r.fix:
        return encode_nmea(f"{talker}GGA,{hms},,,,,0,00,99.99,,M,,M,,")
    lat, ns = _lat(r.lat_deg)
    lon, ew = _lon(r.lon_deg)
    geoid_m = 49.6  # geoid separation at the site; altitude printed above MSL
    differential = r.quality in (2, 4, 5)  # DGPS and RTK carry a correction age and station
    age = "1.2" if differential else ""
    station = "0131" if differential else ""
    return encode_nmea(
        f"{talker}GGA,{hms},{lat},{ns},{lon},{ew},{r.quality},{r.satellites:02d},{r.hdop:.2f},"
        f"{r.alt_m - geoid_m:.2f},M,{geoid_m:.1f},M,{age},{station}"
    )


def encode_rmc(r: GpsReading, utc_ns: int, talker: str = "GP") -> bytes:
    hms, dmy = _utc_fields(utc_ns)
    if not r.fix:
        return encode_nmea(f"{talker}RMC,{hms},V,,,,,,,{dmy},,,N,V")
    lat, ns = _lat(r.lat_deg)
    lon, ew = _lon(r.lon_deg)
    mode = {2: "D", 4: "R", 5: "F"}.get(r.quality, "A")
    return encode_nmea(
        f"{talker}RMC,{hms},A,{lat},{ns},{lon},{ew},{r.speed_mps * KNOTS_PER_MPS:.3f},"
        f"{r.course_deg:.2f},{dmy},,,{mode},V"
    )


def encode_gst(r: GpsReading, utc_ns: int, talker: str = "GP") -> bytes:
    """GST: RMS, error ellipse (semi-major, semi-minor, orientation), sigma lat/lon/alt."""
    hms, _ = _utc_fields(utc_ns)
    if not r.fix:
        return encode_nmea(f"{talker}GST,{hms},,,,,,,")
    major = max(r.sigma_east_m, r.sigma_north_m)
    minor = min(r.sigma_east_m, r.sigma_north_m)
    orient = 0.0 if r.sigma_north_m >= r.sigma_east_m else 90.0
    rms = math.hypot(r.sigma_east_m, r.sigma_north_m)
    return encode_nmea(
        f"{talker}GST,{hms},{rms:.2f},{major:.2f},{minor:.2f},{orient:.1f},"
        f"{r.sigma_north_m:.2f},{r.sigma_east_m:.2f},{r.sigma_alt_m:.2f}"
    )


def encode_gps_epoch(r: GpsReading, utc_ns: int, talker: str = "GP") -> bytes:
    """Everything the receiver sends for one epoch: GST first (configured so, as survey
    receivers allow, so the error estimate is known when the fix arrives), then GGA, RMC."""
    return (
        encode_gst(r, utc_ns, talker)
        + encode_gga(r, utc_ns, talker)
        + encode_rmc(r, utc_ns, talker)
    )


def encode_hdt(r: HeadingReading, talker: str = "HE") -> bytes:
    return encode_nmea(f"{talker}HDT,{r.heading_true_deg:.2f},T")


def encode_rot(r: HeadingReading, talker: str = "HE") -> bytes:
    """ROT in degrees per minute, negative = bow turning to port; A = valid."""
    return encode_nmea(f"{talker}ROT,{r.rate_of_turn_deg_per_min:.1f},A")
