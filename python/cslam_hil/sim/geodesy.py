"""WGS-84 geodetic <-> local ENU tangent plane, exact (through ECEF).

The simulator places its world in a local east-north-up frame fixed at a geodetic origin
and must print latitudes and longitudes that a receiver would send for those positions.
Going through ECEF rather than a flat-earth scale keeps the round trip at the micrometre
level whatever conversion the estimator uses on the other side.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = ["LocalTangentPlane"]

FloatArray = npt.NDArray[np.float64]

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def _geodetic_to_ecef(lat_rad: float, lon_rad: float, alt_m: float) -> FloatArray:
    # N = a / sqrt(1 - e^2 sin^2 lat); X = (N+h) cos lat cos lon, ..., Z = (N(1-e^2)+h) sin lat
    s = math.sin(lat_rad)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
    return np.array(
        [
            (n + alt_m) * math.cos(lat_rad) * math.cos(lon_rad),
            (n + alt_m) * math.cos(lat_rad) * math.sin(lon_rad),
            (n * (1.0 - WGS84_E2) + alt_m) * s,
        ]
    )


def _ecef_to_geodetic(p: FloatArray) -> tuple[float, float, float]:
    # Bowring-style fixed-point iteration on latitude; converges to < 1e-12 rad in a few steps.
    x, y, z = float(p[0]), float(p[1]), float(p[2])
    lon = math.atan2(y, x)
    r = math.hypot(x, y)
    lat = math.atan2(z, r * (1.0 - WGS84_E2))
    alt = 0.0
    for _ in range(8):
        s = math.sin(lat)
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
        alt = r / math.cos(lat) - n
        lat = math.atan2(z, r * (1.0 - WGS84_E2 * n / (n + alt)))
    return lat, lon, alt


class LocalTangentPlane:
    """An ENU frame (metres) tangent to the WGS-84 ellipsoid at a geodetic origin."""

    def __init__(self, lat0_deg: float, lon0_deg: float, alt0_m: float = 0.0) -> None:
        if not (-90.0 < lat0_deg < 90.0) or not (-180.0 <= lon0_deg <= 180.0):
            raise ValueError(f"origin out of range: lat {lat0_deg}, lon {lon0_deg}")
        self.lat0_deg = lat0_deg
        self.lon0_deg = lon0_deg
        self.alt0_m = alt0_m
        lat, lon = math.radians(lat0_deg), math.radians(lon0_deg)
        self._origin_ecef = _geodetic_to_ecef(lat, lon, alt0_m)
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        # Rows: east, north, up unit vectors in ECEF.
        self._R_enu_ecef = np.array(
            [[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]]
        )

    def to_enu(self, lat_deg: float, lon_deg: float, alt_m: float = 0.0) -> FloatArray:
        """(east_m, north_m, up_m) of a geodetic point."""
        p = _geodetic_to_ecef(math.radians(lat_deg), math.radians(lon_deg), alt_m)
        out: FloatArray = self._R_enu_ecef @ (p - self._origin_ecef)
        return out

    def to_geodetic(
        self, east_m: float, north_m: float, up_m: float = 0.0
    ) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m) of an ENU point."""
        p = self._origin_ecef + self._R_enu_ecef.T @ np.array([east_m, north_m, up_m])
        lat, lon, alt = _ecef_to_geodetic(p)
        return math.degrees(lat), math.degrees(lon), alt
