"""Per-robot pose-graph files read as sessions, merged and solved (issue 15, item 4).

The files in ``multi_robot_pose_graphs`` (Distributed Gauss-Seidel's data: one g2o file per
robot, GTSAM Symbol keys, every inter-robot closure written in both robots' files) are
merged by ``read_pose_graph_sessions``. The reference is built without our reader: GTSAM's
own ``readG2o`` of each file, the factors of every file with one factor per distinct key
pair and measurement, solved by GTSAM LM; for the blocks-world sets also the merged graph
the data's authors published (``fullGraph.g2o``, plain integer ids = the Symbol's index).
"""

from __future__ import annotations

from pathlib import Path

import gtsam
import numpy as np
import pytest
from pgo_gtsam import PRIOR_SIGMA, TIGHT, gtsam_lm

from cslam_hil.core import (
    GraphFormat,
    InitMode,
    node_label,
    read_pose_graph,
    read_pose_graph_sessions,
)

SETS = [
    "dgs_example_2robots",
    "dgs_example_4robots",
    "dgs_blocks_world_2robots",
    "dgs_blocks_world_4robots",
]
INDEX_MASK = (1 << 56) - 1


def _robot_files(shared_data: Path, name: str) -> list[Path]:
    folder = shared_data / "multi_robot_pose_graphs" / name
    return sorted(p for p in folder.glob("*.g2o") if p.stem.isdigit())


def _gtsam_merged(files: list[Path]) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """GTSAM's reading of every file; a factor an earlier file has is left out."""
    factors = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    kept: dict[tuple[int, int], list[gtsam.Pose3]] = {}
    for path in files:
        graph, initial = gtsam.readG2o(str(path), True)
        keys = initial.keys()
        for key in keys:
            if not values.exists(key):
                values.insert(key, initial.atPose3(key))
        for k in range(graph.size()):
            factor = graph.at(k)
            pair = (int(factor.keys()[0]), int(factor.keys()[1]))
            measured = factor.measured()
            if any(measured.equals(m, 1e-9) for m in kept.get(pair, [])):
                continue
            kept.setdefault(pair, []).append(measured)
            factors.add(factor)
    return factors, values


def _solve(factors: gtsam.NonlinearFactorGraph, values: gtsam.Values, anchor: int) -> float:
    """GTSAM LM with the gauge on ``anchor``; returns the error of the between factors."""
    with_prior = gtsam.NonlinearFactorGraph(factors)
    prior = gtsam.noiseModel.Isotropic.Sigma(6, PRIOR_SIGMA)
    with_prior.add(gtsam.PriorFactorPose3(anchor, values.atPose3(anchor), prior))
    result, _ = gtsam_lm(with_prior, values, 1e-12, max_iterations=200)
    return float(factors.error(result))


@pytest.mark.parametrize("name", SETS)
def test_merged_sessions_solve_to_gtsam_lm_on_the_merged_graph(
    shared_data: Path, name: str
) -> None:
    files = _robot_files(shared_data, name)
    assert len(files) == int(name[-7])  # "..._Nrobots"
    merged = read_pose_graph_sessions(files)
    graph = merged.loaded.graph
    # Every robot a session of its own Symbol letter; each inter-robot closure was in two
    # files and is kept once.
    assert [s.key_prefix for s in merged.sessions] == ["a", "b", "c", "d"][: len(files)]
    assert graph.num_nodes == sum(s.vertices for s in merged.sessions)
    assert merged.duplicate_edges == merged.inter_session_edges > 0
    assert sum(s.inter_session_edges for s in merged.sessions) == 2 * merged.inter_session_edges
    assert graph.num_edges == sum(s.edges for s in merged.sessions) - merged.duplicate_edges
    assert merged.conflicting_edges == 0
    assert merged.components == 1
    anchor = int(graph.node_ids()[0])
    assert node_label(anchor) == "a0"
    assert graph.is_fixed(anchor)

    factors, values = _gtsam_merged(files)
    assert factors.size() == graph.num_edges
    assert values.size() == graph.num_nodes
    # Same start: GTSAM's error of the file poses is ours.
    assert factors.error(values) == pytest.approx(graph.error(), rel=1e-9)
    summary = graph.optimize(TIGHT)
    assert summary.termination == "converged", summary.message
    reference = _solve(factors, values, anchor)
    assert summary.final_error == pytest.approx(reference, rel=1e-6)
    assert summary.final_error < 0.5 * summary.initial_error


@pytest.mark.parametrize("name", ["dgs_blocks_world_2robots", "dgs_blocks_world_4robots"])
def test_merge_equals_the_published_full_graph(shared_data: Path, name: str) -> None:
    merged = read_pose_graph_sessions(_robot_files(shared_data, name)).loaded.graph
    full = read_pose_graph(
        shared_data / "multi_robot_pose_graphs" / name / "fullGraph.g2o",
        GraphFormat.G2O,
        InitMode.FILE,
    ).graph
    ids = merged.node_ids() & INDEX_MASK
    order = np.argsort(ids)
    np.testing.assert_array_equal(ids[order], full.node_ids())
    np.testing.assert_allclose(merged.poses()[order], full.poses(), atol=1e-12)
    ours, theirs = merged.edges(), full.edges()

    def edge_table(from_ids: np.ndarray, to_ids: np.ndarray, z: np.ndarray) -> np.ndarray:
        rows = np.column_stack([from_ids, to_ids, z])
        return rows[np.lexsort((rows[:, 1], rows[:, 0]))]

    np.testing.assert_allclose(
        edge_table(ours.from_ids & INDEX_MASK, ours.to_ids & INDEX_MASK, ours.measurements),
        edge_table(theirs.from_ids, theirs.to_ids, theirs.measurements),
        atol=1e-12,
    )


def test_a_session_no_closure_reaches_stays_apart_in_its_own_frame(
    shared_data: Path, tmp_path: Path
) -> None:
    # Robot b's file without its closures to robot a: two components, each anchored.
    a_file, b_file = _robot_files(shared_data, "dgs_example_2robots")
    b_only = tmp_path / "1.g2o"
    lines = b_file.read_text().splitlines()
    b_only.write_text(
        "\n".join(
            line
            for line in lines
            if not line.startswith("EDGE") or {int(t) >> 56 for t in line.split()[1:3]} == {98}
        )
        + "\n"
    )
    a_only = tmp_path / "0.g2o"
    a_only.write_text(
        "\n".join(
            line
            for line in a_file.read_text().splitlines()
            if not line.startswith("EDGE") or {int(t) >> 56 for t in line.split()[1:3]} == {97}
        )
        + "\n"
    )
    merged = read_pose_graph_sessions([a_only, b_only])
    assert merged.components == 2
    assert [node_label(a) for a in merged.anchors] == ["a0", "b2"]
    graph = merged.loaded.graph
    start = graph.poses()
    summary = graph.optimize(TIGHT)
    assert summary.termination == "converged"
    # Each anchor stays at its file pose.
    for anchor in merged.anchors:
        k = int(np.flatnonzero(graph.node_ids() == anchor)[0])
        np.testing.assert_array_equal(graph.poses()[k], start[k])


def test_a_vertex_at_two_poses_is_an_error_naming_both_files(
    shared_data: Path, tmp_path: Path
) -> None:
    a_file, b_file = _robot_files(shared_data, "dgs_example_2robots")
    first_vertex = a_file.read_text().splitlines()[0].split()
    first_vertex[2] = str(float(first_vertex[2]) + 0.5)
    clash = tmp_path / "clash.g2o"
    clash.write_text(b_file.read_text() + " ".join(first_vertex) + "\n")
    with pytest.raises(ValueError, match=r"clash\.g2o line 25: vertex a0 differs from its pose in"):
        read_pose_graph_sessions([a_file, clash])
