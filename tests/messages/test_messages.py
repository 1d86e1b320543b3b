"""Sensor messages: frozen, unit conversions in properties, equality with array fields."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cslam_hil.messages import (
    FaaMode,
    FixMode,
    FixQuality,
    GpsFix,
    Heading,
    LaserScan,
    Message,
    PointCloud,
)
from cslam_hil.messages._arrays import frozen_array

STAMPS = {"host_mono_ns": 1, "host_utc_ns": 2}


def test_heading_north_is_yaw_plus_90_and_east_is_zero() -> None:
    north = Heading(heading_rad=0.0, **STAMPS)
    east = Heading(heading_rad=math.pi / 2, **STAMPS)
    south = Heading(heading_rad=math.pi, **STAMPS)
    west = Heading(heading_rad=1.5 * math.pi, **STAMPS)
    assert north.yaw_enu_rad == pytest.approx(math.pi / 2)
    assert east.yaw_enu_rad == pytest.approx(0.0)
    assert south.yaw_enu_rad == pytest.approx(-math.pi / 2)
    assert west.yaw_enu_rad == pytest.approx(math.pi)
    assert Heading(heading_rad=None, **STAMPS).yaw_enu_rad is None


def test_gps_fix_validity_follows_quality_mode_and_faa() -> None:
    good = GpsFix(lat_deg=1.0, lon_deg=2.0, quality=FixQuality.GPS, **STAMPS)
    assert good.valid
    assert not dataclasses.replace(good, quality=FixQuality.INVALID).valid
    assert not dataclasses.replace(good, mode=FixMode.NO_FIX).valid
    assert not dataclasses.replace(good, faa_mode=FaaMode.NOT_VALID).valid
    assert not dataclasses.replace(good, lat_deg=None).valid
    with pytest.raises(dataclasses.FrozenInstanceError):
        good.lat_deg = 3.0  # type: ignore[misc]
    assert isinstance(good, Message)


def test_array_messages_compare_by_value_with_nan_and_are_read_only() -> None:
    ranges = frozen_array([1.0, np.nan, 3.0], np.float32)
    a = LaserScan(ranges_m=ranges, angle_start_rad=-1.0, angle_increment_rad=0.5, **STAMPS)
    b = LaserScan(
        ranges_m=frozen_array([1.0, np.nan, 3.0], np.float32),
        angle_start_rad=-1.0,
        angle_increment_rad=0.5,
        **STAMPS,
    )
    c = dataclasses.replace(b, ranges_m=frozen_array([1.0, 2.0, 3.0], np.float32))
    assert a == b
    assert a != c
    assert a != dataclasses.replace(b, angle_increment_rad=0.25)
    np.testing.assert_allclose(a.angles_rad, [-1.0, -0.5, 0.0])
    with pytest.raises(ValueError, match="read-only"):
        a.ranges_m[0] = 5.0


def test_point_cloud_length_and_dtype_sensitive_equality() -> None:
    arrays = {
        name: frozen_array([0.0, 1.0], np.float32) for name in ("x_m", "y_m", "z_m", "azimuth_rad")
    }
    cloud = PointCloud(
        **arrays,
        intensity=frozen_array([1, 2], np.uint8),
        ring=frozen_array([0, 1], np.uint8),
        time_offset_ns=frozen_array([0, 10], np.int64),
        **STAMPS,
    )
    assert len(cloud) == 2
    other = dataclasses.replace(cloud, ring=frozen_array([0, 1], np.int64))
    assert cloud != other
