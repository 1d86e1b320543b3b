"""The Kümmerle et al. (2009) relations metric on hand-derived cases, the file readers, and
``cslam-hil eval relations`` end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cslam_hil.analysis.export import read_tum, write_tum_poses
from cslam_hil.cli.main import main
from cslam_hil.graphslam import LaserLog
from cslam_hil.graphslam.relations import Relations, evaluate_relations, read_relations


def _rel(rows: list[tuple[float, float, float, float, float]]) -> Relations:
    a = np.array(rows, dtype=np.float64)
    return Relations(a[:, :2], a[:, 2:])


def test_errors_are_in_the_frame_of_the_first_pose() -> None:
    # Robot at (1, 1) facing +y, then at (1, 3) facing -x: it moved 2 m forward and turned
    # left 90 deg, i.e. delta = (2, 0, +90 deg) in its own frame at t=0.
    times = [0.0, 1.0]
    poses = [(1.0, 1.0, math.pi / 2), (1.0, 3.0, math.pi)]
    # Reference: 2 m forward, 0.3 m to the left, turned 80 deg.
    rel = _rel([(0.0, 1.0, 2.0, 0.3, math.radians(80.0))])
    e = evaluate_relations(times, poses, rel)
    assert e.num_matched == 1
    assert e.translation_m[0] == pytest.approx(0.3)  # |(2, 0) - (2, 0.3)|
    assert math.degrees(e.rotation_rad[0]) == pytest.approx(10.0)
    # A world-frame difference would have given |(0, 2) - (2, 0.3)| = 2.62 m instead.


def test_rotation_error_wraps_and_statistics_are_population_ones() -> None:
    times = [0.0, 1.0, 2.0]
    poses = [(0.0, 0.0, 3.1), (1.0, 0.0, -3.1), (1.0, 1.0, -3.1)]
    # Relation 1: pose 0 -> 1, true yaw change +0.0832 (3.1 -> -3.1 across pi);
    # relation 2: pose 1 -> 2, reference says 0.5 m too short.
    d01 = math.remainder(-3.1 - 3.1, math.tau)
    c, s = math.cos(-3.1), math.sin(-3.1)
    fwd = (c * 0.0 + s * 1.0, -s * 0.0 + c * 1.0)  # (0, 1) world seen from pose 1
    c0, s0 = math.cos(3.1), math.sin(3.1)
    d0 = (c0 * 1.0, -s0 * 1.0)  # (1, 0) world seen from pose 0
    rel = _rel(
        [
            (0.0, 1.0, d0[0], d0[1], d01 + 0.01),
            (1.0, 2.0, fwd[0] * 0.5, fwd[1] * 0.5, 0.0),
        ]
    )
    e = evaluate_relations(times, poses, rel)
    np.testing.assert_allclose(e.translation_m, [0.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(e.rotation_rad, [0.01, 0.0], atol=1e-12)
    assert e.translation_mean_m == pytest.approx(0.25)
    assert e.translation_std_m == pytest.approx(0.25)  # population std of {0, 0.5}
    assert e.rotation_mean_deg == pytest.approx(math.degrees(0.005))
    s = e.summary()
    assert s["translation_squared_mean_m2"] == pytest.approx(0.125)


def test_nearest_pose_within_tolerance_and_unmatched_counted() -> None:
    times = [0.0, 1.0, 2.0]
    poses = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (2.0, 0.0, 0.0)]
    rel = _rel(
        [
            (0.004, 0.996, 1.0, 0.0, 0.0),  # both ends within 10 ms
            (1.0, 2.5, 1.0, 0.0, 0.0),  # 2.5 is 0.5 s from the nearest pose
            (-1.0, 1.0, 1.0, 0.0, 0.0),  # before the first pose
        ]
    )
    e = evaluate_relations(times, poses, rel, tolerance_s=0.01)
    assert e.matched.tolist() == [True, False, False]
    assert e.translation_m[0] == 0.0
    assert np.isnan(e.translation_m[1:]).all()
    assert e.translation_mean_m == 0.0
    wide = evaluate_relations(times, poses, rel, tolerance_s=0.6)
    assert wide.matched.tolist() == [True, True, False]
    assert wide.translation_m[1] == pytest.approx(0.0)  # 2.5 -> the pose at 2.0: 1 m moved
    with pytest.raises(ValueError, match="tolerance"):
        evaluate_relations(times, poses, rel, tolerance_s=-1.0)
    with pytest.raises(ValueError, match="shape"):
        evaluate_relations(times, poses[:2], rel)
    empty = evaluate_relations([], np.zeros((0, 3)), rel)
    assert empty.num_matched == 0
    assert math.isnan(empty.translation_mean_m)


def test_readers_and_the_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    traj = tmp_path / "t.tum"
    write_tum_poses(traj, [10.0, 11.0], [(0.0, 0.0, 0.5), (1.0, 0.0, -0.5)])
    t, p = read_tum(traj)
    np.testing.assert_allclose(t, [10.0, 11.0])
    np.testing.assert_allclose(p, [(0.0, 0.0, 0.5), (1.0, 0.0, -0.5)], atol=1e-9)
    rel_file = tmp_path / "r.relations"
    c, s = math.cos(0.5), math.sin(0.5)
    # The true motion, except 0.1 m more along x of the first pose and 2 deg less turn.
    rel_file.write_text(
        f"# t1 t2 dx dy dz droll dpitch dyaw\n10.0 11.0 {c + 0.1:.9f} {-s:.9f} 0 0 0 "
        f"{-1.0 + math.radians(2):.9f}\n\n"
    )
    rel = read_relations(rel_file)
    assert len(rel) == 1
    assert main(["eval", "relations", str(traj), str(rel_file), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["matched"] == 1
    assert report["relations"] == 1
    assert report["translation_mean_m"] == pytest.approx(0.1, abs=1e-8)
    assert report["rotation_mean_deg"] == pytest.approx(2.0, abs=1e-6)
    assert main(["eval", "relations", str(traj), str(rel_file)]) == 0
    text = capsys.readouterr().out
    assert "1 of 1 relations matched" in text
    assert "0.100 +- 0.000 m" in text
    rel_file.write_text("10.0 11.0 1 2 3\n")
    assert main(["eval", "relations", str(traj), str(rel_file)]) == 2
    assert "r.relations:1: expected 8 fields" in capsys.readouterr().out


def test_aces_odometry_baseline(shared_data: Path, aces_log: LaserLog) -> None:
    """The raw odometry of ACES scored on its relations: the floor any SLAM must beat (the
    paper's scan matching alone gives 0.173 +- 0.614 m)."""
    times = [r.t_s for r in aces_log.records]
    poses = [r.odom_pose for r in aces_log.records]
    rel = read_relations(shared_data / "carmen_laser_logs" / "aces.relations")
    e = evaluate_relations(times, poses, rel)
    assert e.num_matched == e.relations == 1279
    assert e.translation_mean_m == pytest.approx(0.549, abs=0.001)
    assert e.translation_std_m == pytest.approx(2.674, abs=0.001)
    assert e.rotation_mean_deg == pytest.approx(2.328, abs=0.001)
