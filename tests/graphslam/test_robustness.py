"""Wrong loop closures on a whole-log-like graph: several laps of a building, with drift.

The graph is simulated (no scans), so that a long log's structure (hundreds of true closures
after drift of several degrees, wrong ones between any keyframes) replays in seconds; the
real-log check is ``bench/bench_graph_slam.py``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from cslam_hil.core.se2 import between, compose
from cslam_hil.graphslam.pipeline import BackEndOptions, SessionBackEnd
from cslam_hil.graphslam.result import GraphEdge, GraphSlamResult
from cslam_hil.graphslam.robustness import inject_wrong_closures

_ODO_SIGMA = np.array([0.01, 0.01, 0.008])  # per keyframe: m, m, rad
_LOOP_SIGMA = np.array([0.02, 0.02, 0.005])


def _route() -> np.ndarray:
    """Three laps of a 30 m x 20 m block with a cross corridor, a keyframe every 0.5 m."""
    lap = [(0, 0), (30, 0), (30, 20), (15, 20), (15, 0), (15, 20), (0, 20), (0, 0)]
    corners = np.array(lap * 3, dtype=float)
    poses = []
    for a, b in itertools.pairwise(corners):
        seg = b - a
        n = round(float(np.hypot(*seg)) / 0.5)
        heading = math.atan2(seg[1], seg[0])
        for s in range(n):
            poses.append((*(a + seg * s / n), heading))
    return np.array(poses)


def _simulated_session(seed: int = 1) -> GraphSlamResult:
    rng = np.random.default_rng(seed)
    truth = _route()
    k = len(truth)
    odo_info = np.diag(1.0 / _ODO_SIGMA**2)
    loop_info = np.diag(1.0 / _LOOP_SIGMA**2)
    edges: list[GraphEdge] = []
    for j in range(1, k):
        z = compose(between(truth[j - 1], truth[j]), rng.normal(0.0, _ODO_SIGMA))
        edges.append(GraphEdge(j - 1, j, z, odo_info, "odometry"))
    last = -10
    for j in range(40, k):
        d = np.hypot(*(truth[: j - 40, :2] - truth[j, :2]).T)
        same_way = np.cos(truth[: j - 40, 2] - truth[j, 2]) > 0.5
        near = np.flatnonzero((d < 1.0) & same_way)
        if near.size and j - last >= 4:
            i = int(near[np.argmin(d[near])])
            z = compose(between(truth[i], truth[j]), rng.normal(0.0, _LOOP_SIGMA))
            edges.append(GraphEdge(i, j, z, loop_info, "loop"))
            last = j
    edges.sort(key=lambda e: (e.to_kf, e.kind != "odometry"))
    backend = SessionBackEnd(BackEndOptions())
    pose = truth[0].copy()
    backend.add_keyframe(pose, None, None)
    poses = pose.reshape(1, 3)
    loops = [e for e in edges if e.kind == "loop"]
    for e in (e for e in edges if e.kind == "odometry"):
        backend.add_keyframe(compose(poses[-1], e.measurement), e.measurement, e.information)
        arriving = [x for x in loops if x.to_kf == e.to_kf]
        for x in arriving:
            backend.add_loop(x.from_kf, x.to_kf, x.measurement, x.information)
        poses = backend.update(bool(arriving))
    held_out = backend.pairwise_rejected()
    off = backend.finish()
    assert not held_out, "every simulated closure is true: the filter must keep them all"
    assert len(off) <= 2, "and the final outlier pass switches off at most a stray one"
    final = backend.poses()
    # The back end numbered the edges in the order of `edges`: keep its verdicts.
    edges = [replace(e, active=j not in off) for j, e in enumerate(edges)]
    odo = [truth[0]]
    for e in edges:
        if e.kind == "odometry":
            odo.append(compose(odo[-1], e.measurement))
    return GraphSlamResult(
        keyframe_times_s=np.arange(k, dtype=np.float64),
        keyframe_record_index=np.arange(k, dtype=np.int64),
        poses=final,
        odometry_poses=np.array(odo),
        keyframe_points=[np.zeros((0, 2))] * k,
        edges=edges,
        closures=[],
        runtime_s=1.0,
        log_duration_s=float(k),
    )


@pytest.fixture(scope="module")
def session() -> GraphSlamResult:
    return _simulated_session()


def test_simulated_session_has_drift_and_many_loops(session: GraphSlamResult) -> None:
    truth = _route()
    loops = [e for e in session.edges if e.kind == "loop"]
    assert len(loops) > 120
    # Dead reckoning drifts by metres; the loops pull the map back to the truth.
    drift = np.hypot(*(session.odometry_poses[:, :2] - truth[:, :2]).T).max()
    assert drift > 2.0
    err = np.hypot(*(session.poses[:, :2] - truth[:, :2]).T)
    assert np.sqrt(np.mean(err**2)) < 0.25 * drift


def test_ten_percent_wrong_closures_do_not_bend_the_map(session: GraphSlamResult) -> None:
    r = inject_wrong_closures(session, fraction=0.1, seed=7)
    assert len(r.wrong_edges) >= 12
    assert r.wrong_kept == 0
    # The true closures stay on.
    assert not r.switched_off - r.wrong_edges
    assert r.rms_xy_m < 0.05
