"""The single-session graph-SLAM pipeline on a simulated loop and on a real ACES segment."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from simworld import loop_log

from cslam_hil.core.scan_matching import KeyframeOptions
from cslam_hil.graphslam.outputs import scan_poses
from cslam_hil.graphslam.pipeline import (
    GraphSlamOptions,
    LoopOptions,
    ProximityCandidates,
    SessionState,
    run_graph_slam,
)
from cslam_hil.graphslam.relations import evaluate_relations, read_relations
from cslam_hil.graphslam.result import GraphSlamResult
from cslam_hil.graphslam.robustness import inject_wrong_closures
from cslam_hil.graphslam.sources import LaserLog


def _rms_xy(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a[:, :2] - b[:, :2]) ** 2, axis=1))))


def test_simulated_loop_is_closed_and_beats_odometry() -> None:
    log, truth = loop_log()
    result = run_graph_slam(log)
    kf = result.keyframe_record_index
    assert result.num_keyframes > 50
    accepted = result.accepted_closures
    assert len(accepted) >= 3
    # Loops close between the end of the first lap and its start.
    assert all(c.to_kf - c.from_kf > 20 for c in accepted)
    odometry_rms = _rms_xy(result.odometry_poses, truth[kf])
    slam_rms = _rms_xy(result.poses, truth[kf])
    # The corridor is long and bare between its bays: along it the odometry prior decides
    # (2 % scale error), until the loop closures pull the drift in.
    assert odometry_rms > 1.5
    assert slam_rms < 0.2 * odometry_rms
    # Every edge has an information of its own match, not a constant.
    infos = np.array([e.information for e in result.edges if e.kind == "odometry"])
    assert np.unique(infos[:, 0, 0]).size > 0.9 * len(infos)


def test_options_are_validated() -> None:
    with pytest.raises(ValueError, match="local_map_keyframes"):
        GraphSlamOptions(local_map_keyframes=0).validate()
    bad = GraphSlamOptions(keyframes=KeyframeOptions(min_distance_m=0.0))
    with pytest.raises(ValueError, match="min_distance_m"):
        bad.validate()
    with pytest.raises(ValueError, match="retry_keyframes"):
        GraphSlamOptions(loops=LoopOptions(retry_keyframes=0)).validate()


def test_rejected_candidates_wait_before_they_are_verified_again() -> None:
    log, _ = loop_log()
    every = run_graph_slam(log, GraphSlamOptions(loops=LoopOptions(retry_keyframes=1)))
    spaced = run_graph_slam(log)  # the default waits retry_keyframes after a rejection
    assert every.stats["loop_retries_skipped"] == 0
    # Proximity leaves resting candidates out of its ranking (others take their turn), so
    # none is skipped after being proposed, and fewer verifications run in all.
    assert spaced.stats["loop_retries_skipped"] == 0
    assert len(spaced.closures) < len(every.closures)
    # No verified pair repeats a rejected region sooner than the option allows.
    wait = LoopOptions().retry_keyframes
    r = LoopOptions().reference_keyframes
    # Rejected by verification, not held out or switched off later by the back end.
    back_end = ("switched", "largest set")
    rejected = [
        c for c in spaced.closures if not c.accepted and not any(b in c.reason for b in back_end)
    ]
    for c in spaced.closures:
        for d in rejected:
            if d.to_kf < c.to_kf and abs(d.from_kf - c.from_kf) <= r:
                assert c.to_kf - d.to_kf >= wait
    # Skipping repeats does not lose the loop.
    assert len(spaced.accepted_closures) >= 3


def test_proximity_candidates_skip_recent_and_far_keyframes() -> None:
    st = SessionState()
    st.travel_m = [0.0, 1.0, 2.0, 30.0, 31.0]
    st.poses = np.array([[0, 0, 0], [1, 0, 0], [50, 0, 0], [0.5, 0.2, 0], [0.4, 0.1, 0]])
    src = ProximityCandidates(LoopOptions(max_candidates=2, reference_keyframes=0))
    # Keyframe 3 is recent for 4; keyframe 2 is far; 0 and 1 are near and old.
    assert src.candidates(4, st) == [0, 1]
    # A resting keyframe (its region rejected lately) gives its turn to the next nearest.
    st.resting = frozenset({0})
    assert src.candidates(4, st) == [1]


def test_aces_segment_is_accurate_by_the_relations(
    aces_segment: tuple[LaserLog, GraphSlamResult], shared_data: Path
) -> None:
    log, result = aces_segment
    t, poses = scan_poses(result, log)
    rel = read_relations(shared_data / "carmen_laser_logs" / "aces.relations")
    inside = rel.times_s[:, 1] <= t[-1]
    sub = type(rel)(rel.times_s[inside], rel.motions[inside])
    err = evaluate_relations(t, poses, sub)
    assert err.num_matched == len(sub) > 50
    assert err.translation_mean_m < 0.05
    assert err.rotation_mean_deg < 1.5
    assert result.accepted_closures


def test_wrong_closures_do_not_bend_the_map(aces_segment: tuple[LaserLog, GraphSlamResult]) -> None:
    """Replays the segment's graph with 10 % wrong loop closures (at least 3) injected."""
    _, clean = aces_segment
    r = inject_wrong_closures(clean, fraction=0.1, seed=7)
    assert len(r.wrong_edges) >= 3
    assert r.true_loops > 0
    assert r.wrong_kept == 0
    assert r.rms_xy_m < 0.05
    # The replay itself is faithful: without injected closures it gives the clean graph back.
    assert inject_wrong_closures(clean, fraction=0.0, at_least=0).rms_xy_m < 0.01
