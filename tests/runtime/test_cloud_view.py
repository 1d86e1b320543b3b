"""The lidar's Foxglove view: a turn now and then recorded as foxglove.PointCloud."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cslam_drivers.captures import load_capture
from cslam_drivers.laser.velodyne import VelodyneDecoder
from cslam_hil.config import parse_config
from cslam_hil.messages import PointCloud, Stamp
from cslam_hil.recording import McapRecorder, read_messages
from cslam_hil.runtime.wiring import build_core

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

_UTC0 = 1_700_000_000_000_000_000


def _config(point_cloud_hz: float) -> object:
    return parse_config(
        {
            "vehicle_id": 1,
            "sensors": {
                "lidar": {
                    "role": "laser",
                    "format": "velodyne",
                    "transport": "udp",
                    "net_port": 2368,
                }
            },
            "outputs": {"mcap": {"point_cloud_hz": point_cloud_hz}},
        }
    )


def test_point_cloud_view_holds_the_turns_points_at_the_configured_rate(
    shared_data: Path, tmp_path: Path
) -> None:
    capture = list(
        load_capture("velodyne", shared_data / "velodyne_pcap" / "velodyne_vlp16_example.pcap")
    )
    span_ns = capture[-1].offset_ns - capture[0].offset_ns + 1_000_000
    # The capture played ten times over (about 1.1 s), each play a turn and a half.
    chunks = [(rep * span_ns + c.offset_ns, c.data) for rep in range(10) for c in capture]
    reference = VelodyneDecoder(per_revolution=True)
    turns: list[PointCloud] = []
    for t, data in chunks:
        turns += [m for m in reference.feed(data, Stamp(t, _UTC0 + t)) if isinstance(m, PointCloud)]
    assert len(turns) >= 10
    path = tmp_path / "cloud.mcap"
    rec = McapRecorder(path, metadata={})
    core = build_core(_config(2.0), rec)  # type: ignore[arg-type]
    for t, data in chunks:
        core.on_data("lidar", data, Stamp(t, _UTC0 + t))
    rec.close()
    views, report = read_messages(path, topics=["/cloud/lidar"])
    assert report.complete
    # The first turn, then the first turn at least 0.5 s after the last view.
    expected, due = [], None
    for turn in turns:
        if due is None or turn.host_mono_ns >= due:
            expected.append(turn)
            due = turn.host_mono_ns + 500_000_000
    assert len(views) == len(expected) >= 2
    assert len(turns) > 4 * len(views)  # the rate, not every turn
    for view, turn in zip(views, expected, strict=True):
        assert view.schema_name == "foxglove.PointCloud"
        assert view.log_time_ns == turn.host_utc_ns
        msg = view.decoded()  # protobuf, against the schema the file holds
        assert msg.frame_id == "lidar"
        assert msg.point_stride == 16
        assert [(f.name, f.offset, f.type) for f in msg.fields] == [
            ("x", 0, 7),
            ("y", 4, 7),
            ("z", 8, 7),
            ("intensity", 12, 7),
        ]
        pts = np.frombuffer(msg.data, dtype="<f4").reshape(-1, 4)
        want = np.column_stack([turn.x_m, turn.y_m, turn.z_m, turn.intensity]).astype("<f4")
        assert pts.shape[0] == len(turn) > 1000
        assert np.array_equal(pts, want)


def test_point_cloud_view_off_and_bad_rate_named(shared_data: Path, tmp_path: Path) -> None:
    capture = load_capture(
        "velodyne", shared_data / "velodyne_pcap" / "velodyne_vlp16_example.pcap"
    )
    path = tmp_path / "off.mcap"
    rec = McapRecorder(path, metadata={})
    core = build_core(_config(0.0), rec)  # type: ignore[arg-type]
    assert core.cfg.outputs.mcap.point_cloud_hz == 0.0
    for c in capture:
        core.on_data("lidar", c.data, Stamp(c.offset_ns, _UTC0 + c.offset_ns))
    rec.close()
    assert core.stats.messages == 1  # a turn was decoded (and its slice recorded)...
    msgs, _ = read_messages(path)
    assert any(m.topic == "/laser/lidar" for m in msgs)
    assert not any(m.topic.startswith("/cloud/") for m in msgs)  # ...but no cloud view
    with pytest.raises(ValueError, match=r"outputs\.mcap\.point_cloud_hz"):
        _config(-1.0)
