"""The autopilot as a sensor source: its GPS_RAW_INT and ATTITUDE anchor and update the
estimate through the same decoders (MAVLink bytes as a UDP or serial link delivers them)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from cslam_hil.config import parse_config
from cslam_hil.messages import Stamp
from cslam_hil.runtime.geodesy import LocalTangentPlane
from cslam_hil.runtime.wiring import build_core


def test_autopilot_gps_and_attitude_drive_the_estimate() -> None:
    cfg = parse_config(
        {
            "vehicle_id": 2,
            "sensors": {
                "ap": {"role": "autopilot", "format": "mavlink", "port": "/dev/null"},
            },
            "outputs": {"mcap": {"enabled": False}},
        }
    )
    core = build_core(cfg)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    ltp = LocalTangentPlane(39.55, 2.62)
    for k in range(20):
        t_ns = 1_000_000_000 + k * 100_000_000
        # Boat at rest, bow to the north-east; fixes scattered by half a metre.
        east, north = 0.5 * math.cos(1.7 * k), 0.5 * math.sin(2.3 * k)
        lat, lon, _ = ltp.to_geodetic(east, north, 0.0)
        gps = mav.gps_raw_int_encode(
            t_ns // 1000,
            3,
            round(lat * 1e7),
            round(lon * 1e7),
            10_000,
            80,
            120,
            0,
            0,
            12,
            h_acc=1500,
        )
        att = mav.attitude_encode(t_ns // 1_000_000, 0.0, 0.0, math.radians(45.0), 0.0, 0.0, 0.0)
        stamp = Stamp(t_ns, t_ns + 1_700_000_000 * 10**9)
        core.on_data("ap", att.pack(mav) + gps.pack(mav), stamp)
        core.on_tick(stamp)
    est = core.estimator
    assert est.anchored
    pose, cov = est.global_pose()
    # Yaw from ATTITUDE (clockwise from north 45 deg) is ENU 45 deg; the position stays
    # among the fixes (the first one anchored the plane).
    assert math.remainder(pose[2] - math.radians(45.0), 2 * math.pi) == pytest.approx(0.0, abs=1e-3)
    assert math.hypot(pose[0] + 0.5, pose[1]) < 0.5  # the fixes centre, seen from the first
    assert cov[0, 0] < 1.5**2 + 1.0
    counts = est.counters.by_kind
    assert counts["gps"].get("accepted", 0) >= 10
    assert counts["heading"].get("accepted", 0) >= 10
