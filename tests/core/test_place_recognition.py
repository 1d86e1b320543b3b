"""Place recognition and loop verification on a short real segment of the Intel lab log:
scans close in time must verify with the odometry's transform, scans of different places
must not; plus the wrappers' options and the database against its brute-force reference."""

from __future__ import annotations

import bz2
import math
from pathlib import Path

import numpy as np
import pytest

from cslam_hil.core.place_recognition import (
    HalocDatabase,
    HalocOptions,
    LoopVerificationOptions,
    RetrievalOptions,
    ScanContextOptions,
    ScanKeypointOptions,
    extract_scan_keypoints,
    make_scan_context,
    ransac_se2,
    scan_context_distance,
    verify_loop,
)
from cslam_hil.graphslam import read_carmen
from cslam_hil.graphslam.sources import LaserLog

SEGMENT_LINES = 6000  # the first minutes of the Intel log: a few rooms and a corridor


@pytest.fixture(scope="module")
def intel_segment(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> LaserLog:
    source = shared_data / "carmen_laser_logs" / "intel.clf.bz2"
    if not source.exists():
        pytest.skip(f"{source} not found")
    out = tmp_path_factory.mktemp("intel") / "intel_head.clf"
    with bz2.open(source, "rt") as f, out.open("w") as g:
        for _, line in zip(range(SEGMENT_LINES), f, strict=False):
            g.write(line)
    log = read_carmen(out)
    assert len(log.records) > 500
    return log


def _between(a: tuple[float, float, float], b: tuple[float, float, float]) -> np.ndarray:
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    dt = (b[2] - a[2] + math.pi) % (2 * math.pi) - math.pi
    return np.array([c * dx + s * dy, -s * dx + c * dy, dt])


def _scan(log: LaserLog, i: int) -> np.ndarray:
    return log.records[i].points_m().T


@pytest.mark.xfail(
    strict=True,
    reason="known gap: the corner detector finds a median of 1-4 keypoints on these 180-beam "
    "scans, too few for min_inliers (docs/place-recognition.md, 'What is weak')",
)
def test_scans_a_few_steps_apart_verify_with_the_odometry_transform(
    intel_segment: LaserLog,
) -> None:
    log = intel_segment
    verified = 0
    tried = 0
    # Pairs 0.3-0.6 m apart by odometry (its error over that is a centimetre or two).
    i = 0
    while i < len(log.records) - 1 and tried < 12:
        j = i + 1
        while j < len(log.records):
            d = _between(log.records[i].laser_pose, log.records[j].laser_pose)
            if math.hypot(d[0], d[1]) >= 0.3 or abs(d[2]) >= 0.3:
                break
            j += 1
        if j >= len(log.records):
            break
        tried += 1
        a = extract_scan_keypoints(_scan(log, i))
        b = extract_scan_keypoints(_scan(log, j))
        r = verify_loop(a, b)
        if r.accepted:
            verified += 1
            assert np.hypot(*(r.transform[:2] - d[:2])) < 0.1, (i, j, r.transform, d)
            assert abs(r.transform[2] - d[2]) < 0.05
            assert r.inliers >= LoopVerificationOptions().min_inliers
            assert np.all(np.linalg.eigvalsh(r.covariance) > 0)
        i = j + 20
    assert tried >= 10
    assert verified >= 0.7 * tried, f"{verified} of {tried} consecutive pairs verified"


def test_scans_of_different_places_do_not_verify(intel_segment: LaserLog) -> None:
    log = intel_segment
    poses = np.array([r.odom_pose for r in log.records])
    rejected = 0
    tried = 0
    for i in range(0, len(log.records), 97):
        far = np.flatnonzero(np.hypot(*(poses[:, :2] - poses[i, :2]).T) > 8.0)
        if far.size == 0:
            continue
        j = int(far[len(far) // 2])
        tried += 1
        r = verify_loop(
            extract_scan_keypoints(_scan(log, i)), extract_scan_keypoints(_scan(log, j))
        )
        if not r.accepted:
            rejected += 1
    assert tried >= 5
    assert rejected == tried


def test_haloc_database_matches_brute_force_and_skips_recent() -> None:
    opts = HalocOptions()
    db = HalocDatabase(opts.hash_size, RetrievalOptions(k=3, exclude_recent_keyframes=5))
    rng = np.random.default_rng(0)
    hashes = rng.normal(size=(200, opts.hash_size)).astype(np.float32)
    for i, h in enumerate(hashes):
        db.add(i, i, h)
    assert len(db) == 200
    for q in (0, 50, 199):
        fast = db.query(hashes[q], 0)
        slow = db.query(hashes[q], 0, brute_force=True)
        assert [c.keyframe_id for c in fast] == [c.keyframe_id for c in slow]
        assert all(c.index < 195 for c in fast)
    assert db.query(hashes[50], 0)[0].keyframe_id == 50
    assert db.query(hashes[199], 0)[0].keyframe_id != 199  # among the 5 most recent


def test_options_are_validated_by_the_core() -> None:
    with pytest.raises(ValueError, match="support_radius_m"):
        ScanKeypointOptions(support_radius_m=0.1).validate()
    with pytest.raises(ValueError, match="min_inliers"):
        LoopVerificationOptions(min_inliers=2).validate()
    with pytest.raises(ValueError, match="bucket_edges_m"):
        HalocOptions(bucket_edges_m=(4.0, 2.0)).validate()
    with pytest.raises(ValueError, match=r"\(2, N\)"):
        extract_scan_keypoints(np.zeros((5, 3)))
    RetrievalOptions().validate()
    ScanContextOptions().validate()


def test_ransac_recovers_a_known_motion_and_scan_context_its_yaw(
    intel_segment: LaserLog,
) -> None:
    scan = _scan(intel_segment, 100)
    theta = 0.4
    c, s = math.cos(theta), math.sin(theta)
    # b = T^-1 (+) a for T = (0.5, -0.2, theta): a = R b + t.
    t = np.array([[0.5], [-0.2]])
    rot = np.array([[c, -s], [s, c]])
    b = rot.T @ (scan - t)
    turned = rot.T @ scan  # the sensor turned in place by theta
    pairs = np.column_stack([np.arange(scan.shape[1]), np.arange(scan.shape[1])])
    r = ransac_se2(scan, b, pairs)
    assert r.accepted, r.reason
    np.testing.assert_allclose(r.transform, [0.5, -0.2, theta], atol=1e-9)
    sc_opts = ScanContextOptions()
    _, shift = scan_context_distance(
        make_scan_context(scan, sc_opts),
        make_scan_context(turned, sc_opts),
        sc_opts.min_common_sectors,
    )
    assert abs(shift - theta / (2 * math.pi / sc_opts.num_sectors)) <= 1.0
