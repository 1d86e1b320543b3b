"""VehicleEstimator's laser path: one range-bearing update per scan, each feature with its own
(floored) covariance, in every association mode.

The scan is ray-cast by hand against a scene with a wall corner and two poles, so the
extractor finds features of both kinds with different covariances.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from cslam_hil import core
from cslam_hil.config import parse_config
from cslam_hil.messages import Heading, LaserScan
from cslam_hil.runtime.estimator import VehicleEstimator

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

RANGE_FLOOR_M = 0.002
BEARING_FLOOR_RAD = 0.0002
POLES = [((4.0, -3.0), 0.15), ((5.0, 1.5), 0.3)]  # (centre, radius)
WALLS = [((7.0, -6.0), (7.0, 4.0)), ((7.0, 4.0), (2.0, 4.0))]  # a concave corner at (7, 4)


def _scan() -> LaserScan:
    angles = np.arange(-math.pi / 2, math.pi / 2, math.radians(0.25))
    ranges = np.full(angles.shape, np.nan)
    rng = np.random.default_rng(5)
    for i, a in enumerate(angles):
        d = np.array([math.cos(a), math.sin(a)])
        best = math.inf
        for (ax, ay), (bx, by) in WALLS:
            # Ray t d against the segment a + s (b - a), 0 <= s <= 1.
            M = np.array([[d[0], ax - bx], [d[1], ay - by]])
            if abs(np.linalg.det(M)) < 1e-12:
                continue
            t, s = np.linalg.solve(M, [ax, ay])
            if t > 0 and 0 <= s <= 1:
                best = min(best, t)
        for (cx, cy), rad in POLES:
            b = d[0] * cx + d[1] * cy
            disc = b * b - (cx * cx + cy * cy - rad * rad)
            if disc >= 0 and b - math.sqrt(disc) > 0:
                best = min(best, b - math.sqrt(disc))
        if math.isfinite(best):
            ranges[i] = best + 0.005 * rng.standard_normal()
    return LaserScan(
        host_mono_ns=1_000_000,
        host_utc_ns=1_000_000,
        ranges_m=ranges.astype(np.float32),
        angle_start_rad=float(angles[0]),
        angle_increment_rad=math.radians(0.25),
    )


def _estimator(association: str) -> VehicleEstimator:
    def sensor(role: str, fmt: str) -> dict[str, Any]:
        return {"role": role, "format": fmt, "port": "/dev/null"}

    cfg = parse_config(
        {
            "vehicle_id": 3,
            "sensors": {"gyro": sensor("heading", "nmea"), "sick": sensor("laser", "cola-b")},
            "frame": {"origin": "configured", "origin_lat_deg": 39.55, "origin_lon_deg": 2.63},
            "submap": {"max_duration_s": 0.0, "max_distance_m": 0.0, "max_features": 0},
            "estimator": {
                "association": association,
                "range_sigma_m": RANGE_FLOOR_M,
                "bearing_sigma_rad": BEARING_FLOOR_RAD,
            },
        }
    )
    est = VehicleEstimator(cfg)
    # No GNSS: the first sub-map opens at the origin on the first heading.
    est.apply(
        "gyro", 0, Heading(host_mono_ns=0, host_utc_ns=0, heading_rad=math.pi / 2, sentence="HDT")
    )
    assert est.ekf is not None
    return est


@pytest.mark.parametrize("association", ["nearest", "jcbb"])
def test_one_update_per_scan_with_each_features_floored_covariance(association: str) -> None:
    est = _estimator(association)
    assert est.ekf is not None
    calls: list[tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]] = []
    update = est.ekf.update_range_bearing

    def spy(observations: Any, ids: Any = None, covariance: Any = None) -> Any:
        calls.append((np.array(observations), np.array(covariance)))
        return update(observations, ids, covariance)

    est.ekf.update_range_bearing = spy  # type: ignore[method-assign]
    scan = _scan()
    feats = core.extract_laser_features(scan.ranges_m, scan.angles_rad, est.cfg.laser_features)
    found = [*feats.points, *feats.corners]
    # Both kinds, or the test shows nothing.
    assert feats.points
    assert feats.corners

    applied = est.apply("sick", scan.host_mono_ns, scan)
    assert len(calls) == 1  # the whole scan at once, not one call per feature
    z, cov = calls[0]
    n = len(found)
    assert z.shape == (n, 2)
    assert cov.shape == (n, 2, 2)
    assert applied.initialized == n
    # Row k: the feature's own covariance mapped to (range, bearing) from the body origin
    # (the mount is the identity here), its diagonal raised to the floor.
    for k, f in enumerate(found):
        x, y = f.position_m
        r2 = x * x + y * y
        J = np.array([[x, y], [-y / math.sqrt(r2), x / math.sqrt(r2)]]) / math.sqrt(r2)
        expected = J @ np.asarray(f.covariance_xy) @ J.T
        expected[0, 0] = max(expected[0, 0], RANGE_FLOOR_M**2)
        expected[1, 1] = max(expected[1, 1], BEARING_FLOOR_RAD**2)
        np.testing.assert_allclose(cov[k], expected, rtol=1e-9, atol=1e-15)
    # Distinct per feature: the largest range variance is not every row's any more.
    assert cov[:, 0, 0].max() > 2.0 * cov[:, 0, 0].min()
    np.testing.assert_allclose(est.ekf.feature_covariances.shape, (n, 2, 2))
