"""Dataset loaders against the shared files: counts, first and last rows, barcode mapping."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cslam_hil.datasets.matfile import MatFileError, read_mat
from cslam_hil.datasets.mrclam import (
    EVENT_LANDMARK,
    EVENT_ODOMETRY,
    EVENT_ROBOT_SIGHTING,
    load_mrclam,
)
from cslam_hil.datasets.victoria_park import load_victoria_park


@pytest.fixture(scope="module")
def dataset6(shared_data: Path):  # type: ignore[no-untyped-def]
    return load_mrclam(shared_data / "mrclam" / "MRCLAM_Dataset6")


def test_raw_layout_counts_and_rows_match_the_files(dataset6) -> None:  # type: ignore[no-untyped-def]
    assert dataset6.layout == "raw"
    assert dataset6.dataset_number == 6
    assert dataset6.landmark_label_swap is None
    r1 = dataset6.robots[1]
    # 61785 odometry rows; first "1248444187.156 0.086 -0.398", last "...5075.103 0 0".
    assert r1.odometry_t_ns.shape == (61785,)
    assert r1.odometry_t_ns[0] == 1_248_444_187_156_000_000
    assert r1.odometry_v_mps[0] == pytest.approx(0.086)
    assert r1.odometry_omega_radps[0] == pytest.approx(-0.398)
    assert r1.odometry_t_ns[-1] == 1_248_445_075_103_000_000
    # 1942 sightings = 1534 landmarks + 407 robots + 1 unknown barcode (43).
    assert len(r1.landmarks) + len(r1.robot_sightings) + r1.dropped_unknown_barcodes == 1942
    assert (len(r1.landmarks), len(r1.robot_sightings), r1.dropped_unknown_barcodes) == (
        1534,
        407,
        1,
    )
    # First row "1248444189.599 14 3.787 -0.257": barcode 14 is robot 2.
    assert r1.robot_sightings.t_ns[0] == 1_248_444_189_599_000_000
    assert r1.robot_sightings.subject[0] == 2
    assert r1.robot_sightings.range_m[0] == pytest.approx(3.787)
    # Second row: barcode 90 is landmark 15.
    assert r1.landmarks.subject[0] == 15
    assert r1.landmarks.range_m[0] == pytest.approx(6.758)
    # Last row "1248444927.166 9 1.110 0.469": barcode 9 is landmark 18.
    assert r1.landmarks.t_ns[-1] == 1_248_444_927_166_000_000
    assert r1.landmarks.subject[-1] == 18
    assert r1.landmarks.bearing_rad[-1] == pytest.approx(0.469)
    r4 = dataset6.robots[4]
    assert r4.groundtruth_pose.shape == (61714, 3)
    np.testing.assert_allclose(r4.groundtruth_pose[-1], [2.80240110, 2.22153170, -0.83650000])
    assert np.all(np.isin(r1.landmarks.subject, np.arange(6, 21)))
    assert np.all(np.isin(r1.robot_sightings.subject, [2, 3, 4, 5]))


def test_landmark_truth_and_barcodes(dataset6) -> None:  # type: ignore[no-untyped-def]
    assert dataset6.barcode_to_subject[5] == 1
    assert dataset6.barcode_to_subject[25] == 20
    assert len(dataset6.barcode_to_subject) == 20
    positions = dataset6.landmark_scoring_positions()
    assert sorted(positions) == list(range(6, 21))
    np.testing.assert_allclose(positions[6], [0.58831396, -4.28264845])


def test_events_are_time_ordered_and_complete(dataset6) -> None:  # type: ignore[no-untyped-def]
    r = dataset6.robots[2]
    events = r.events()
    assert np.all(np.diff(events.t_ns) >= 0)
    counts = np.bincount(events.kind, minlength=3)
    assert counts[EVENT_ODOMETRY] == r.odometry_t_ns.shape[0]
    assert counts[EVENT_LANDMARK] == len(r.landmarks)
    assert counts[EVENT_ROBOT_SIGHTING] == len(r.robot_sightings)
    lm = events.kind == EVENT_LANDMARK
    np.testing.assert_array_equal(r.landmarks.t_ns[events.index[lm]], events.t_ns[lm])


def test_resampled_layout(shared_data: Path) -> None:
    d = load_mrclam(shared_data / "mrclam" / "MRCLAM_Dataset1_resampled50Hz", robots=(2,))
    assert d.layout == "resampled"
    assert d.landmark_label_swap == (11, 17)
    r = d.robots[2]
    # 75000 rows on the 0.02 s grid from 0 to 1500 s (re-based times).
    assert r.odometry_t_ns.shape == (75000,)
    assert r.odometry_t_ns[0] == 0
    assert r.odometry_t_ns[-1] == 1_500_000_000_000
    assert np.median(np.diff(r.odometry_t_ns)) == 20_000_000
    assert len(r.landmarks) + len(r.robot_sightings) + r.dropped_unknown_barcodes == 6699
    # First row "12.24 25 4.164 -0.262": in this dataset barcode 25 is landmark 12.
    assert r.landmarks.t_ns[0] == 12_240_000_000
    assert r.landmarks.subject[0] == 12
    # The swap exchanges the scoring positions of 11 and 17, nothing else.
    swapped = d.landmark_scoring_positions()
    i11 = int(np.flatnonzero(d.landmark_subject == 11)[0])
    i17 = int(np.flatnonzero(d.landmark_subject == 17)[0])
    np.testing.assert_array_equal(swapped[11], d.landmark_position_m[i17])
    np.testing.assert_array_equal(swapped[17], d.landmark_position_m[i11])


def test_victoria_park_files(shared_data: Path) -> None:
    vp = load_victoria_park(shared_data / "victoria_park")
    assert vp.wheel.t_ns.shape == (61945,)
    assert vp.wheel.t_ns[0] == 21_940_000_000
    assert vp.wheel.t_ns[-1] == 1_570_540_000_000
    assert vp.gps.t_ns.shape == (4466,)
    assert vp.gps.t_ns[0] == 20_967_000_000
    np.testing.assert_allclose(vp.gps.xy_m[0], [-67.64927094, -41.71421779], atol=1e-8)
    assert vp.graph.pose_count == 6969
    assert vp.graph.sighting_pose.shape == (3640,)
    np.testing.assert_allclose(vp.graph.odometry[0], [0.000985144, -3.63222e-10, -1.54136e-06])
    np.testing.assert_allclose(vp.graph.sighting_xy_m[0], [11.5387, -3.2007])
    assert np.unique(vp.graph.sighting_tree_id).shape == (151,)
    np.testing.assert_allclose(vp.graph.odometry_covariance[0], np.diag([1e-4, 4e-6, 4e-6]))


def test_victoria_park_pose_times_follow_path_length(shared_data: Path) -> None:
    vp = load_victoria_park(shared_data / "victoria_park")
    t = vp.pose_t_ns
    assert np.all(np.diff(t) >= 0)
    assert t[0] == vp.wheel.t_ns[0]
    # The last pose is where the truck came to its final stop: it never moves after it.
    assert t[-1] < vp.wheel.t_ns[-1]
    assert np.all(vp.wheel.speed_mps[vp.wheel.t_ns > t[-1]] == 0.0)
    # While moving, poses come at the laser's rate, every ~0.2 s.
    step = np.diff(t) * 1e-9
    assert 0.19 < float(np.median(step)) < 0.25
    # Path lengths agree to ~1e-4 (SOURCE.txt): the raw ratio before rescaling.
    graph_length = float(np.sum(np.hypot(vp.graph.odometry[:, 0], vp.graph.odometry[:, 1])))
    dt = np.diff(vp.wheel.t_ns) * 1e-9
    wheel_length = float(np.sum(np.abs(vp.wheel.centre_speed_mps()[:-1]) * dt))
    assert graph_length / wheel_length == pytest.approx(1.0, abs=3e-4)


def test_matfile_compressed_element_matches_uncompressed(shared_data: Path, tmp_path: Path) -> None:
    """Re-pack the GPS file's elements as zlib-compressed (miCOMPRESSED) ones and read both."""
    import struct
    import zlib

    raw = (shared_data / "victoria_park" / "aa3_gpsx.mat").read_bytes()
    out = bytearray(raw[:128])
    offset = 128
    while offset < len(raw):
        _, size = struct.unpack_from("<II", raw, offset)
        element = raw[offset : offset + 8 + size]
        packed = zlib.compress(element)
        out += struct.pack("<II", 15, len(packed)) + packed
        offset += 8 + ((size + 7) // 8) * 8
    path = tmp_path / "compressed.mat"
    path.write_bytes(bytes(out))
    plain = read_mat(shared_data / "victoria_park" / "aa3_gpsx.mat")
    packed_vars = read_mat(path)
    assert sorted(plain) == sorted(packed_vars) == ["La_m", "Lo_m", "timeGps"]
    for name in plain:
        np.testing.assert_array_equal(plain[name], packed_vars[name])


def test_matfile_rejects_non_mat(tmp_path: Path) -> None:
    path = tmp_path / "x.mat"
    path.write_bytes(b"not a mat file" * 20)
    with pytest.raises(MatFileError, match="not a MATLAB"):
        read_mat(path)
