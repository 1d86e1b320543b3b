"""Multi-session graph SLAM: sessions in random frames joined by verified closures, on the
real ACES start (the robot leaves the start room and comes back), with and without
look-alike closures injected at the joining stage."""

from __future__ import annotations

import bz2
import json
import math
from pathlib import Path

import numpy as np
import pytest

from cslam_hil.cli.main import main as cli_main
from cslam_hil.core import se2
from cslam_hil.graphslam.multisession import (
    MultiSessionOptions,
    MultiSessionResult,
    WrongClosureInjection,
    move_log,
    random_frames,
    run_multi_session,
    split_log,
)
from cslam_hil.graphslam.outputs import scan_poses
from cslam_hil.graphslam.relations import evaluate_relations, read_relations
from cslam_hil.graphslam.result import GraphSlamResult
from cslam_hil.graphslam.sources import LaserLog, LaserRecord

Segment = tuple[LaserLog, GraphSlamResult]


def _toy_log(n: int = 20) -> LaserLog:
    recs = [
        LaserRecord(
            t_s=float(i),
            ranges_m=np.ones(5),
            angle_min_rad=-1.0,
            angle_increment_rad=0.5,
            max_range_m=10.0,
            odom_pose=(0.1 * i, 0.02 * i * i, 0.05 * i),
        )
        for i in range(n)
    ]
    return LaserLog(recs, [], Path("toy"), "carmen")


def test_split_cuts_by_time_and_move_keeps_the_motion() -> None:
    log = _toy_log(20)
    parts = split_log(log, 4)
    assert [len(p.records) for p in parts] == [5, 5, 5, 5]
    assert [r.t_s for p in parts for r in p.records] == [r.t_s for r in log.records]
    frames = random_frames(3, seed=5)
    assert np.all(np.abs(frames[:, :2]) <= 100.0)
    assert np.all(np.abs(frames[:, 2]) <= math.pi)
    assert np.array_equal(frames, random_frames(3, seed=5))
    moved = move_log(log, frames[0])
    odo = np.array([r.odom_pose for r in log.records])
    new = np.array([r.odom_pose for r in moved.records])
    # Every increment is the same; the poses themselves are not.
    assert np.allclose(se2.between(odo[:-1], odo[1:]), se2.between(new[:-1], new[1:]))
    assert np.abs(new[:, :2] - odo[:, :2]).max() > 1.0
    with pytest.raises(ValueError, match="cannot make"):
        split_log(log, 11)
    with pytest.raises(ValueError, match="parts"):
        split_log(log, 0)


def test_options_are_validated() -> None:
    for bad in (
        MultiSessionOptions(loops_to_join=0),
        MultiSessionOptions(window_xy_m=0.0),
        MultiSessionOptions(max_descriptor_distance=1.5),
        MultiSessionOptions(schedule="parallel"),  # type: ignore[arg-type]
    ):
        with pytest.raises(ValueError, match=r"must|schedule"):
            bad.validate()
    with pytest.raises(ValueError, match="no sessions"):
        run_multi_session([])


def _sessions(segment: LaserLog) -> list[LaserLog]:
    parts = split_log(segment, 2)
    return [move_log(p, f) for p, f in zip(parts, random_frames(2, seed=1), strict=True)]


@pytest.fixture(scope="module")
def joined(aces_segment: Segment) -> MultiSessionResult:
    return run_multi_session(_sessions(aces_segment[0]), MultiSessionOptions(schedule="sequence"))


def _truth(aces_segment: Segment) -> dict[float, np.ndarray]:
    log, single = aces_segment
    t, poses = scan_poses(single, log)
    return {round(float(ti), 6): p for ti, p in zip(t, poses, strict=True)}


def _closure_errors(result: MultiSessionResult, truth: dict[float, np.ndarray]) -> list[float]:
    """Per believed (non-injected) closure: |its transform - the single session's|, m."""
    out = []
    for c in result.closures:
        if not c.believed:
            continue
        ta = round(float(result.sessions[c.from_session].keyframe_times_s[c.from_kf]), 6)
        e = se2.between(se2.between(truth[ta], truth[round(c.t_s, 6)]), c.transform)
        out.append(math.hypot(e[0], e[1]) + abs(float(e[2])))
    return out


def _joined_rms(result: MultiSessionResult, truth: dict[float, np.ndarray]) -> float:
    """RMS position difference of every keyframe (both sessions, in the joined frame) from
    the single-session solution, after one rigid alignment of the whole."""
    t = np.concatenate([s.keyframe_times_s for s in result.sessions])
    p = np.concatenate([s.poses for s in result.sessions])
    ok = [round(float(ti), 6) in truth for ti in t]
    a = p[ok, :2]
    b = np.array([truth[round(float(ti), 6)][:2] for ti in t[ok]])
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    r = (u @ vt).T
    return float(np.sqrt(np.mean(np.sum(((a - ca) @ r.T - (b - cb)) ** 2, axis=1))))


def test_sessions_in_random_frames_are_joined_correctly(
    joined: MultiSessionResult, aces_segment: Segment
) -> None:
    assert joined.component == [0, 0]
    assert len(joined.joins) == 1
    e = joined.joins[0]
    assert e.groups == ((0,), (1,))
    assert e.closures >= 3
    kf = joined.joined_keyframes()
    assert kf[1] is not None
    assert kf[1] < 30
    truth = _truth(aces_segment)
    errors = _closure_errors(joined, truth)
    assert len(errors) >= 3
    assert max(errors) < 0.1  # metres plus radians: every believed closure is right
    assert _joined_rms(joined, truth) < 0.1
    # The sessions' frames were 100 m and any yaw apart: nothing came from the frames.
    assert np.abs(e.frame[:2]).max() > 5.0


def test_joined_segment_is_accurate_by_the_relations(
    joined: MultiSessionResult, shared_data: Path
) -> None:
    t = np.concatenate(
        [scan_poses(s, g)[0] for s, g in zip(joined.sessions, joined.logs, strict=True)]
    )
    p = np.concatenate(
        [scan_poses(s, g)[1] for s, g in zip(joined.sessions, joined.logs, strict=True)]
    )
    rel = read_relations(shared_data / "carmen_laser_logs" / "aces.relations")
    inside = (rel.times_s[:, 1] <= t[-1]) & (rel.times_s[:, 0] >= t[0])
    sub = type(rel)(rel.times_s[inside], rel.motions[inside])
    err = evaluate_relations(t, p, sub)
    assert err.num_matched > 50
    assert err.translation_mean_m < 0.05
    assert err.rotation_mean_deg < 1.5


def test_look_alike_closures_never_join_wrongly(aces_segment: Segment) -> None:
    """10 % of the inter-session candidates replaced by confident closures to random
    keyframes: the sessions join correctly or not at all, and no injected one is believed."""
    truth = _truth(aces_segment)
    for seed in (11,):
        r = run_multi_session(
            _sessions(aces_segment[0]),
            MultiSessionOptions(schedule="sequence"),
            inject=WrongClosureInjection(fraction=0.1, seed=seed),
        )
        injected = [c for c in r.closures if c.source == "injected"]
        assert injected, "nothing was injected"
        assert not any(c.believed for c in injected)
        if r.component == [0, 0]:
            assert max(_closure_errors(r, truth)) < 0.1
            assert _joined_rms(r, truth) < 0.1


def test_command_writes_sessions_components_and_joins(
    shared_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``graph-slam LOG1 LOG2 --out DIR``: the ACES start cut into two CARMEN files."""
    with bz2.open(shared_data / "carmen_laser_logs" / "aces.clf.bz2", "rt") as f:
        lines = [f.readline() for _ in range(1300)]
    scans = [i for i, line in enumerate(lines) if line.startswith("FLASER")]
    cut = scans[300]
    logs = [tmp_path / "a.clf", tmp_path / "b.clf"]
    logs[0].write_text("".join(lines[:cut]))
    logs[1].write_text("".join(lines[cut : scans[600]]))
    out = tmp_path / "out"
    argv = ["graph-slam", str(logs[0]), str(logs[1]), "--out", str(out), "--schedule", "sequence"]
    assert cli_main([*argv, "--seed", "3"]) == 0
    text = capsys.readouterr().out
    assert "joined [0] + [1]" in text
    doc = json.loads((out / "summary.json").read_text())
    assert doc["components"] == [[0, 1]]
    assert doc["joins"][0]["closures"] >= 3
    assert doc["keyframes_until_joined"][1] < 30
    for d in ("session_0", "session_1", "component_0"):
        for name in ("trajectory.tum", "trajectory_scans.tum", "graph.g2o", "map.png"):
            assert (out / d / name).stat().st_size > 0
    rows = (out / "inter_closures.csv").read_text().splitlines()
    assert rows[0].startswith("from_session,from_kf,to_session,to_kf")
    assert sum(1 for r in rows[1:] if r.split(",")[14] == "1") >= 3  # believed
    # The joint graph holds both sessions' keyframes and the closures between them.
    g2o = (out / "component_0" / "graph.g2o").read_text().splitlines()
    vertices = sum(1 for line in g2o if line.startswith("VERTEX"))
    assert vertices == sum(d["keyframes"] for d in doc["per_session"])
    from matplotlib import image

    rgb = image.imread(str(out / "component_0" / "map.png"))[..., :3]
    # Occupied cells in two session colours (not grey, black or white).
    coloured = rgb[(rgb.max(axis=-1) - rgb.min(axis=-1)) > 0.3]
    assert len(np.unique(np.round(coloured, 2), axis=0)) >= 2
    assert cli_main(["graph-slam", str(logs[0]), "--split", "0", "--out", str(out)]) == 2
    assert "--split" in capsys.readouterr().err
