"""Pose-graph optimization against GTSAM on every shared graph, plus the error convention,
marginal covariances, files (round trips, line-numbered errors) and the incremental mode.

The final error of our Levenberg-Marquardt must equal GTSAM LM's within 1e-6 relative on
every graph in ``pose_graphs_2d`` and ``pose_graphs_3d``, both started from the same initial
guess and run to tight tolerances. torus3D is the exception the issue names: from its file
guess every batch solver stalls near 29 950; the test shows that a spanning-tree start
reaches a lower error than that.
"""

from __future__ import annotations

from pathlib import Path

import gtsam
import numpy as np
import pytest
from pgo_gtsam import TIGHT, gtsam_lm, gtsam_pose, to_gtsam

from cslam_hil.core import (
    GraphFormat,
    GraphParseError,
    IncrementalOptions,
    IncrementalPoseGraph,
    InitMode,
    PoseGraph,
    PoseGraphOptions,
    parse_pose_graph,
    read_pose_graph,
)

# (folder/file, format, initialization). Two graphs need a word:
# - input_INTEL_g2o.g2o has nearly singular information matrices (det/trace^2 ~ 1e-4):
#   GTSAM's Cholesky declares the system indeterminate at the first step from any start, and
#   from the file or odometry guess every LM (ours, GTSAM-QR) crawls for hundreds of
#   iterations. It is compared from the spanning-tree start against GTSAM LM with its QR
#   solver (GTSAM_QR below).
# - cubicle.g2o has indefinite information matrices (eigenvalues down to -1.6e5 beside
#   1.7e7, see its line 5753), which no Gaussian model accepts: it is compared after
#   repair_information (nearest positive-definite matrices), the same matrices for both.
# - ais2klinik.g2o (15 115 nodes) and cubicle.g2o (5 750 SE(3) nodes): GTSAM LM needs
#   112 iterations and ~3 minutes (ais2klinik) and ~100 s (cubicle) from the file guess on
#   this machine, over the whole suite's budget for this part. The test runs
#   GTSAM LM warm-started from our optimum instead: GTSAM must agree on its error and find
#   nothing lower (our point is GTSAM's optimum); the cold start vs GTSAM is in
#   bench/bench_pgo.py.
GTSAM_QR = {"pose_graphs_2d/input_INTEL_g2o.g2o"}
WARM_START_ONLY = {"pose_graphs_2d/ais2klinik.g2o", "pose_graphs_3d/cubicle.g2o"}
GRAPHS = [
    ("pose_graphs_2d/CSAIL.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/CSAIL_P_toro.graph", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/FR079_P_toro.graph", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/FRH_P_toro.graph", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/MIT.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/ais2klinik.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/gtsam_example.graph", GraphFormat.GTSAM_GRAPH, InitMode.FILE),
    ("pose_graphs_2d/gtsam_pose2example.txt", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/gtsam_w100.graph", GraphFormat.GTSAM_GRAPH, InitMode.FILE),
    ("pose_graphs_2d/input_INTEL_g2o.g2o", GraphFormat.AUTO, InitMode.SPANNING_TREE),
    ("pose_graphs_2d/input_M3500_g2o.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/input_MITb_g2o.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/intel.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_2d/manhattan.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/cubicle.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/gtsam_pose3example-grid.txt", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/gtsam_pose3example.txt", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/kitti_00.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/kitti_02.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/kitti_05.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/smallGrid3D.g2o", GraphFormat.AUTO, InitMode.FILE),
    ("pose_graphs_3d/tinyGrid3D.g2o", GraphFormat.AUTO, InitMode.FILE),
]


def test_every_shared_graph_is_listed(shared_data: Path) -> None:
    listed = {name for name, _, _ in GRAPHS} | {"pose_graphs_3d/torus3D.g2o"}
    on_disk = {
        f"{p.parent.name}/{p.name}"
        for folder in ("pose_graphs_2d", "pose_graphs_3d")
        for p in (shared_data / folder).iterdir()
        if p.name != "SOURCE.txt"
    }
    assert on_disk == listed


@pytest.mark.parametrize(("name", "fmt", "init"), GRAPHS, ids=[g[0] for g in GRAPHS])
def test_final_error_equals_gtsam_levenberg_marquardt(
    shared_data: Path, name: str, fmt: GraphFormat, init: InitMode
) -> None:
    graph = read_pose_graph(shared_data / name, fmt, init, repair_information=True).graph
    factors, values = to_gtsam(graph)
    # Same starting point: GTSAM's error of our initial guess is our initial error.
    assert factors.error(values) == pytest.approx(graph.error(), rel=1e-9, abs=1e-12)
    summary = graph.optimize(TIGHT)
    assert summary.termination == "converged", summary.message
    solver = "MULTIFRONTAL_QR" if name in GTSAM_QR else "MULTIFRONTAL_CHOLESKY"
    if name in WARM_START_ONLY:
        factors, values = to_gtsam(graph)
        assert factors.error(values) == pytest.approx(summary.final_error, rel=1e-9)
    result, _ = gtsam_lm(factors, values, 1e-12, max_iterations=200, linear_solver=solver)
    reference = factors.error(result)
    # Near-zero optima (consistent toy graphs) compare on the scale of the initial error.
    assert abs(summary.final_error - reference) <= 1e-6 * reference + 1e-12 * summary.initial_error
    assert summary.final_error < summary.initial_error


def test_torus3d_spanning_tree_start_beats_the_file_start_plateau(shared_data: Path) -> None:
    graph = read_pose_graph(shared_data / "pose_graphs_3d/torus3D.g2o", init=InitMode.SPANNING_TREE)
    summary = graph.graph.optimize(PoseGraphOptions(max_iterations=100))
    assert summary.final_error < 29_950.0
    # The same start with GTSAM reaches the same optimum.
    factors, values = to_gtsam(
        read_pose_graph(
            shared_data / "pose_graphs_3d/torus3D.g2o", init=InitMode.SPANNING_TREE
        ).graph
    )
    result, _ = gtsam_lm(factors, values, relative_tol=1e-6)
    assert summary.final_error == pytest.approx(factors.error(result), rel=1e-5)


def _random_pose(rng: np.random.Generator, dim: int) -> np.ndarray:
    if dim == 2:
        return np.array([*rng.normal(0, 2, 2), rng.uniform(-np.pi, np.pi)])
    q = rng.normal(size=4)
    return np.concatenate([rng.normal(0, 2, 3), q / np.linalg.norm(q)])


@pytest.mark.parametrize("dim", [2, 3])
def test_error_convention_is_gtsams_for_large_residuals(dim: int) -> None:
    # Random poses and measurements far from consistent (angles up to pi) with dense random
    # information: equal errors pin down Log, its V-matrix and the tangent order.
    rng = np.random.default_rng(11 + dim)
    d = 3 if dim == 2 else 6
    for _ in range(40):
        g = PoseGraph(dim)
        g.add_nodes([0, 1], np.stack([_random_pose(rng, dim), _random_pose(rng, dim)]))
        a = rng.normal(size=(d, d))
        info = a @ a.T + d * np.eye(d)
        g.add_edge(0, 1, _random_pose(rng, dim), info)
        factors, values = to_gtsam(g)
        assert g.error() == pytest.approx(factors.error(values), rel=1e-9)


@pytest.mark.parametrize("name", ["pose_graphs_2d/intel.g2o", "pose_graphs_3d/smallGrid3D.g2o"])
def test_marginal_covariances_match_gtsam_marginals(shared_data: Path, name: str) -> None:
    graph = read_pose_graph(shared_data / name).graph
    graph.optimize(TIGHT)
    factors, _ = to_gtsam(graph)
    values = gtsam.Values()
    for node_id, row in zip(graph.node_ids(), graph.poses(), strict=True):
        values.insert(int(node_id), gtsam_pose(row))
    marginals = gtsam.Marginals(factors, values)
    ids = graph.node_ids()[[1, len(graph.node_ids()) // 2, -1]]
    ours = graph.marginal_covariances(ids)
    perm = [0, 1, 2] if graph.dimension == 2 else [3, 4, 5, 0, 1, 2]
    for k, node_id in enumerate(ids):
        ref = marginals.marginalCovariance(int(node_id))
        mine = ours[k][np.ix_(perm, perm)]
        np.testing.assert_allclose(mine, ref, rtol=1e-5, atol=1e-9 * np.abs(ref).max())


def test_g2o_and_toro_writers_round_trip_exactly(shared_data: Path, tmp_path: Path) -> None:
    graph = read_pose_graph(shared_data / "pose_graphs_2d/intel.g2o").graph
    graph.optimize()
    for fmt in ("g2o", "toro"):
        path = tmp_path / f"out.{fmt}"
        graph.write(path, fmt)
        back = read_pose_graph(path).graph
        np.testing.assert_array_equal(back.poses(), graph.poses())
        np.testing.assert_array_equal(back.edges().information, graph.edges().information)
        assert back.error() == graph.error()
    graph3 = read_pose_graph(shared_data / "pose_graphs_3d/smallGrid3D.g2o").graph
    graph3.write(tmp_path / "g3.g2o")
    back3 = read_pose_graph(tmp_path / "g3.g2o").graph
    np.testing.assert_array_equal(back3.poses(), graph3.poses())
    assert back3.error() == graph3.error()


def test_toro_information_order_differs_from_g2o(shared_data: Path) -> None:
    # CSAIL.g2o and CSAIL_P_toro.graph hold the same edges; their translation information is
    # expressed in differently rotated frames, but the rotation entry I33 and the rotation
    # invariants of the xy block (trace, determinant) agree only if TORO's order
    # (I11 I12 I22 I33 I13 I23) is read as such.
    g2o = read_pose_graph(shared_data / "pose_graphs_2d/CSAIL.g2o").graph.edges()
    toro = read_pose_graph(shared_data / "pose_graphs_2d/CSAIL_P_toro.graph").graph.edges()
    np.testing.assert_array_equal(g2o.from_ids, toro.from_ids)
    a, b = g2o.information, toro.information
    np.testing.assert_allclose(b[:, 2, 2], a[:, 2, 2], rtol=1e-6)
    np.testing.assert_allclose(
        np.trace(b[:, :2, :2], axis1=1, axis2=2),
        np.trace(a[:, :2, :2], axis1=1, axis2=2),
        rtol=1e-6,
    )
    np.testing.assert_allclose(np.linalg.det(b[:, :2, :2]), np.linalg.det(a[:, :2, :2]), rtol=1e-4)


def test_indefinite_information_is_an_error_unless_repaired(shared_data: Path) -> None:
    path = shared_data / "pose_graphs_3d/cubicle.g2o"
    with pytest.raises(GraphParseError, match=r"^line 5753: .*not positive definite"):
        read_pose_graph(path)
    loaded = read_pose_graph(path, repair_information=True)
    assert loaded.repaired_edges > 0
    assert np.all(np.linalg.eigvalsh(loaded.graph.edges().information) > 0.0)


def test_file_without_vertices_initializes_by_chaining_odometry(shared_data: Path) -> None:
    loaded = read_pose_graph(shared_data / "pose_graphs_2d/manhattan.g2o")
    assert loaded.num_vertices == 0
    g = loaded.graph
    e = g.edges()
    odo = (e.to_ids - e.from_ids == 1) & (e.from_ids == 0)
    np.testing.assert_allclose(g.poses()[1], e.measurements[np.flatnonzero(odo)[0]], atol=1e-12)
    # Every odometry edge is satisfied exactly by the chained guess.
    chi2 = g.edge_chi2()
    consecutive = np.flatnonzero(e.to_ids - e.from_ids == 1)
    first = {}
    for k in consecutive:
        first.setdefault(int(e.from_ids[k]), k)
    assert max(chi2[list(first.values())]) < 1e-18


@pytest.mark.parametrize(
    ("text", "line", "what"),
    [
        ("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0\n", 2, "EDGE_SE2 field 11: missing"),
        ("VERTEX_SE2 0 0 0 0\n\n# c\nVERTEX_SE2 1 a 0 0\n", 4, "'a' is not a number"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1.5 0 0 0\n", 2, "not an integer node id"),
        ("EDGE2 0 1 1 0 0 1 0 1 1 0 0 9\n", 1, "expects 11 fields after the tag, found 12"),
        ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 0\n", 1, "quaternion has zero norm"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n", 2, "is 3D but line 1"),
        ("VERTEX_SE2 0 0 0 0\nFOO 1 2\n", 2, "unknown tag 'FOO'"),
        ("VERTEX_SE2 0 0 0 nan\n", 1, "not finite"),
        ("EDGE_SE2 0 1 1 0 0 -1 0 0 1 0 1\n", 1, "not positive definite"),
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 0 1 0 0\n", 2, "duplicate vertex id 0"),
        ("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 7 1 0 0 1 0 0 1 0 1\n", 2, "node 7 which has no VERTEX"),
    ],
)
def test_malformed_lines_name_line_and_problem(text: str, line: int, what: str) -> None:
    with pytest.raises(GraphParseError, match=f"^line {line}: ") as info:
        parse_pose_graph(text)
    assert what in str(info.value)
    assert isinstance(info.value, ValueError)


def test_the_largest_2d_file_reads_every_edge(shared_data: Path) -> None:
    # ais2klinik: 2.2 MB, 31 842 lines. Its reading speed is measured in bench/bench_pgo.py.
    loaded = read_pose_graph(shared_data / "pose_graphs_2d/ais2klinik.g2o")
    assert loaded.graph.num_edges == 16727


def test_incremental_mode_reaches_the_batch_optimum(shared_data: Path) -> None:
    batch = read_pose_graph(shared_data / "pose_graphs_2d/intel.g2o").graph
    optimum = batch.optimize(TIGHT).final_error
    edges = batch.edges()
    inc = IncrementalPoseGraph(2, IncrementalOptions(global_every=100))
    order = np.argsort(np.maximum(edges.from_ids, edges.to_ids), kind="stable")
    inc.add_node(0, [0.0, 0.0, 0.0])
    k = 0
    for node in range(1, batch.num_nodes):
        # Initial guess from the current estimate of the previous node and the odometry.
        while k < len(order) and max(edges.from_ids[order[k]], edges.to_ids[order[k]]) < node:
            k += 1
        j = k
        odo = None
        while j < len(order) and max(edges.from_ids[order[j]], edges.to_ids[order[j]]) == node:
            e = order[j]
            if edges.from_ids[e] == node - 1 and edges.to_ids[e] == node:
                odo = edges.measurements[e]
            j += 1
        assert odo is not None
        prev = inc.graph.poses()[node - 1]
        c, s = np.cos(prev[2]), np.sin(prev[2])
        guess = prev + np.array([c * odo[0] - s * odo[1], s * odo[0] + c * odo[1], odo[2]])
        inc.add_node(node, guess)
        for e in order[k:j]:
            inc.add_edge(
                int(edges.from_ids[e]),
                int(edges.to_ids[e]),
                edges.measurements[e],
                edges.information[e],
            )
        k = j
        result = inc.update()
        assert result.summary.termination in ("converged", "max_iterations")
    final = inc.finish()
    assert final.final_error <= optimum * (1 + 1e-3)
