"""Metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from cslam_hil.analysis import metrics


def test_alignment_recovers_a_known_transform_exactly() -> None:
    rng = np.random.default_rng(3)
    source = rng.uniform(-50, 50, size=(200, 2))
    yaw = 0.7
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    target = source @ R.T + np.array([12.5, -3.0])
    t = metrics.align_rigid_2d(source, target)
    assert t.yaw_rad == pytest.approx(yaw, abs=1e-12)
    np.testing.assert_allclose(t.translation_m, [12.5, -3.0], atol=1e-10)
    assert t.rmse_m < 1e-10
    np.testing.assert_allclose(t.apply(source), target, atol=1e-10)


def test_alignment_has_no_scale_and_no_reflection() -> None:
    # A mirrored, scaled copy: the best rotation cannot undo either.
    source = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    target = 2.0 * source * np.array([1.0, -1.0])
    t = metrics.align_rigid_2d(source, target)
    assert np.linalg.det(t.rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(t.rotation.T @ t.rotation, np.eye(2), atol=1e-12)
    assert t.rmse_m > 0.1


def test_alignment_residual_by_hand() -> None:
    # Two points 2 m apart onto two points 4 m apart along the same line: no rotation,
    # centroids matched, each point 1 m off.
    t = metrics.align_rigid_2d(
        np.array([[-1.0, 0.0], [1.0, 0.0]]), np.array([[-2.0, 5.0], [2.0, 5.0]])
    )
    assert t.yaw_rad == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(t.translation_m, [0.0, 5.0], atol=1e-12)
    assert t.rmse_m == pytest.approx(1.0)


def test_ate_of_a_known_offset() -> None:
    t_ref = np.arange(0, 11, dtype=np.int64) * 1_000_000_000
    ref = np.column_stack((np.arange(11.0), np.zeros(11), np.zeros(11)))
    # Estimate at half-second times, offset by (0.3, 0.4): error 0.5 m everywhere.
    t_est = np.arange(0, 21, dtype=np.int64) * 500_000_000
    est = np.column_stack((t_est * 1e-9 + 0.3, np.full(21, 0.4), np.full(21, 0.1)))
    r = metrics.ate(t_est, est, t_ref, ref)
    assert r.count == 21
    assert r.rmse_m == pytest.approx(0.5)
    assert r.max_error_m == pytest.approx(0.5)
    np.testing.assert_allclose(r.error_heading_rad, 0.1)


def test_ate_rmse_and_max_by_hand_and_out_of_span_samples_dropped() -> None:
    t_ref = np.array([0, 10], dtype=np.int64)
    ref = np.zeros((2, 3))
    t_est = np.array([-5, 0, 5, 10, 15], dtype=np.int64)
    est = np.array([[9, 0, 0], [3, 0, 0], [0, 4, 0], [0, 0, 0], [9, 9, 0]], dtype=float)
    r = metrics.ate(t_est, est, t_ref, ref)
    assert r.count == 3
    assert r.rmse_m == pytest.approx(np.sqrt((9 + 16 + 0) / 3))
    assert r.max_error_m == pytest.approx(4.0)


def test_interpolation_wraps_heading_and_respects_gaps() -> None:
    t_ref = np.array([0, 10, 20, 1000], dtype=np.int64)
    ref = np.array([[0, 0, 3.0], [1, 0, -3.0], [2, 0, -3.0], [3, 0, -3.0]])
    pose, valid = metrics.interpolate_poses(np.array([5, 15, 500, 20]), t_ref, ref, max_gap_ns=100)
    # Halfway from 3.0 to -3.0 the short way round is pi (not 0).
    assert abs(pose[0, 2]) == pytest.approx(np.pi, abs=1e-12)
    np.testing.assert_array_equal(valid, [True, True, False, True])


def test_landmark_rmse_and_pooled_rmse() -> None:
    est = {1: [0.0, 0.0], 2: [3.0, 4.0], 9: [100.0, 0.0]}
    ref = {1: [0.0, 1.0], 2: [0.0, 0.0], 3: [5.0, 5.0]}
    rmse, count = metrics.landmark_rmse(est, ref)
    assert count == 2
    assert rmse == pytest.approx(np.sqrt((1 + 25) / 2))
    assert metrics.pooled_rmse([np.array([3.0]), np.array([4.0, 0.0, 0.0])]) == pytest.approx(
        np.sqrt(25 / 4)
    )


def test_mean_nees_by_hand() -> None:
    error = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    cov = np.array([np.eye(3), np.diag([1.0, 4.0, 1.0])])
    assert metrics.mean_nees(error, cov) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="covariance"):
        metrics.mean_nees(error, np.eye(3))
