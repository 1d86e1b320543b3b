"""Reference solvers for the pose-graph benchmarks: GTSAM (LM, GN, iSAM2) and g2o (g2opy),
built from our parsed graphs so that every tool solves the same data from the same start."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np

from cslam_hil.core import PoseGraph

_PERM = [3, 4, 5, 0, 1, 2]  # our (t, r) tangent order -> GTSAM's (r, t)


@dataclass
class Run:
    seconds: float
    iterations: int
    error: float  # GTSAM's graph error of the result (our definition)
    note: str = ""


def gtsam_pose(row: np.ndarray) -> Any:
    if row.shape[0] == 3:
        return gtsam.Pose2(float(row[0]), float(row[1]), float(row[2]))
    rot = gtsam.Rot3.Quaternion(float(row[6]), float(row[3]), float(row[4]), float(row[5]))
    return gtsam.Pose3(rot, gtsam.Point3(float(row[0]), float(row[1]), float(row[2])))


def gtsam_between(a: int, b: int, z: np.ndarray, info: np.ndarray, three_d: bool) -> Any:
    if three_d:
        model = gtsam.noiseModel.Gaussian.Information(info[np.ix_(_PERM, _PERM)])
        return gtsam.BetweenFactorPose3(a, b, gtsam_pose(z), model)
    return gtsam.BetweenFactorPose2(
        a, b, gtsam_pose(z), gtsam.noiseModel.Gaussian.Information(info)
    )


def gtsam_prior(node_id: int, row: np.ndarray) -> Any:
    if row.shape[0] == 7:
        return gtsam.PriorFactorPose3(
            node_id, gtsam_pose(row), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)
        )
    return gtsam.PriorFactorPose2(
        node_id, gtsam_pose(row), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)
    )


def to_gtsam(graph: PoseGraph) -> tuple[Any, Any]:
    ids = graph.node_ids()
    poses = graph.poses()
    edges = graph.edges()
    factors = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for node_id, row in zip(ids, poses, strict=True):
        values.insert(int(node_id), gtsam_pose(row))
    three_d = graph.dimension == 3
    for a, b, z, info in zip(
        edges.from_ids, edges.to_ids, edges.measurements, edges.information, strict=True
    ):
        factors.add(gtsam_between(int(a), int(b), z, info, three_d))
    fixed = [k for k, i in enumerate(ids) if graph.is_fixed(int(i))] or [0]
    for k in fixed:
        factors.add(gtsam_prior(int(ids[k]), poses[k]))
    return factors, values


def run_gtsam(
    factors: Any, values: Any, method: str, rel_tol: float, max_it: int
) -> tuple[Run, Any]:
    params = gtsam.LevenbergMarquardtParams() if method == "lm" else gtsam.GaussNewtonParams()
    params.setRelativeErrorTol(rel_tol)
    params.setAbsoluteErrorTol(0.0)
    params.setMaxIterations(max_it)
    t0 = time.perf_counter()
    try:
        if method == "lm":
            opt = gtsam.LevenbergMarquardtOptimizer(factors, values, params)
        else:
            opt = gtsam.GaussNewtonOptimizer(factors, values, params)
        result = opt.optimize()
    except RuntimeError as exc:  # indeterminant system
        return Run(
            time.perf_counter() - t0, 0, float("nan"), f"failed: {str(exc).split(chr(10))[1][:40]}"
        ), None
    seconds = time.perf_counter() - t0
    return Run(seconds, int(opt.iterations()), float(factors.error(result))), result


def _rotation(q_xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = q_xyzw / np.linalg.norm(q_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _quaternion(R: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix (Shepperd's method)."""
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = s / 4
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    return np.asarray(q)


def _iso(g2o: Any, row: np.ndarray) -> Any:
    m = np.eye(4)
    m[:3, :3] = _rotation(row[3:7])
    m[:3, 3] = row[:3]
    return g2o.Isometry3d(m)


def g2o_available() -> str:
    """'' when g2opy imports, else the reason."""
    try:
        import g2opy  # noqa: F401
    except ImportError as exc:
        return f"g2opy not importable: {exc}"
    return ""


def run_g2o(graph: PoseGraph, rel_tol: float, max_it: int) -> tuple[Run, np.ndarray]:
    """g2o LM (Eigen sparse Cholesky: the g2opy wheel has no CHOLMOD), stopped by g2o's own
    SparseOptimizerTerminateAction at a relative chi2 decrease below rel_tol. g2o's EdgeSE2 /
    EdgeSE3 residuals differ from GTSAM's Log (plain translation, quaternion vector), so its
    optimum differs slightly; the error reported is GTSAM's, of g2o's result."""
    import g2opy as g2o

    three_d = graph.dimension == 3
    opt = g2o.SparseOptimizer()
    if three_d:
        solver = g2o.BlockSolverSE3(g2o.LinearSolverEigenSE3())
    else:
        solver = g2o.BlockSolverSE2(g2o.LinearSolverEigenSE2())
    opt.set_algorithm(g2o.OptimizationAlgorithmLevenberg(solver))
    ids = graph.node_ids()
    poses = graph.poses()
    for k, (node_id, row) in enumerate(zip(ids, poses, strict=True)):
        if three_d:
            v = g2o.VertexSE3()
            v.set_estimate(_iso(g2o, row))
        else:
            v = g2o.VertexSE2()
            v.set_estimate(g2o.SE2(row[0], row[1], row[2]))
        v.set_id(int(node_id))
        v.set_fixed(
            graph.is_fixed(int(node_id))
            or (k == 0 and not any(graph.is_fixed(int(i)) for i in ids[:1]))
        )
        opt.add_vertex(v)
    edges = graph.edges()
    for a, b, z, info in zip(
        edges.from_ids, edges.to_ids, edges.measurements, edges.information, strict=True
    ):
        if three_d:
            e = g2o.EdgeSE3()
            e.set_measurement(_iso(g2o, z))
        else:
            e = g2o.EdgeSE2()
            e.set_measurement(g2o.SE2(z[0], z[1], z[2]))
        e.set_vertex(0, opt.vertex(int(a)))
        e.set_vertex(1, opt.vertex(int(b)))
        e.set_information(info)
        opt.add_edge(e)
    action = g2o.SparseOptimizerTerminateAction()
    action.set_gain_threshold(rel_tol)
    action.set_max_iterations(max_it)
    opt.add_post_iteration_action(action)
    t0 = time.perf_counter()
    opt.initialize_optimization()
    iterations = opt.optimize(max_it)
    seconds = time.perf_counter() - t0
    rows = []
    for node_id in ids:
        est = opt.vertex(int(node_id)).estimate()
        if three_d:
            m = np.asarray(est.matrix())
            rows.append([*m[:3, 3], *_quaternion(m[:3, :3])])
        else:
            v = est.to_vector()
            rows.append([v[0], v[1], v[2]])
    out = np.asarray(rows)
    probe = graph  # evaluate g2o's poses with our (GTSAM's) error, then restore
    saved = probe.poses()
    probe.set_poses(out)
    err = probe.error()
    probe.set_poses(saved)
    return Run(seconds, int(iterations), err), out
