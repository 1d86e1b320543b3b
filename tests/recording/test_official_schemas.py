"""The Foxglove views are the official Foxglove messages, read back with official tools.

The recorder writes each view with foxglove-sdk's own message classes (protobuf) and the
SDK's descriptor as the MCAP schema. Here a boat's recorder writes every kind of view from
known values, the file is read with the official ``mcap`` reader and the ``mcap`` project's
protobuf decoder (``mcap-protobuf-support``) from nothing but the file, and every field
read back is the value written; the schema records are the SDK's descriptors byte for byte.
"""

from __future__ import annotations

import math
from pathlib import Path

import foxglove.messages as fm
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from cslam_hil.messages import EstimateOut, GpsFix, LaserScan, PointCloud, Stamp
from cslam_hil.recording import McapRecorder, read_messages
from cslam_hil.recording.boat_recorder import BoatRecorder
from cslam_hil.recording.schemas import schema_record

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

UTC = 1_760_000_000_123_456_789
VIEWS = {
    "/pose": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransform",
    "/gps/gps": "foxglove.LocationFix",
    "/laser/sick": "foxglove.LaserScan",
    "/cloud/lidar": "foxglove.PointCloud",
    "/map": "foxglove.SceneUpdate",
    "/log": "foxglove.Log",
}


def _record(path: Path) -> None:
    rec = McapRecorder(path, metadata={})
    br = BoatRecorder(rec, name="boat1", record_decoded=True, point_cloud_hz=1.0)
    stamp = Stamp(host_mono_ns=5, host_utc_ns=UTC)
    est = EstimateOut(
        time_ns=5,
        host_mono_ns=5,
        host_utc_ns=UTC,
        pose=(12.5, -3.25, 0.75),
        covariance=(0.1, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.01),
        velocity_body_mps=(1.0, 0.0),
        yaw_rate_radps=0.0,
        degraded=False,
        submap=0,
        trigger_sensor="",
        trigger_mono_ns=None,
        pose_local=(12.5, -3.25, 0.75),
        covariance_local=(0.1, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.01),
        origin=(0.0, 0.0, 0.0),
        num_features=1,
    )
    br.estimate(est)
    fix = GpsFix(
        host_mono_ns=5, host_utc_ns=UTC, lat_deg=39.5, lon_deg=2.625, alt_msl_m=3.0,
        std_east_m=0.5, std_north_m=0.25, std_up_m=1.0,
    )  # fmt: skip
    ranges = np.array([1.5, np.nan, 2.25], dtype=np.float32)
    scan = LaserScan(
        host_mono_ns=5, host_utc_ns=UTC, ranges_m=ranges, angle_start_rad=-0.5,
        angle_increment_rad=0.25,
    )  # fmt: skip
    br.messages("gps", [fix])
    br.messages("sick", [scan])
    xyz = np.array([[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]])
    br.cloud(
        "lidar",
        PointCloud(
            host_mono_ns=5, host_utc_ns=UTC, x_m=xyz[:, 0], y_m=xyz[:, 1], z_m=xyz[:, 2],
            intensity=xyz[:, 3], ring=np.zeros(2), azimuth_rad=np.zeros(2),
            time_offset_ns=np.zeros(2),
        ),
    )  # fmt: skip
    br.feature_map(stamp, 3, [(4.0, 5.0, [[0.04, 0.0], [0.0, 0.01]])])
    br.log(stamp, 3, "GPS silent")
    br.finish()
    rec.close()


@pytest.fixture(scope="module")
def views(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    path = tmp_path_factory.mktemp("views") / "views.mcap"
    _record(path)
    out: dict[str, object] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages(topics=list(VIEWS)):
            assert schema is not None
            assert channel.message_encoding == "protobuf"
            assert schema.encoding == "protobuf"
            assert schema.name == VIEWS[channel.topic]
            # The schema is the SDK's descriptor of that message, as it is.
            official = getattr(fm, schema.name.split(".", 1)[1]).get_schema()
            assert schema.data == bytes(official.data)
            out[channel.topic] = msg
    assert set(out) == set(VIEWS)
    # Our reader decodes the same records (recording/view_decoder.py).
    ours, report = read_messages(path, topics=["/log"])
    assert report.complete
    assert ours[0].decoded().message == "GPS silent"
    return out


def _t(msg: object) -> int:
    ts = msg.timestamp  # type: ignore[attr-defined]
    return int(ts.seconds) * 1_000_000_000 + int(ts.nanos)


def test_pose_and_transform(views: dict[str, object]) -> None:
    pose, tf = views["/pose"], views["/tf"]
    assert _t(pose) == _t(tf) == UTC
    assert pose.frame_id == "enu"  # type: ignore[attr-defined]
    p = pose.pose  # type: ignore[attr-defined]
    assert (p.position.x, p.position.y, p.position.z) == (12.5, -3.25, 0.0)
    assert p.orientation.z == pytest.approx(math.sin(0.375))
    assert p.orientation.w == pytest.approx(math.cos(0.375))
    assert (tf.parent_frame_id, tf.child_frame_id) == ("enu", "base_link")  # type: ignore[attr-defined]
    assert tf.translation.x == 12.5
    assert tf.rotation.z == p.orientation.z


def test_location_fix(views: dict[str, object]) -> None:
    fix = views["/gps/gps"]
    assert _t(fix) == UTC
    assert fix.frame_id == "gps"
    assert (fix.latitude, fix.longitude, fix.altitude) == (39.5, 2.625, 3.0)  # type: ignore[attr-defined]
    assert list(fix.position_covariance) == [0.25, 0, 0, 0, 0.0625, 0, 0, 0, 1.0]  # type: ignore[attr-defined]
    assert fix.position_covariance_type == fm.LocationFixPositionCovarianceType.DiagonalKnown.value  # type: ignore[attr-defined]


def test_laser_scan_keeps_the_ranges_and_no_returns(views: dict[str, object]) -> None:
    scan = views["/laser/sick"]
    assert _t(scan) == UTC
    assert scan.frame_id == "sick"
    assert (scan.start_angle, scan.end_angle) == (-0.5, 0.0)  # type: ignore[attr-defined]
    r = list(scan.ranges)  # type: ignore[attr-defined]
    assert r[0] == 1.5
    assert math.isnan(r[1])
    assert r[2] == 2.25


def test_point_cloud(views: dict[str, object]) -> None:
    cloud = views["/cloud/lidar"]
    assert cloud.point_stride == 16  # type: ignore[attr-defined]
    pts = np.frombuffer(cloud.data, dtype="<f4").reshape(-1, 4)  # type: ignore[attr-defined]
    assert pts.tolist() == [[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]]


def test_map_with_ellipses(views: dict[str, object]) -> None:
    (entity,) = views["/map"].entities  # type: ignore[attr-defined]
    assert entity.id == "submap3"
    assert entity.frame_id == "enu"
    (sphere,) = entity.spheres
    assert (sphere.pose.position.x, sphere.pose.position.y) == (4.0, 5.0)
    (line,) = entity.lines
    assert line.type == fm.LinePrimitiveLineType.LineLoop.value
    # The 2-sigma ellipse of diag(0.04, 0.01): semi-axes 0.4 m along x and 0.2 m along y.
    dx = [p.x - 4.0 for p in line.points]
    dy = [p.y - 5.0 for p in line.points]
    assert max(dx) == pytest.approx(0.4)
    assert max(dy) == pytest.approx(0.2, rel=1e-2)


def test_log_line(views: dict[str, object]) -> None:
    log = views["/log"]
    assert (log.message, log.name, log.level) == ("GPS silent", "boat1", 3)  # type: ignore[attr-defined]


def test_schema_names_are_checked() -> None:
    with pytest.raises(ValueError, match="unknown schema"):
        schema_record("foxglove.NoSuchMessage")
    assert schema_record("cslam.Tick")[0] == "jsonschema"
