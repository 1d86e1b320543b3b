"""The batch smoother's factors against GTSAM's same factors (residuals and Jacobians), and a
small problem solved by both to the same optimum and cost."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from cslam_hil.core import se2
from cslam_hil.core.pose_graph import RobustKernel
from cslam_hil.core.smoother import BatchSmoother, SmootherOptions, range_bearing_residual

HUBER = 1.345


def _vec(p: gtsam.Pose2) -> np.ndarray:
    return np.array([p.x(), p.y(), p.theta()])


def _gtsam_range_bearing(z: np.ndarray, pose: np.ndarray, point: np.ndarray):  # type: ignore[no-untyped-def]
    """GTSAM's BearingRangeFactor2D error h - z (bearing, range) and its Jacobians (unit
    noise), reordered to our (range, bearing)."""
    factor = gtsam.BearingRangeFactor2D(
        1, 2, gtsam.Rot2(z[1]), z[0], gtsam.noiseModel.Unit.Create(2)
    )
    values = gtsam.Values()
    values.insert(1, gtsam.Pose2(*pose))
    values.insert(2, point)
    err = factor.unwhitenedError(values)
    linear = factor.linearize(values)
    A, _ = linear.jacobian()
    swap = [1, 0]
    return err[swap], A[swap, :3], A[swap, 3:]


@pytest.mark.parametrize("seed", range(5))
def test_range_bearing_residual_and_jacobians_equal_gtsam(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pose = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-np.pi, np.pi)])
    point = pose[:2] + rng.uniform(1.0, 5.0) * np.array([np.cos(seed), np.sin(seed)])
    z = np.array([rng.uniform(1.0, 6.0), rng.uniform(-1.0, 1.0)])
    r, J_x, J_p = range_bearing_residual(z, pose, point)
    g_r, g_x, g_p = _gtsam_range_bearing(z, pose, point)
    np.testing.assert_allclose(r, g_r, atol=1e-12)
    # GTSAM's Pose2 chart differs from Exp only at second order: Jacobians at the point agree.
    np.testing.assert_allclose(J_x, g_x, atol=1e-9)
    np.testing.assert_allclose(J_p, g_p, atol=1e-12)


def _small_problem(with_gtsam: bool):  # type: ignore[no-untyped-def]
    """Two robots, four landmarks, noisy measurements, one gross outlier, one sighting."""
    rng = np.random.default_rng(7)
    truth_a = [np.array([0.0, 0.0, 0.0])]
    truth_b = [np.array([1.0, 3.0, -0.5])]
    step = np.array([0.5, 0.0, 0.15])
    for _ in range(15):
        truth_a.append(se2.compose(truth_a[-1], step))
        truth_b.append(se2.compose(truth_b[-1], step * [1.0, 1.0, -1.0]))
    poses = np.array(truth_a + truth_b)
    landmarks = np.array([[2.0, 1.5], [-1.0, 2.0], [3.0, -1.0], [0.5, 4.5]])
    odo_info = np.diag([1 / 0.02**2, 1 / 0.01**2, 1 / 0.01**2])
    meas_info = np.diag([1 / 0.1**2, 1 / 0.02**2])
    n = len(truth_a)
    odo_from = np.r_[np.arange(n - 1), n + np.arange(n - 1)]
    odo_to = odo_from + 1
    deltas = se2.between(poses[odo_from], poses[odo_to]) + rng.normal(
        0, [0.02, 0.01, 0.01], (2 * n - 2, 3)
    )
    obs_pose, obs_lm, obs_z = [], [], []
    for i, p in enumerate(poses):
        for j, m in enumerate(landmarks):
            d = m - p[:2]
            z = [
                np.hypot(*d) + rng.normal(0, 0.1),
                se2.wrap_angle(np.arctan2(d[1], d[0]) - p[2] + rng.normal(0, 0.02)),
            ]
            obs_pose.append(i)
            obs_lm.append(j)
            obs_z.append(z)
    obs_z_arr = np.array(obs_z, dtype=np.float64)
    obs_z_arr[5, 0] += 2.0  # a misread range
    d = poses[n + 3, :2] - poses[3, :2]
    sight_z = np.array([[np.hypot(*d), se2.wrap_angle(np.arctan2(d[1], d[0]) - poses[3, 2])]])
    start = poses + rng.normal(0, [0.3, 0.3, 0.1], poses.shape)
    start[0] = poses[0]
    start[n] = poses[n]
    lm_start = landmarks + rng.normal(0, 0.3, landmarks.shape)

    s = BatchSmoother()
    s.add_poses(start)
    s.add_landmarks(lm_start)
    prior_info = np.eye(3) * 1e6
    s.add_pose_prior(0, poses[0], prior_info)
    s.add_pose_prior(n, poses[n], prior_info)
    s.add_odometry(odo_from, odo_to, deltas, odo_info)
    s.add_landmark_observations(obs_pose, obs_lm, obs_z_arr, meas_info, RobustKernel.HUBER, HUBER)
    s.add_pose_observations([3], [n + 3], sight_z, meas_info, RobustKernel.HUBER, HUBER)
    if not with_gtsam:
        return s, None, None, poses, landmarks
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for i, p in enumerate(start):
        values.insert(gtsam.symbol("x", i), gtsam.Pose2(*p))
    for j, m in enumerate(lm_start):
        values.insert(gtsam.symbol("l", j), m)
    for k in (0, n):
        graph.add(
            gtsam.PriorFactorPose2(
                gtsam.symbol("x", k),
                gtsam.Pose2(*poses[k]),
                gtsam.noiseModel.Gaussian.Information(prior_info),
            )
        )
    for a, b, dd in zip(odo_from, odo_to, deltas, strict=True):
        graph.add(
            gtsam.BetweenFactorPose2(
                gtsam.symbol("x", int(a)),
                gtsam.symbol("x", int(b)),
                gtsam.Pose2(*dd),
                gtsam.noiseModel.Gaussian.Information(odo_info),
            )
        )
    robust = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(HUBER),
        gtsam.noiseModel.Diagonal.Sigmas(np.array([0.02, 0.1])),
    )
    for i, j, z in zip(obs_pose, obs_lm, obs_z_arr, strict=True):
        graph.add(
            gtsam.BearingRangeFactor2D(
                gtsam.symbol("x", i), gtsam.symbol("l", j), gtsam.Rot2(z[1]), z[0], robust
            )
        )
    graph.add(
        gtsam.BearingRangeFactorPose2(
            gtsam.symbol("x", 3),
            gtsam.symbol("x", n + 3),
            gtsam.Rot2(sight_z[0, 1]),
            sight_z[0, 0],
            robust,
        )
    )
    return s, graph, values, poses, landmarks


def test_small_problem_reaches_gtsams_optimum_and_cost() -> None:
    s, graph, values, truth, landmarks = _small_problem(with_gtsam=True)
    summary = s.optimize(SmootherOptions(function_tolerance=1e-12))
    assert summary.termination == "converged", summary.message
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(0.0)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    g_poses = np.array([_vec(result.atPose2(gtsam.symbol("x", i))) for i in range(truth.shape[0])])
    g_lm = np.array([result.atPoint2(gtsam.symbol("l", j)) for j in range(landmarks.shape[0])])
    np.testing.assert_allclose(s.poses(), g_poses, atol=1e-6)
    np.testing.assert_allclose(s.landmarks(), g_lm, atol=1e-6)
    assert summary.final_cost == pytest.approx(graph.error(result), rel=1e-6)
    # And the solution is close to the truth the measurements came from.
    assert np.max(np.hypot(*(s.landmarks() - landmarks).T)) < 0.15
    # The misread range is the one observation far outside the noise.
    chi2 = s.observation_chi2()
    assert int(np.argmax(chi2)) == 5
    assert chi2[5] > 100


def test_bad_arrays_raise_value_errors() -> None:
    s = BatchSmoother()
    s.add_poses(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="poses must have shape"):
        s.add_poses(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="unknown pose index 5"):
        s.add_odometry([0], [5], np.zeros((1, 3)), np.eye(3))
    with pytest.raises(ValueError, match="not positive definite"):
        s.add_odometry([0], [1], np.zeros((1, 3)), -np.eye(3))
    with pytest.raises(ValueError, match="range must be finite and > 0"):
        s.add_pose_observations([0], [1], [[-1.0, 0.0]], np.eye(2))
    with pytest.raises(ValueError, match="max_iterations"):
        s.optimize(SmootherOptions(max_iterations=0))
