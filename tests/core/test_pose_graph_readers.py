"""Pose-graph readers for GTSAM's own file dialects: TORO 3D (VERTEX3/EDGE3, as in GTSAM's
sphere2500) and 2D files whose EDGE2 entries are covariances, told from TORO information
by their content. GTSAM's reader of the same file is the reference: its graph error at our
initial poses must equal ours, which pins the rotation convention, the tangent order of
the information and covariance-vs-information at once."""

from __future__ import annotations

from pathlib import Path

import gtsam
import numpy as np
import pytest
from pgo_gtsam import gtsam_pose

from cslam_hil.core import GraphFormat, GraphParseError, parse_pose_graph, read_pose_graph
from cslam_hil.core.pose_graph import PoseGraph

GTSAM_DATA = Path(gtsam.__file__).parent / "Data"


def gtsam_values(graph: PoseGraph) -> gtsam.Values:
    values = gtsam.Values()
    for node_id, row in zip(graph.node_ids(), graph.poses(), strict=True):
        values.insert(int(node_id), gtsam_pose(row))
    return values


def gtsam_data(name: str) -> Path:
    path = GTSAM_DATA / name
    if not path.is_file():
        pytest.skip(f"{name} is not in this gtsam wheel ({GTSAM_DATA})")
    return path


def test_toro_3d_sphere2500_reads_as_gtsam_reads_it() -> None:
    path = gtsam_data("sphere2500.txt")
    loaded = read_pose_graph(path)  # no VERTEX3 lines: odometry chained from node 0
    graph = loaded.graph
    assert (graph.dimension, graph.num_nodes, graph.num_edges) == (3, 2500, 4949)
    assert loaded.format == GraphFormat.TORO
    factors, _ = gtsam.readG2o(str(path), True)
    assert factors.size() == graph.num_edges
    # GTSAM's error of its own factors at our poses is our error: every measurement and
    # information matrix was read as GTSAM reads it.
    assert factors.error(gtsam_values(graph)) == pytest.approx(graph.error(), rel=1e-12)
    # And not trivially: the rotation block of EDGE3's information comes first in the file.
    info = graph.edges().information[0]
    np.testing.assert_allclose(np.diag(info), [100.0, 100.0, 25.0, 10.0, 10.0, 10.0])


def test_vertex3_and_edge3_angles_are_roll_pitch_yaw_about_fixed_axes() -> None:
    # Information in the file's order (rx ry rz x y z): a distinct diagonal and one coupling.
    m = np.diag([10.0, 20.0, 30.0, 40.0, 50.0, 60.0])
    m[0, 3] = m[3, 0] = 1.0
    upper = " ".join(f"{m[r, c]:g}" for r in range(6) for c in range(r, 6))
    text = (
        "VERTEX3 0 1 2 3 0.1 -0.2 0.3\n"
        "VERTEX3 1 1.5 2 3 0.1 -0.2 0.35\n"
        f"EDGE3 0 1 0.5 0 0 0.0 0.0 0.05 {upper}\n"
    )
    graph = parse_pose_graph(text).graph
    q = graph.poses()[0, 3:]  # x y z w
    expected = gtsam.Rot3.Ypr(0.3, -0.2, 0.1).toQuaternion()
    sign = np.sign(q[3] * expected.w())
    np.testing.assert_allclose(
        q * sign, [expected.x(), expected.y(), expected.z(), expected.w()], atol=1e-15
    )
    # Ours is (x y z rx ry rz): the file's rotation block lands at the bottom right.
    info = graph.edges().information[0]
    np.testing.assert_array_equal(np.diag(info), [40.0, 50.0, 60.0, 10.0, 20.0, 30.0])
    assert info[0, 3] == info[3, 0] == 1.0


def test_gtsam_2d_covariance_file_is_detected_by_its_entries(tmp_path: Path) -> None:
    # 'a 0 0 b 0 c' is g2o-ordered variances in GTSAM's reading; in TORO's information
    # order it would make I22 = 0, which no information matrix has.
    text = (
        "VERTEX2 0 0 0 0\n"
        "VERTEX2 1 1 0.2 0.1\n"
        "VERTEX2 2 2 0.1 0.0\n"
        "EDGE2 0 1 1.1 0.1 0.05 0.01 0 0 0.04 0 0.0025\n"
        "EDGE2 1 2 0.9 -0.1 -0.1 0.01 0 0 0.04 0 0.0025\n"
    )
    loaded = parse_pose_graph(text)
    assert loaded.format == GraphFormat.GTSAM_GRAPH
    assert "line 4" in loaded.format_note
    assert "covariance" in loaded.format_note
    np.testing.assert_allclose(
        loaded.graph.edges().information[0], np.diag([100.0, 25.0, 400.0]), rtol=1e-12
    )
    path = tmp_path / "cov.txt"
    path.write_text(text)
    factors, _ = gtsam.load2D(str(path))
    graph = loaded.graph
    assert factors.error(gtsam_values(graph)) == pytest.approx(graph.error(), rel=1e-12)


def test_gtsam_w20000_reads_as_covariance_like_gtsams_own_reader() -> None:
    path = gtsam_data("w20000.txt")
    loaded = read_pose_graph(path)
    assert loaded.format == GraphFormat.GTSAM_GRAPH
    factors, _ = gtsam.load2D(str(path))
    assert factors.size() == loaded.graph.num_edges
    values = gtsam_values(loaded.graph)
    assert factors.error(values) == pytest.approx(loaded.graph.error(), rel=1e-9)


def test_toro_information_files_stay_toro_and_say_so(shared_data: Path) -> None:
    loaded = read_pose_graph(shared_data / "pose_graphs_2d/FR079_P_toro.graph")
    assert loaded.format == GraphFormat.TORO
    assert "TORO information" in loaded.format_note
    assert "assumed" in loaded.format_note
    unit = read_pose_graph(shared_data / "pose_graphs_2d/gtsam_w100.graph")
    assert unit.format == GraphFormat.TORO
    assert "unit" in unit.format_note
    g2o = read_pose_graph(shared_data / "pose_graphs_2d/intel.g2o")
    assert g2o.format == GraphFormat.G2O
    assert g2o.format_note == ""


def test_edge2_entries_that_fit_no_reading_name_their_line() -> None:
    text = "VERTEX2 0 0 0 0\nVERTEX2 1 1 0 0\nEDGE2 0 1 1 0 0 1 0 0 0 0 0\n"
    with pytest.raises(GraphParseError, match=r"^line 3: EDGE2 entries are neither"):
        parse_pose_graph(text)
    # An explicit dialect is obeyed, not second-guessed.
    cov = "VERTEX2 0 0 0 0\nVERTEX2 1 1 0 0\nEDGE2 0 1 1 0 0 0.01 0 0 0.04 0 0.0025\n"
    with pytest.raises(GraphParseError, match=r"^line 3: .*not positive definite"):
        parse_pose_graph(cov, GraphFormat.TORO).graph  # noqa: B018


def test_edge3_with_a_missing_entry_names_the_field() -> None:
    upper = " ".join(["1"] * 20)
    with pytest.raises(GraphParseError, match=r"^line 1: EDGE3 field 29: missing number"):
        parse_pose_graph(f"EDGE3 0 1 0 0 0 0 0 0 {upper}\n")
