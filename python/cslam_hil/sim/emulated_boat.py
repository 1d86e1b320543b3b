"""Wire-format byte streams of a boat on a known track, for emulators, tests and the bench.

The boat runs at constant surge speed with a constant yaw rate (an arc) from a geodetic
start. Each sensor's stream is what the real device sends, in its real format, so it goes
through the same transports and decoders as at sea:

- GPS: NMEA 0183 ``$GPGGA`` + ``$GPGST`` at ``gps_hz`` (position noise from ``rng``);
- gyrocompass: ``$HEHDT`` true heading at ``heading_hz``;
- FOG: KVH DSP-1760 binary frames, delta-angle output in radians, at ``fog_hz``;
- DVL: Water Linked DVL-A50 JSON velocity reports (FRD axes) at ``dvl_hz``.

Streams are returned as ``(offset_ns, bytes)`` lists ready for
:meth:`cslam_drivers.transport.capture.Capture.from_timed`; :class:`BoatTrack` gives the
truth at any time. Outages and faults are made by editing these lists.
"""

from __future__ import annotations

import json
import math
import random
from dataclasses import dataclass

from cslam_drivers.fog.protocol import encode_kvh
from cslam_drivers.gps.protocol import encode_nmea
from cslam_hil.runtime.geodesy import LocalTangentPlane

__all__ = ["BoatTrack", "dvl_stream", "fog_stream", "gps_stream", "heading_stream", "nmea"]


def nmea(body: str) -> bytes:
    """``$body*CS\\r\\n`` with the XOR checksum."""
    return encode_nmea(body)


@dataclass(frozen=True, slots=True)
class BoatTrack:
    """x east, y north, yaw counter-clockwise from east, all in the plane at (lat0, lon0)."""

    lat0_deg: float = 39.55
    lon0_deg: float = 2.62
    speed_mps: float = 2.0
    yaw_rate_radps: float = 0.05
    yaw0_rad: float = 0.3
    start_utc_s: float = 1_700_000_000.0  # time of day of the first epoch comes from this

    def pose(self, t_s: float) -> tuple[float, float, float]:
        r, v, y0 = self.yaw_rate_radps, self.speed_mps, self.yaw0_rad
        yaw = y0 + r * t_s
        if abs(r) < 1e-12:
            return v * t_s * math.cos(y0), v * t_s * math.sin(y0), yaw
        return (
            (v / r) * (math.sin(yaw) - math.sin(y0)),
            -(v / r) * (math.cos(yaw) - math.cos(y0)),
            yaw,
        )

    def ltp(self) -> LocalTangentPlane:
        return LocalTangentPlane(self.lat0_deg, self.lon0_deg)


def _times(duration_s: float, hz: float) -> list[float]:
    n = int(duration_s * hz)
    return [k / hz for k in range(n + 1)]


def _nmea_time(utc_s: float) -> str:
    day = utc_s % 86400.0
    h, rem = divmod(day, 3600.0)
    m, s = divmod(rem, 60.0)
    return f"{int(h):02d}{int(m):02d}{s:05.2f}"


def _latlon(lat: float, lon: float) -> str:
    la, lo = abs(lat), abs(lon)
    lad, lod = int(la), int(lo)
    return (
        f"{lad:02d}{(la - lad) * 60:010.7f},{'N' if lat >= 0 else 'S'},"
        f"{lod:03d}{(lo - lod) * 60:010.7f},{'E' if lon >= 0 else 'W'}"
    )


def gps_stream(
    track: BoatTrack,
    duration_s: float,
    hz: float = 10.0,
    std_m: float = 0.5,
    rng: random.Random | None = None,
    antenna_xy_m: tuple[float, float] = (0.0, 0.0),
) -> list[tuple[int, bytes]]:
    """GGA + GST per epoch, sent 20 ms after the epoch (as receivers do)."""
    rng = rng or random.Random(0)
    ltp = track.ltp()
    out = []
    for t in _times(duration_s, hz):
        x, y, yaw = track.pose(t)
        c, s = math.cos(yaw), math.sin(yaw)
        ax, ay = antenna_xy_m
        e = x + c * ax - s * ay + rng.gauss(0.0, std_m)
        n = y + s * ax + c * ay + rng.gauss(0.0, std_m)
        lat, lon, _ = ltp.to_geodetic(e, n, 0.0)
        hhmmss = _nmea_time(track.start_utc_s + t)
        gga = nmea(f"GPGGA,{hhmmss},{_latlon(lat, lon)},1,10,0.8,1.5,M,50.0,M,,")
        gst = nmea(f"GPGST,{hhmmss},0.5,{std_m:.2f},{std_m:.2f},0.0,{std_m:.2f},{std_m:.2f},1.0")
        out.append((int((t + 0.02) * 1e9), gst + gga))
    return out


def heading_stream(
    track: BoatTrack, duration_s: float, hz: float = 10.0
) -> list[tuple[int, bytes]]:
    out = []
    for t in _times(duration_s, hz):
        yaw = track.pose(t)[2]
        hdg = math.degrees(math.pi / 2 - yaw) % 360.0
        out.append((int(t * 1e9), nmea(f"HEHDT,{hdg:.2f},T")))
    return out


def fog_stream(track: BoatTrack, duration_s: float, hz: float = 1000.0) -> list[tuple[int, bytes]]:
    """KVH frames, delta angle in radians about the sensor's z (up) axis."""
    out = []
    d = track.yaw_rate_radps / hz
    for k, t in enumerate(_times(duration_s, hz)):
        frame = encode_kvh((0.0, 0.0, d), (0.0, 0.0, 1.0), 0x77, k % 128, 25)
        out.append((int(t * 1e9), frame))
    return out


def dvl_stream(track: BoatTrack, duration_s: float, hz: float = 10.0) -> list[tuple[int, bytes]]:
    """Water Linked velocity reports: forward = speed, FRD axes, bottom lock."""
    out = []
    for k, t in enumerate(_times(duration_s, hz)):
        report = {
            "type": "velocity",
            "time": 1000.0 / hz,
            "vx": track.speed_mps,
            "vy": 0.0,
            "vz": 0.0,
            "fom": 0.005,
            "altitude": 12.0,
            "velocity_valid": True,
            "status": 0,
            "time_of_validity": int((track.start_utc_s + t) * 1e6),
            "time_of_transmission": int((track.start_utc_s + t) * 1e6) + 30000,
            "format": "json_v3.1",
            "transducers": [],
            "count": k,
        }
        out.append((int(t * 1e9), (json.dumps(report) + "\n").encode()))
    return out
