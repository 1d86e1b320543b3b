"""``cslam-hil pgo``: JSON report on every shared graph, --out, --robust, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cslam_hil.cli.main import main
from cslam_hil.core import read_pose_graph

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

# Every shared graph but the two largest 3D ones (cubicle, torus3D: same g2o SE(3) reader
# as the others, tens of seconds each); tests/core/test_pose_graph.py solves those two to
# GTSAM's final error.
FILES = [
    "pose_graphs_2d/CSAIL.g2o",
    "pose_graphs_2d/CSAIL_P_toro.graph",
    "pose_graphs_2d/FR079_P_toro.graph",
    "pose_graphs_2d/FRH_P_toro.graph",
    "pose_graphs_2d/MIT.g2o",
    "pose_graphs_2d/ais2klinik.g2o",
    "pose_graphs_2d/gtsam_example.graph",
    "pose_graphs_2d/gtsam_pose2example.txt",
    "pose_graphs_2d/gtsam_w100.graph",
    "pose_graphs_2d/input_INTEL_g2o.g2o",
    "pose_graphs_2d/input_M3500_g2o.g2o",
    "pose_graphs_2d/input_MITb_g2o.g2o",
    "pose_graphs_2d/intel.g2o",
    "pose_graphs_2d/manhattan.g2o",
    "pose_graphs_3d/gtsam_pose3example-grid.txt",
    "pose_graphs_3d/gtsam_pose3example.txt",
    "pose_graphs_3d/kitti_00.g2o",
    "pose_graphs_3d/kitti_02.g2o",
    "pose_graphs_3d/kitti_05.g2o",
    "pose_graphs_3d/smallGrid3D.g2o",
    "pose_graphs_3d/tinyGrid3D.g2o",
]


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict[str, object]]:
    code = main(["pgo", *argv, "--json"])
    out = capsys.readouterr().out
    return code, json.loads(out) if out.strip() else {}


@pytest.mark.parametrize("name", FILES)
def test_pgo_json_report_on_the_shared_graphs(
    shared_data: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    path = shared_data / name
    extra = ["--init", "spanning-tree"] if "INTEL" in name else []
    code, report = _run(capsys, str(path), *extra)
    assert code == 0
    loaded = read_pose_graph(path, repair_information=True)
    assert report["nodes"] == loaded.graph.num_nodes
    assert report["edges"] == loaded.graph.num_edges
    assert isinstance(report["final_error"], float)
    assert report["final_error"] < report["initial_error"]
    assert report["termination"] in ("converged", "max_iterations")
    assert isinstance(report["iterations"], int)
    assert report["iterations"] >= 1
    assert isinstance(report["solve_seconds"], float)
    assert report["solve_seconds"] > 0.0


def test_pgo_writes_the_optimized_graph(
    shared_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "intel_opt.g2o"
    code, report = _run(capsys, str(shared_data / "pose_graphs_2d/intel.g2o"), "--out", str(out))
    assert code == 0
    back = read_pose_graph(out).graph
    assert back.error() == pytest.approx(report["final_error"], rel=1e-12)


def test_pgo_robust_and_outlier_flags(
    shared_data: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = str(shared_data / "pose_graphs_2d/intel.g2o")
    code, plain = _run(capsys, path)
    code_c, cauchy = _run(capsys, path, "--robust", "cauchy:1")
    code_r, rejected = _run(capsys, path, "--reject-outliers")
    assert code == code_c == code_r == 0
    # A robust cost down-weights the largest residuals, so the plain error can only rise.
    assert cauchy["final_error"] >= plain["final_error"] * (1 - 1e-9)
    assert cauchy["final_cost"] < cauchy["final_error"]
    assert isinstance(rejected["rejected_loop_closures"], int)


def test_pgo_reports_the_bad_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.g2o"
    bad.write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0\n")
    assert main(["pgo", str(bad), "--json"]) == 2
    err = capsys.readouterr().err
    assert "line 2: VERTEX_SE2 field 4: missing number" in err
    assert main(["pgo", str(bad), "--robust", "tukey:2"]) == 2
    assert "--robust" in capsys.readouterr().err


def test_json_report_of_an_overflowing_graph_is_strict_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An error that overflows to inf is null in the report, never ``Infinity``."""
    graph = tmp_path / "overflow.g2o"
    graph.write_text(
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1e200 0 0\nEDGE_SE2 0 1 1 0 0 1e300 0 0 1e300 0 1e300\n"
    )
    main(["pgo", str(graph), "--json"])
    out = capsys.readouterr().out

    def refuse(name: str) -> None:
        raise AssertionError(f"{name} in the JSON report")

    report = json.loads(out, parse_constant=refuse)
    assert report["initial_error"] is None
    assert report["nodes"] == 2


def test_pgo_merges_per_robot_files_as_sessions(
    shared_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = shared_data / "multi_robot_pose_graphs/dgs_blocks_world_2robots"
    out = tmp_path / "merged.g2o"
    code, report = _run(capsys, str(folder / "0.g2o"), str(folder / "1.g2o"), "--out", str(out))
    assert code == 0
    sessions = report["sessions"]
    assert isinstance(sessions, list)
    assert [s["key_prefix"] for s in sessions] == ["a", "b"]
    assert [s["duplicate_edges"] for s in sessions] == [0, 16]
    assert (report["nodes"], report["edges"]) == (64, 144)
    assert (report["components"], report["anchors"]) == (1, ["a0"])
    # The written graph is the merged one, solved: the published merge at our optimum.
    back = read_pose_graph(out).graph
    assert back.num_edges == 144
    assert back.error() == pytest.approx(report["final_error"], rel=1e-12)
    full = read_pose_graph(folder / "fullGraph.g2o").graph
    assert full.error() == pytest.approx(report["initial_error"], rel=1e-9)


def test_pgo_names_the_file_of_a_bad_session(
    shared_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = shared_data / "multi_robot_pose_graphs/dgs_example_2robots/0.g2o"
    planar = tmp_path / "planar.g2o"
    planar.write_text("VERTEX_SE2 7 0 0 0\n")
    assert main(["pgo", str(good), str(planar)]) == 2
    assert f"{planar} is a 2D graph but {good} is 3D" in capsys.readouterr().err
