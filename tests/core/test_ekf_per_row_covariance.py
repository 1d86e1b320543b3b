"""EKF-SLAM range-bearing scans with one covariance per observation, through the Python API:
shapes and errors, equality with the shared-covariance call, and a scan with distinct
covariances against GTSAM's MAP estimate of the same prior and factors."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import numpy.typing as npt
import pytest

from cslam_hil.core import EkfSlam, EkfSlamOptions

FloatArray = npt.NDArray[np.float64]

CORNER = np.diag([0.02**2, 0.003**2])  # a corner from two fitted lines
POINT = np.array([[0.3**2, 0.5 * 0.3 * 0.03], [0.5 * 0.3 * 0.03, 0.03**2]])  # correlated
MID = np.diag([0.1**2, 0.01**2])
POSE_COV = np.diag([0.04, 0.04, 1e-4])
LANDMARKS = np.array([[6.0, 1.0], [2.0, 5.0], [-3.0, 4.0]])
LANDMARK_VAR = 0.09
Z = np.array([[6.2, 0.17], [5.3, 1.18], [5.1, 2.2]])
R_ROWS = np.stack([CORNER, POINT, MID])


def _filter(association: str = "known") -> EkfSlam:
    """Pose at the origin (0.2 m, 0.01 rad), three landmarks (0.3 m), independent priors."""
    f = EkfSlam(
        EkfSlamOptions(
            association=association,  # type: ignore[arg-type]
            individual_gate_probability=1 - 1e-9,
            new_feature_gate_probability=1 - 1e-10,
        )
    )
    x = np.concatenate([np.zeros(3), LANDMARKS.ravel()])
    P = np.zeros((9, 9))
    P[:3, :3] = POSE_COV
    P[3:, 3:] = LANDMARK_VAR * np.eye(6)
    f.set_state(x, P, [0, 1, 2])
    return f


def test_covariance_shape_must_be_shared_or_one_per_row() -> None:
    f = _filter("jcbb")
    for bad in (np.eye(3), np.zeros((2,)), np.stack([CORNER] * 2), np.zeros((3, 2, 3))):
        with pytest.raises(ValueError, match=r"covariance must have shape \(2, 2\).*\(3, 2, 2\)"):
            f.update_range_bearing(Z, covariance=bad)
        with pytest.raises(ValueError, match=r"covariance must have shape \(2, 2\).*\(3, 2, 2\)"):
            f.associate(Z, bad)
    not_pd = R_ROWS.copy()
    not_pd[2] = [[0.01, 0.02], [0.02, 0.01]]
    with pytest.raises(ValueError, match=r"covariances\[2\] must be symmetric positive definite"):
        f.update_range_bearing(Z, covariance=not_pd)
    with pytest.raises(ValueError, match=r"covariances\[2\] must be symmetric positive definite"):
        f.associate(Z, not_pd, mode="nearest")
    nan = R_ROWS.copy()
    nan[1, 0, 0] = math.nan
    with pytest.raises(ValueError, match=r"covariances\[1\] must be finite"):
        f.update_range_bearing(Z, [0, 1, 2], nan)
    assert f.counts["accepted"] == 0  # nothing was applied


@pytest.mark.parametrize("association", ["known", "nearest", "jcbb"])
def test_repeated_per_row_covariance_equals_shared_bit_for_bit(association: str) -> None:
    shared, per_row = _filter(association), _filter(association)
    ids = [0, 1, 2] if association == "known" else None
    a = shared.update_range_bearing(Z, ids, MID)
    b = per_row.update_range_bearing(Z, ids, np.stack([MID] * 3))
    assert a == b
    np.testing.assert_array_equal(shared.state, per_row.state)
    np.testing.assert_array_equal(shared.covariance, per_row.covariance)


def test_associate_takes_per_row_covariances() -> None:
    f = _filter("jcbb")
    np.testing.assert_array_equal(f.associate(Z, R_ROWS), [0, 1, 2])
    np.testing.assert_array_equal(f.associate(Z, R_ROWS, mode="nearest"), [0, 1, 2])


def _gtsam_reference(
    R: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, list[FloatArray]]:
    """MAP pose, pose covariance (map frame), landmarks and their covariances from GTSAM for
    the filter's prior and one BearingRange factor per observation with its own noise."""
    x0 = gtsam.symbol("x", 0)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    # At heading 0 the Pose2 tangent (body frame) is the map frame to first order.
    graph.add(
        gtsam.PriorFactorPose2(
            x0, gtsam.Pose2(0.0, 0.0, 0.0), gtsam.noiseModel.Gaussian.Covariance(POSE_COV)
        )
    )
    values.insert(x0, gtsam.Pose2(0.0, 0.0, 0.0))
    for k, m in enumerate(LANDMARKS):
        lk = gtsam.symbol("l", k)
        graph.add(
            gtsam.PriorFactorPoint2(lk, m, gtsam.noiseModel.Isotropic.Sigma(2, LANDMARK_VAR**0.5))
        )
        values.insert(lk, m)
        # GTSAM's measurement is (bearing, range): the covariance is permuted.
        noise = gtsam.noiseModel.Gaussian.Covariance(np.ascontiguousarray(R[k][::-1, ::-1]))
        graph.add(gtsam.BearingRangeFactor2D(x0, lk, gtsam.Rot2(Z[k, 1]), Z[k, 0], noise))
    params = gtsam.GaussNewtonParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-14)
    result = gtsam.GaussNewtonOptimizer(graph, values, params).optimize()
    marginals = gtsam.Marginals(graph, result)
    pose = result.atPose2(x0)
    c, s = math.cos(pose.theta()), math.sin(pose.theta())
    J = np.eye(3)  # body-frame tangent -> map frame
    J[:2, :2] = [[c, -s], [s, c]]
    pose_cov = J @ marginals.marginalCovariance(x0) @ J.T
    lms = np.array([result.atPoint2(gtsam.symbol("l", k)) for k in range(3)])
    lm_covs = [marginals.marginalCovariance(gtsam.symbol("l", k)) for k in range(3)]
    return np.array([pose.x(), pose.y(), pose.theta()]), pose_cov, lms, lm_covs


def _normalized(a: FloatArray, ref: FloatArray) -> float:
    """max |a - ref| with each entry scaled by sqrt(ref_ii ref_jj) (correlation units)."""
    d = np.sqrt(np.diag(ref))
    return float(np.max(np.abs(a - ref) / np.outer(d, d)))


def test_scan_with_per_row_covariances_matches_gtsam_map() -> None:
    pose, pose_cov, lms, lm_covs = _gtsam_reference(R_ROWS)
    f = _filter()
    results = f.update_range_bearing(Z, [0, 1, 2], R_ROWS)
    assert all(r.accepted for r in results)
    # The EKF re-linearizes once per row where GTSAM iterates to the MAP: measured gaps are
    # below 0.006 sigma (means) and 0.4 % (covariances); swapping the rows' covariances
    # moves the landmark covariances by 15-25 %.
    np.testing.assert_array_less(np.abs(f.pose - pose) / np.sqrt(np.diag(pose_cov)), 0.01)
    assert _normalized(f.pose_covariance, pose_cov) < 0.01
    for k in range(3):
        err = (f.feature_positions[k] - lms[k]) / np.sqrt(np.diag(lm_covs[k]))
        np.testing.assert_array_less(np.abs(err), 0.01)
        assert _normalized(f.feature_covariances[k], lm_covs[k]) < 0.01

    swapped = _filter()
    swapped.update_range_bearing(Z, [0, 1, 2], R_ROWS[::-1].copy())
    worst = max(_normalized(swapped.feature_covariances[k], lm_covs[k]) for k in range(3))
    assert worst > 0.1
