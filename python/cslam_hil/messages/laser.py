"""Laser scanners: planar scans (SICK) and 3D point clouds (Velodyne)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cslam_hil.messages._arrays import fields_equal
from cslam_hil.messages.base import Message


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class LaserScan(Message):
    """A planar scan: beam i at ``angle_start_rad + i * angle_increment_rad``.

    Angles are counter-clockwise in the sensor frame (x forward, y left, z up); ranges in
    metres as float32 with NaN where there was no echo. ``intensities`` is None or has the
    shape of ``ranges_m``. ``scan_period_ns`` is the time of one revolution;
    ``time_increment_ns`` the time between consecutive beams. ``sensor_time_us`` is the
    scanner's free-running clock (not UTC) at the scan, ``scan_counter`` its scan number.
    """

    ranges_m: np.ndarray[Any, Any]
    angle_start_rad: float
    angle_increment_rad: float
    intensities: np.ndarray[Any, Any] | None = None
    range_min_m: float = 0.0
    range_max_m: float = float("inf")
    scan_period_ns: int | None = None
    time_increment_ns: int | None = None
    scan_counter: int | None = None
    sensor_time_us: int | None = None
    source: str = ""

    def __eq__(self, other: object) -> bool:
        return fields_equal(self, other)

    __hash__ = None  # type: ignore[assignment]

    @property
    def angles_rad(self) -> np.ndarray[Any, Any]:
        n = self.ranges_m.shape[0]
        return self.angle_start_rad + self.angle_increment_rad * np.arange(n, dtype=np.float64)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class PointCloud(Message):
    """Points in the sensor frame (x forward, y left, z up), one row per return.

    All arrays have the same length. ``azimuth_rad`` is the firing azimuth (counter-clockwise
    from x), ``ring`` the laser index ordered by elevation (0 = lowest), ``time_offset_ns``
    the firing time relative to ``sensor_time_us``. Points without a return are dropped.
    """

    x_m: np.ndarray[Any, Any]
    y_m: np.ndarray[Any, Any]
    z_m: np.ndarray[Any, Any]
    intensity: np.ndarray[Any, Any]
    ring: np.ndarray[Any, Any]
    azimuth_rad: np.ndarray[Any, Any]
    time_offset_ns: np.ndarray[Any, Any]
    sensor_time_us: int | None = None  # Velodyne: microseconds past the top of the hour
    model: str = ""  # "VLP-16", "HDL-32E", ...
    source: str = ""

    def __eq__(self, other: object) -> bool:
        return fields_equal(self, other)

    __hash__ = None  # type: ignore[assignment]

    def __len__(self) -> int:
        return int(self.x_m.shape[0])
