"""Laser features through the Python API: simulated barge scans and real SICK captures."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from cslam_drivers.laser.sick import ColaBDecoder, sick_capture_payloads
from cslam_hil import core
from cslam_hil.messages import LaserScan, Stamp

FloatArray = npt.NDArray[np.float64]


def _rect_corners(cx: float, cy: float, length: float, width: float, yaw: float) -> FloatArray:
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[length, width], [-length, width], [-length, -width], [length, -width]]) / 2
    return np.array([cx, cy]) + local @ np.array([[c, s], [-s, c]])


def _ray_cast(corners: FloatArray, angles: FloatArray) -> FloatArray:
    ranges = np.full(angles.shape, np.inf)
    for i, a in enumerate(angles):
        u = np.array([math.cos(a), math.sin(a)])
        for k in range(4):
            p, q = corners[k], corners[(k + 1) % 4]
            m = np.column_stack([u, p - q])
            if abs(np.linalg.det(m)) < 1e-12:
                continue
            t, s = np.linalg.solve(m, p)
            if t > 0 and 0 <= s <= 1:
                ranges[i] = min(ranges[i], t)
    return ranges


def test_barge_corner_from_scan_with_noise_within_its_covariance() -> None:
    corners = _rect_corners(25.0, -8.0, 30.0, 8.0, 0.5)
    angles = np.deg2rad(np.arange(-135.0, 135.0 + 1e-9, 0.25))
    clean = _ray_cast(corners, angles)
    rng = np.random.default_rng(1)
    noisy = clean + rng.normal(0.0, 0.03, clean.shape)
    feats = core.extract_laser_features(noisy, angles)
    assert len(feats.corners) == 1
    assert not feats.points
    corner = feats.corners[0]
    # Which corner faces the sensor: the one nearest to it.
    truth = corners[np.argmin(np.linalg.norm(corners, axis=1))]
    err = corner.position_m - truth
    nees = float(err @ np.linalg.solve(corner.covariance_xy, err))
    assert nees < 13.8  # chi-square(2) 99.9 %
    assert corner.range_m == pytest.approx(float(np.hypot(*truth)), abs=0.05)
    assert corner.corner_angle_rad == pytest.approx(math.pi / 2, abs=0.02)
    z, cov = feats.range_bearing()
    assert z.shape == (1, 2)
    assert cov.shape == (1, 2, 2)
    # Range-bearing covariance is the Cartesian one mapped by the polar Jacobian.
    r, b = corner.range_m, corner.bearing_rad
    J = np.array([[math.cos(b), -r * math.sin(b)], [math.sin(b), r * math.cos(b)]])
    np.testing.assert_allclose(J @ cov[0] @ J.T, corner.covariance_xy, rtol=1e-9, atol=1e-15)


def test_options_are_validated_by_the_core() -> None:
    with pytest.raises(ValueError, match="line_split_distance_m"):
        core.LaserFeatureOptions(line_split_distance_m=0.0).validate()
    with pytest.raises(ValueError, match="differ in length"):
        core.extract_laser_features([1.0, 2.0], [0.0])


def test_horizontal_slice_keeps_nearest_return_in_band() -> None:
    pts = np.array([[10.0, 0.0, 0.1], [5.0, 0.0, 0.2], [3.0, 0.0, 2.0], [0.0, 4.0, -0.3]])
    ranges, angles = core.horizontal_slice(pts, max_abs_z_m=0.5, angular_step_rad=math.radians(1))
    ahead = int(np.argmin(np.abs(angles)))
    left = int(np.argmin(np.abs(angles - math.pi / 2)))
    assert ranges[ahead] == pytest.approx(5.0)  # the point at z = 2 m is outside the band
    assert ranges[left] == pytest.approx(4.0)
    assert np.isfinite(ranges).sum() == 2


# --- real SICK captures ---------------------------------------------------------------------


def _lmd_scans(path: Path) -> list[tuple[FloatArray, FloatArray]]:
    """Every LMDscandata telegram of a capture, through the drivers' CoLa-B decoder."""
    decoder = ColaBDecoder()
    scans = []
    for k, (_, payload) in enumerate(sick_capture_payloads(path)):
        for msg in decoder.feed(payload, Stamp(k, k)):
            if isinstance(msg, LaserScan):
                scans.append((np.asarray(msg.ranges_m, dtype=np.float64), msg.angles_rad))
    return scans


@pytest.mark.parametrize(
    ("name", "min_scans"),
    [
        ("20210302_lms111.pcapng.json", 100),
        ("20210301_lms511.pcapng.json", 100),
        ("20210125-tim781s-scandata.pcapng.json", 100),
    ],
)
def test_sick_captures_give_plausible_features(
    shared_data: Path, name: str, min_scans: int
) -> None:
    scans = _lmd_scans(shared_data / "sick_cola" / name)
    assert len(scans) >= min_scans
    options = core.LaserFeatureOptions(max_range_m=60.0)
    counts = []
    for ranges, angles in scans:
        feats = core.extract_laser_features(ranges, angles, options)
        counts.append(len(feats.points) + len(feats.corners))
        for f in [*feats.points, *feats.corners]:
            # Features lie where returns are, inside the field of view and measured range.
            assert 0.1 < f.range_m < 60.0
            assert angles.min() - 0.05 <= f.bearing_rad <= angles.max() + 0.05
            eig = np.linalg.eigvalsh(f.covariance_range_bearing)
            assert eig.min() > 0.0
            assert math.sqrt(eig.max()) < 2.0
        for line in feats.lines:
            assert line.rms_residual_m <= options.line_split_distance_m
    # Repeatability: the captures are of static scenes, so a feature of one scan is found
    # again within 0.2 m in the next one (measured: 90-99 % depending on the device).
    positions = [
        np.array([f.position_m for f in [*feats.points, *feats.corners]], dtype=np.float64).reshape(
            -1, 2
        )
        for feats in (core.extract_laser_features(r, a, options) for r, a in scans)
    ]
    matched = total = 0
    for here, there in itertools.pairwise(positions):
        for p in here:
            total += 1
            if len(there) and np.min(np.linalg.norm(there - p, axis=1)) < 0.2:
                matched += 1
    assert matched / total >= 0.85
    counts_arr = np.array(counts)
    # A static scene: the feature count is stable from scan to scan (lab scenes of these
    # captures hold several walls and objects).
    assert counts_arr.mean() >= 1.0
    assert np.median(np.abs(np.diff(counts_arr))) <= 2


def _body_range_bearing_reference(
    feats: core.LaserFeatures, mount: tuple[float, float, float]
) -> tuple[FloatArray, FloatArray]:
    """Each feature moved to the body frame one by one with se2 and its Jacobians: the
    reference of ``laser_observations``' single call into the core."""
    z, cov = [], []
    for f in [*feats.points, *feats.corners]:
        p, _, J_p = core.transform_point_jacobians(np.array(mount), f.position_m)
        x, y = float(p[0]), float(p[1])
        r2 = x * x + y * y
        if r2 == 0.0:
            continue
        r = math.sqrt(r2)
        J_polar = np.array([[x / r, y / r], [-y / r2, x / r2]])
        J = J_polar @ J_p
        z.append([r, math.atan2(y, x)])
        cov.append(J @ f.covariance_xy @ J.T)
    return np.array(z).reshape(-1, 2), np.array(cov).reshape(-1, 2, 2)


def test_laser_observations_match_the_features_moved_to_the_body(shared_data: Path) -> None:
    scans = _lmd_scans(shared_data / "sick_cola" / "20210302_lms111.pcapng.json")[:40]
    options = core.LaserFeatureOptions(max_range_m=60.0)
    mount = (0.8, -0.3, math.radians(-30.0))
    total = 0
    for ranges, angles in scans:
        z, cov = core.laser_observations(ranges, angles, mount, options)
        z_ref, cov_ref = _body_range_bearing_reference(
            core.extract_laser_features(ranges, angles, options), mount
        )
        assert z.shape == z_ref.shape
        assert cov.shape == cov_ref.shape
        np.testing.assert_allclose(z, z_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(cov, cov_ref, rtol=1e-10, atol=1e-15)
        assert np.array_equal(cov, cov.transpose(0, 2, 1))
        total += z.shape[0]
    assert total > 40  # the capture's scans hold features


def test_laser_observations_of_an_empty_scan() -> None:
    angles = np.linspace(-1.0, 1.0, 50)
    z, cov = core.laser_observations(np.full(50, np.inf), angles, (0.0, 0.0, 0.0))
    assert z.shape == (0, 2)
    assert cov.shape == (0, 2, 2)
    with pytest.raises(ValueError, match="length"):
        core.laser_observations([1.0, 2.0], [0.0], (0.0, 0.0, 0.0))
