"""graph-slam's outputs from a GraphSlamResult built here from odometry (no pipeline): the
per-scan trajectory, the g2o graph read back by the core, the occupancy grid of a hand-made
room, the closures CSV, the summary, and the command's printing."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from cslam_hil.analysis.export import read_tum
from cslam_hil.cli.graph_slam import write_and_report
from cslam_hil.core import read_pose_graph
from cslam_hil.graphslam import LaserLog, LaserRecord
from cslam_hil.graphslam.outputs import (
    GridOptions,
    occupancy_grid,
    scan_poses,
)
from cslam_hil.graphslam.result import Closure, GraphEdge, GraphSlamResult

F = npt.NDArray[np.float64]


def _compose(a: F, b: F) -> F:
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack(
        [
            a[..., 0] + c * b[..., 0] - s * b[..., 1],
            a[..., 1] + s * b[..., 0] + c * b[..., 1],
            np.arctan2(np.sin(a[..., 2] + b[..., 2]), np.cos(a[..., 2] + b[..., 2])),
        ],
        axis=-1,
    )


def _between(a: F, b: F) -> F:
    c, s = math.cos(a[2]), math.sin(a[2])
    d = b[:2] - a[:2]
    return np.array(
        [c * d[0] + s * d[1], -s * d[0] + c * d[1], math.remainder(b[2] - a[2], math.tau)]
    )


def _robot_points(r: LaserRecord) -> F:
    pts = r.points_m()
    ox, oy, oth = r.laser_offset
    c, s = math.cos(oth), math.sin(oth)
    return np.column_stack([ox + c * pts[:, 0] - s * pts[:, 1], oy + s * pts[:, 0] + c * pts[:, 1]])


def _result(
    log: LaserLog, every: int, shift: tuple[float, float, float] | None = None
) -> GraphSlamResult:
    idx = np.arange(0, len(log.records), every)
    odo = np.array([log.records[i].odom_pose for i in idx])
    poses = odo if shift is None else _compose(np.array(shift), odo)
    info = np.diag([400.0, 400.0, 2500.0])
    k = idx.size
    edges = [
        GraphEdge(i, i + 1, _between(odo[i], odo[i + 1]), info, "odometry") for i in range(k - 1)
    ]
    loop = _between(poses[0], poses[k - 1])
    edges.append(GraphEdge(0, k - 1, loop, info, "loop"))
    edges.append(GraphEdge(1, k - 2, np.zeros(3), info, "loop", active=False))
    closures = [
        Closure(0, k - 1, loop, 57, 0.81, True, "accepted"),
        Closure(1, k - 2, np.zeros(3), 4, 0.1, False, "too few inliers"),
        Closure(2, k - 2, np.array([0.5, 0.1, 0.2]), 30, 0.5, False, "ambiguous: 0.3 vs 0.36"),
        Closure(3, k - 2, np.array([0.5, 0.1, 0.2]), 30, 0.5, False, "ambiguous: 0.3 vs 0.31"),
    ]
    return GraphSlamResult(
        keyframe_times_s=np.array([log.records[i].t_s for i in idx]),
        keyframe_record_index=idx.astype(np.int64),
        poses=poses,
        odometry_poses=odo,
        keyframe_points=[_robot_points(log.records[i]) for i in idx],
        edges=edges,
        closures=closures,
        runtime_s=2.0,
        log_duration_s=log.duration_s,
        stats={"scan_matches": 12.0},
    )


def _room_log() -> LaserLog:
    """A robot driving along y = 0 inside a 10 m x 6.1 m room (walls x = 0.05, 10.05 and
    y = -3.05, 3.05: inside 0.1 m cells, not on their edges), its laser 0.2 m ahead, 360
    beams around, exact ranges."""
    angles = np.linspace(-math.pi, math.pi, 361)[:-1]
    records = []
    for j in range(20):
        x = 2.0 + 0.3 * j
        lx = x + 0.2
        d = np.column_stack([np.cos(angles), np.sin(angles)])
        with np.errstate(divide="ignore"):
            tx = np.where(d[:, 0] > 0, (10.05 - lx) / d[:, 0], (0.05 - lx) / d[:, 0])
            ty = np.where(d[:, 1] > 0, 3.05 / d[:, 1], -3.05 / d[:, 1])
        ranges = np.minimum(np.abs(tx), np.abs(ty))
        records.append(
            LaserRecord(
                t_s=100.0 + 0.5 * j,
                ranges_m=ranges,
                angle_min_rad=float(angles[0]),
                angle_increment_rad=float(angles[1] - angles[0]),
                max_range_m=30.0,
                odom_pose=(x, 0.0, 0.0),
                laser_offset=(0.2, 0.0, 0.0),
            )
        )
    return LaserLog(records, [], Path("room.clf"), "carmen")


def test_scan_poses_follow_the_keyframe_corrections(aces_log: LaserLog) -> None:
    log = LaserLog(aces_log.records[:400], [], aces_log.source, "carmen")
    odo = np.array([r.odom_pose for r in log.records])
    plain = _result(log, every=7)
    t, p = scan_poses(plain, log)
    assert t.shape == (400,)
    np.testing.assert_allclose(p, odo, atol=1e-9)  # graph = odometry: every scan on it
    shift = (3.0, -2.0, 0.7)
    t, p = scan_poses(_result(log, every=7, shift=shift), log)
    # The same rigid correction at every keyframe moves every scan by it.
    np.testing.assert_allclose(p, _compose(np.array(shift), odo), atol=1e-9)


def test_scan_between_keyframes_blends_the_two_placements() -> None:
    log = _room_log()
    res = _result(log, every=10)  # keyframes at records 0 and 10
    moved = dataclasses.replace(res, poses=res.poses + np.array([[0, 0, 0], [0, 1.0, 0]]))
    _, p = scan_poses(moved, log)
    # Record 5 is half way in time: from keyframe 0 it sits at y = 0, from keyframe 1 at 1.
    assert p[5, 1] == pytest.approx(0.5)
    assert p[10, 1] == pytest.approx(1.0)
    assert p[0, 1] == 0.0
    assert p[19, 1] == pytest.approx(1.0)  # after the last keyframe: hangs from it


def test_room_map_walls_occupied_inside_free_outside_unknown() -> None:
    log = _room_log()
    res = _result(log, every=5)
    grid = occupancy_grid(res, np.tile([0.2, 0.0], (res.num_keyframes, 1)), GridOptions(0.1))
    prob = grid.probability()
    # Along each wall, the cells hold returns of most scans (beams 1 deg apart leave gaps).
    for xs, ys in [((10.05,), np.arange(-2, 2, 0.1)), (np.arange(1, 9, 0.1), (3.05, -3.05))]:
        cells = [grid.cell_of(x, y) for x in xs for y in ys]
        assert np.median([prob[rc] for rc in cells]) > 0.9
    # Every keyframe's rays cross the middle: one miss per scan, not one per ray.
    assert grid.log_odds[grid.cell_of(5.0, 0.05)] == pytest.approx(4 * -0.4)
    for x, y in [(1.0, -2.0), (8.0, 2.5), (9.5, -2.5)]:
        assert prob[grid.cell_of(x, y)] < 0.35, (x, y)  # at least two misses
    assert grid.log_odds[grid.cell_of(-0.1, 0.0)] == 0.0  # behind the wall: unknown
    assert grid.log_odds.min() >= -5.0
    assert grid.log_odds.max() <= 5.0
    # The map spans the room and little more.
    assert grid.origin_m[0] == pytest.approx(-0.2, abs=0.11)
    assert grid.log_odds.shape[1] * 0.1 == pytest.approx(10.5, abs=0.3)
    with pytest.raises(ValueError, match="coarser"):
        occupancy_grid(res, None, GridOptions(0.001, max_cells=1000))


def test_write_outputs_and_the_command_report(
    aces_log: LaserLog, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = LaserLog(aces_log.records[:300], [], aces_log.source, "carmen")
    res = _result(log, every=10)
    out = tmp_path / "out"
    assert write_and_report(res, log, out, GridOptions(0.1), as_json=False) == 0
    text = capsys.readouterr().out
    assert "aces.clf.bz2 (carmen): 300 scans" in text
    assert (
        "keyframes 30, loop closures 1 accepted, 3 rejected (2 ambiguous, 1 too few inliers)"
        in text
    )
    assert "real-time factor" in text
    assert "map.png" in text
    t, p = read_tum(out / "trajectory.tum")
    np.testing.assert_allclose(t, res.keyframe_times_s, atol=1e-9)
    np.testing.assert_allclose(p, res.poses, atol=2e-6)
    t_all, _ = read_tum(out / "trajectory_scans.tum")
    assert t_all.size == 300
    graph = read_pose_graph(out / "graph.g2o").graph
    assert graph.num_nodes == 30
    edges = graph.edges()
    assert (
        edges.from_ids.size == 30
    )  # 29 odometry + the accepted loop (the switched-off one left out)
    assert int(edges.is_loop_closure.sum()) == 1
    with (out / "closures.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["accepted"] for r in rows] == ["1", "0", "0", "0"]
    assert rows[3]["reason"] == "ambiguous: 0.3 vs 0.31"
    assert rows[1]["reason"] == "too few inliers"
    assert rows[0]["inliers"] == "57"
    assert float(rows[0]["to_t_s"]) == pytest.approx(res.keyframe_times_s[-1])
    doc = json.loads((out / "summary.json").read_text())
    assert doc["keyframes"] == 30
    assert doc["closures_accepted"] == 1
    assert doc["closures_rejected"] == 3
    assert doc["edges"] == {"loop": 1, "odometry": 29}
    assert doc["real_time_factor"] == pytest.approx(log.duration_s / 2.0)
    from matplotlib import image

    png = image.imread(str(out / "map.png"))
    assert png.shape[:2] == tuple(doc["map"]["cells"])
    assert write_and_report(res, log, tmp_path / "o2", GridOptions(0.1), as_json=True) == 0
    assert json.loads(capsys.readouterr().out)["keyframes"] == 30


def test_command_refuses_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from cslam_hil.cli.main import main

    out = str(tmp_path / "out")
    assert main(["graph-slam", str(tmp_path / "missing.clf"), "--out", out]) == 2
    assert "missing.clf" in capsys.readouterr().err
    junk = tmp_path / "junk.clf"
    junk.write_text("FLASER 2 1.0\nnot a log\n")
    assert main(["graph-slam", str(junk), "--out", out]) == 2
    err = capsys.readouterr().err
    assert "junk.clf:1: expected" in err
    assert "no laser scans with odometry" in err
    assert main(["graph-slam", str(junk), "--out", out, "--resolution", "0"]) == 2
    assert "resolution_m must be > 0" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
