"""GTSAM twins of our pose graphs, for reference values in tests (and the benchmarks).

The GTSAM graph is built from our parsed edges (same measurements, same information, same
initial poses), with its gauge fixed by a tight prior on our fixed node, as the issue asks.
SE(3) information matrices are permuted from our (translation, rotation) order to GTSAM's
(rotation, translation) order.
"""

from __future__ import annotations

import gtsam
import numpy as np

from cslam_hil.core import PoseGraph, PoseGraphOptions

PRIOR_SIGMA = 1e-6
_PERM = [3, 4, 5, 0, 1, 2]


def gtsam_pose(row: np.ndarray) -> gtsam.Pose2 | gtsam.Pose3:
    if row.shape[0] == 3:
        return gtsam.Pose2(float(row[0]), float(row[1]), float(row[2]))
    rot = gtsam.Rot3.Quaternion(float(row[6]), float(row[3]), float(row[4]), float(row[5]))
    return gtsam.Pose3(rot, gtsam.Point3(float(row[0]), float(row[1]), float(row[2])))


def to_gtsam(graph: PoseGraph) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    ids = graph.node_ids()
    poses = graph.poses()
    edges = graph.edges()
    factors = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for node_id, row in zip(ids, poses, strict=True):
        values.insert(int(node_id), gtsam_pose(row))
    three_d = graph.dimension == 3
    for a, b, z, info, active in zip(
        edges.from_ids,
        edges.to_ids,
        edges.measurements,
        edges.information,
        edges.active,
        strict=True,
    ):
        if not active:
            continue
        if three_d:
            model = gtsam.noiseModel.Gaussian.Information(info[np.ix_(_PERM, _PERM)])
            factors.add(gtsam.BetweenFactorPose3(int(a), int(b), gtsam_pose(z), model))
        else:
            model = gtsam.noiseModel.Gaussian.Information(info)
            factors.add(gtsam.BetweenFactorPose2(int(a), int(b), gtsam_pose(z), model))
    fixed = [int(i) for i in ids if graph.is_fixed(int(i))] or [int(ids[0])]
    for node_id in fixed:
        row = poses[list(ids).index(node_id)]
        if three_d:
            prior = gtsam.noiseModel.Isotropic.Sigma(6, PRIOR_SIGMA)
            factors.add(gtsam.PriorFactorPose3(node_id, gtsam_pose(row), prior))
        else:
            prior = gtsam.noiseModel.Isotropic.Sigma(3, PRIOR_SIGMA)
            factors.add(gtsam.PriorFactorPose2(node_id, gtsam_pose(row), prior))
    return factors, values


def gtsam_lm(
    factors: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    relative_tol: float,
    max_iterations: int = 100,
    linear_solver: str = "MULTIFRONTAL_CHOLESKY",
) -> tuple[gtsam.Values, int]:
    params = gtsam.LevenbergMarquardtParams()
    params.setLinearSolverType(linear_solver)
    params.setRelativeErrorTol(relative_tol)
    params.setAbsoluteErrorTol(0.0)
    params.setMaxIterations(max_iterations)
    optimizer = gtsam.LevenbergMarquardtOptimizer(factors, values, params)
    result = optimizer.optimize()
    return result, int(optimizer.iterations())


def positions(graph: PoseGraph) -> np.ndarray:
    return graph.poses()[:, :2] if graph.dimension == 2 else graph.poses()[:, :3]


TIGHT = PoseGraphOptions(function_tolerance=1e-12, gradient_tolerance=1e-14, max_iterations=200)
