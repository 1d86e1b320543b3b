"""Geodetic (WGS84) to a local tangent plane (ENU, metres) and back, exactly through ECEF.

The one conversion of the project: the estimator's fixes, the simulator's receivers and the
post-analysis all use it, so a round trip between them is exact to micrometres.
"""

from __future__ import annotations

import math

__all__ = ["LocalTangentPlane"]

_A = 6378137.0  # WGS84 semi-major axis, m
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


def _ecef(lat_deg: float, lon_deg: float, h_m: float) -> tuple[float, float, float]:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    n = _A / math.sqrt(1.0 - _E2 * math.sin(lat) ** 2)
    return (
        (n + h_m) * math.cos(lat) * math.cos(lon),
        (n + h_m) * math.cos(lat) * math.sin(lon),
        (n * (1.0 - _E2) + h_m) * math.sin(lat),
    )


class LocalTangentPlane:
    """East-North-Up coordinates about a geodetic origin (heights in metres, ellipsoidal or
    MSL as long as the same is used throughout; they barely matter for E, N at sea)."""

    def __init__(self, lat_deg: float, lon_deg: float, h_m: float = 0.0) -> None:
        if not (-90.0 < lat_deg < 90.0) or not (-180.0 <= lon_deg <= 180.0):
            raise ValueError(f"origin out of range: lat {lat_deg}, lon {lon_deg}")
        self.lat_deg, self.lon_deg, self.h_m = lat_deg, lon_deg, h_m
        self._origin = _ecef(lat_deg, lon_deg, h_m)
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        self._sl, self._cl = math.sin(lat), math.cos(lat)
        self._so, self._co = math.sin(lon), math.cos(lon)

    def to_enu(
        self, lat_deg: float, lon_deg: float, h_m: float = 0.0
    ) -> tuple[float, float, float]:
        x, y, z = _ecef(lat_deg, lon_deg, h_m)
        dx, dy, dz = x - self._origin[0], y - self._origin[1], z - self._origin[2]
        e = -self._so * dx + self._co * dy
        n = -self._sl * self._co * dx - self._sl * self._so * dy + self._cl * dz
        u = self._cl * self._co * dx + self._cl * self._so * dy + self._sl * dz
        return e, n, u

    def to_geodetic(self, e: float, n: float, u: float = 0.0) -> tuple[float, float, float]:
        """Inverse of :meth:`to_enu` (Bowring's iteration, sub-millimetre at sea)."""
        dx = -self._so * e - self._sl * self._co * n + self._cl * self._co * u
        dy = self._co * e - self._sl * self._so * n + self._cl * self._so * u
        dz = self._cl * n + self._sl * u
        x, y, z = self._origin[0] + dx, self._origin[1] + dy, self._origin[2] + dz
        lon = math.atan2(y, x)
        p = math.hypot(x, y)
        lat = math.atan2(z, p * (1.0 - _E2))
        for _ in range(5):
            nn = _A / math.sqrt(1.0 - _E2 * math.sin(lat) ** 2)
            h = p / math.cos(lat) - nn
            lat = math.atan2(z, p * (1.0 - _E2 * nn / (nn + h)))
        nn = _A / math.sqrt(1.0 - _E2 * math.sin(lat) ** 2)
        h = p / math.cos(lat) - nn
        return math.degrees(lat), math.degrees(lon), h
