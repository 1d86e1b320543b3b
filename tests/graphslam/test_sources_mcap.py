"""``read_mcap_laser`` on a log recorded by the project's own rig: a simulated boat's SICK
scans through the emulator, the driver and the daemon, paired with the daemon's estimate."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cslam_hil.graphslam import LaserLog, open_laser_log, read_mcap_laser
from cslam_hil.sim.demo import DemoOptions, DemoResult, run_demo

OPTIONS = DemoOptions(vehicles=1, duration_s=15.0, seed=4, gps_withheld_after_s=15.0)


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> DemoResult:
    return run_demo(tmp_path_factory.mktemp("rig"), OPTIONS)


@pytest.fixture(scope="module")
def boat_log(demo: DemoResult) -> LaserLog:
    return open_laser_log(demo.mcaps[0])  # auto: told by the MCAP magic


def test_scans_carry_the_configured_laser_geometry(boat_log: LaserLog) -> None:
    log = boat_log
    assert log.format == "mcap"
    # The SICK at 5 Hz for 15 s; a scan before the daemon's first estimate is reported.
    assert 70 <= len(log.records) <= 76
    assert all("no estimate" in i.message for i in log.issues)
    r = log.records[len(log.records) // 2]
    assert r.ranges_m.shape == (541,)  # 270 deg at 0.5 deg
    assert r.angle_min_rad == pytest.approx(math.radians(-135.0))
    assert r.angle_increment_rad == pytest.approx(math.radians(0.5))
    assert r.max_range_m == 19.5  # laser_features.max_range_m of the recorded config
    assert r.laser_offset == (0.0, 0.0, 0.0)
    returns = [int(np.isfinite(x.ranges_m).sum()) for x in log.records]
    assert min(returns) > 0
    assert all(np.nanmax(x.ranges_m) < 19.5 for x in log.records)
    assert np.all(np.diff([x.t_s for x in log.records]) > 0)
    assert log.duration_s == pytest.approx(0.2 * (len(log.records) - 1), abs=0.05)


def test_poses_are_the_estimate_at_the_scan(boat_log: LaserLog, demo: DemoResult) -> None:
    truth = json.loads(demo.truth_path.read_text())["vehicles"]["boat1"]
    t_truth = np.asarray(truth["t_ns"], dtype=np.float64) * 1e-9
    for r in boat_log.records:
        x = np.interp(r.t_s, t_truth, truth["x_m"])
        y = np.interp(r.t_s, t_truth, truth["y_m"])
        yaw = np.interp(r.t_s, t_truth, np.unwrap(truth["yaw_rad"]))
        # The daemon's GNSS-aided EKF at the scan: within its metre-level error of the truth.
        assert math.hypot(r.odom_pose[0] - x, r.odom_pose[1] - y) < 3.0
        assert abs(math.remainder(r.odom_pose[2] - yaw, math.tau)) < math.radians(5.0)


def test_a_cut_log_keeps_the_scans_before_the_cut(demo: DemoResult, tmp_path: Path) -> None:
    whole = demo.mcaps[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: len(whole) // 2])
    log = read_mcap_laser(cut)
    full = read_mcap_laser(demo.mcaps[0])
    assert 0 < len(log.records) < len(full.records)
    assert "ends early" in log.issues[-1].message
    np.testing.assert_array_equal(log.records[5].ranges_m, full.records[5].ranges_m)
    with pytest.raises(ValueError, match="no scans of laser 'sick'"):
        read_mcap_laser(demo.mcaps[0], sensor="sick")


def test_graph_slam_maps_the_boat_log(
    demo: DemoResult, boat_log: LaserLog, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cslam_hil.analysis.export import read_tum
    from cslam_hil.cli.main import main

    out = tmp_path / "map"
    assert main(["graph-slam", str(demo.mcaps[0]), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "mcap"
    assert doc["records"] == len(boat_log.records)
    assert doc["keyframes"] >= 10
    t, poses = read_tum(out / "trajectory_scans.tum")
    np.testing.assert_allclose(t, [r.t_s for r in boat_log.records], atol=1e-6)
    # The map-frame trajectory starts at the first scan's estimate and keeps its shape.
    odo = np.array([r.odom_pose for r in boat_log.records])
    np.testing.assert_allclose(poses[0], odo[0], atol=1e-6)
    path_map = np.hypot(*np.diff(poses[:, :2], axis=0).T).sum()
    path_odo = np.hypot(*np.diff(odo[:, :2], axis=0).T).sum()
    assert path_map == pytest.approx(path_odo, rel=0.1)
    from matplotlib import image

    png = image.imread(str(out / "map.png"))
    assert (png[..., 0] == 0.0).sum() > 100  # occupied cells: the quay and the buoys


def test_scan_views_of_older_recordings_are_json() -> None:
    # Before the views were Foxglove's protobuf messages a scan was JSON with null
    # no-returns; both read as the same ranges, start and step.
    from mcap.records import Schema

    from cslam_hil.graphslam.sources import _scan_view
    from cslam_hil.recording.schemas import laser_scan, schema_record
    from cslam_hil.recording.view_decoder import decode_record

    old = _scan_view({"ranges": [1.5, None, 2.25], "start_angle": -1.0, "end_angle": 1.0})
    encoding, data = schema_record("foxglove.LaserScan")
    schema = Schema(id=1, name="foxglove.LaserScan", encoding=encoding, data=data)
    view = decode_record(
        schema, "protobuf", laser_scan(0, "sick", -1.0, 1.0, [1.5, math.nan, 2.25])
    )
    new = _scan_view(view)
    for ranges, start, step in (old, new):
        assert ranges[0] == 1.5
        assert math.isnan(ranges[1])
        assert ranges[2] == 2.25
        assert (start, step) == (-1.0, 1.0)
    with pytest.raises(ValueError, match="not a list"):
        _scan_view({"ranges": 3, "start_angle": 0.0, "end_angle": 0.0})
