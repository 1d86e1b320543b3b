"""MAVLink out: the ENU covariance as NED, and the lean ODOMETRY framing."""

from __future__ import annotations

import itertools
import random
import socket

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from cslam_hil.config import MavlinkOutputConfig
from cslam_hil.messages import EstimateOut
from cslam_hil.runtime.mavlink_out import (
    TILT_VARIANCE_RAD2,
    Z_VARIANCE_M2,
    MavlinkOutput,
    enu_to_ned_covariance6,
)


def test_enu_to_ned_covariance6_against_the_rotated_matrix() -> None:
    # NED (x, y, z, roll, pitch, yaw) = T @ ENU (e, n, psi) with x = n, y = e, yaw = -psi;
    # the 6x6 is T C T^T plus the fixed z and tilt variances.
    cov = np.array([[4.0, 0.5, -0.3], [0.5, 9.0, 0.2], [-0.3, 0.2, 0.01]])
    T = np.zeros((6, 3))
    T[0, 1] = T[1, 0] = 1.0
    T[5, 2] = -1.0
    full = T @ cov @ T.T
    full[2, 2] = Z_VARIANCE_M2
    full[3, 3] = full[4, 4] = TILT_VARIANCE_RAD2
    want = [full[i, j] for i in range(6) for j in range(i, 6)]
    got = enu_to_ned_covariance6(tuple(cov.reshape(-1).tolist()))
    assert len(got) == 21
    assert got == want
    assert got[0] == 9.0  # north variance first
    assert got[5] == -0.2  # north-yaw: sign of yaw flips


def test_lean_odometry_frames_are_pymavlinks_bytes() -> None:
    # Random estimates (degraded ones end the payload in a zero byte that MAVLink 2 drops)
    # through the lean framing and through pymavlink's message objects: same datagrams.
    rng = random.Random(5)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(2.0)
    cfg = MavlinkOutputConfig(enabled=True, url=f"udpout:127.0.0.1:{sink.getsockname()[1]}")
    lean, plain = MavlinkOutput(cfg, 7), MavlinkOutput(cfg, 7)
    plain.lean = False
    assert lean.lean
    for i in range(300):
        cov = [rng.uniform(-1.0, 1.0) for _ in range(9)]
        cov[0] = cov[4] = cov[8] = rng.choice([0.0, rng.uniform(0.0, 100.0)])
        est = EstimateOut(
            time_ns=rng.randint(0, 10**15),
            host_utc_ns=0,
            pose=(
                rng.uniform(-5e3, 5e3),
                rng.choice([0.0, rng.uniform(-5e3, 5e3)]),
                rng.uniform(-4, 4),
            ),
            covariance=tuple(cov),
            velocity_body_mps=(rng.uniform(-5, 5), rng.choice([0.0, -0.0, rng.uniform(-1, 1)])),
            yaw_rate_radps=rng.choice([0.0, rng.uniform(-1, 1)]),
            degraded=i % 3 == 0,
            submap=0,
            trigger_sensor="gps",
            trigger_mono_ns=None,
        )
        lean.publish(est)
        plain.publish(est)
        got, want = sink.recv(4096), sink.recv(4096)
        assert got == want
        msg = mavlink2.MAVLink(None).parse_char(got)
        assert msg is not None
        assert msg.get_type() == "ODOMETRY"
        assert msg.quality == (0 if est.degraded else 100)
    assert lean.sent == plain.sent == 300
    lean.close()
    plain.close()
    sink.close()


def test_sequence_numbers_count_up_and_wrap() -> None:
    # Each frame takes the next sequence number, as pymavlink's MAVLink.send gives them:
    # an autopilot reads gaps as lost packets.
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(2.0)
    cfg = MavlinkOutputConfig(enabled=True, url=f"udpout:127.0.0.1:{sink.getsockname()[1]}")
    out = MavlinkOutput(cfg, 3)
    est = EstimateOut(
        time_ns=10**9,
        host_utc_ns=0,
        pose=(1.0, 2.0, 0.5),
        covariance=tuple(np.eye(3).reshape(-1).tolist()),
        velocity_body_mps=(1.0, 0.0),
        yaw_rate_radps=0.0,
        degraded=False,
        submap=0,
        trigger_sensor="",
        trigger_mono_ns=None,
    )
    parser = mavlink2.MAVLink(None)
    seqs = []
    for _ in range(300):
        out.publish(est)
        msg = parser.parse_char(sink.recv(4096))
        assert msg is not None
        assert msg.get_type() == "ODOMETRY"
        seqs.append(msg.get_seq())
    sink.close()
    out.close()
    assert seqs[:3] == [0, 1, 2]
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs))
