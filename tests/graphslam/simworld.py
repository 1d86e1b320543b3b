"""A simulated corridor world and a robot driving laps of it: scans ray-cast against the
walls, odometry with a scale and heading bias (the graph-SLAM tests' known truth)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cslam_hil.graphslam.sources import LaserLog, LaserRecord

# A 2.4 m wide corridor around a 14 m x 8 m block, with door bays and pillars so no stretch
# is a featureless corridor.
_WALLS = [
    ((-1.2, -1.2), (15.2, -1.2)),
    ((15.2, -1.2), (15.2, 9.2)),
    ((15.2, 9.2), (-1.2, 9.2)),
    ((-1.2, 9.2), (-1.2, -1.2)),
    ((1.2, 1.2), (12.8, 1.2)),
    ((12.8, 1.2), (12.8, 6.8)),
    ((12.8, 6.8), (1.2, 6.8)),
    ((1.2, 6.8), (1.2, 1.2)),
    ((4.0, -1.2), (4.0, -2.5)),
    ((4.0, -2.5), (5.0, -2.5)),
    ((5.0, -2.5), (5.0, -1.2)),
    ((9.0, 9.2), (9.0, 10.5)),
    ((9.0, 10.5), (10.5, 10.5)),
    ((10.5, 10.5), (10.5, 9.2)),
    ((15.2, 3.0), (14.4, 3.0)),
    ((14.4, 3.0), (14.4, 3.6)),
    ((14.4, 3.6), (15.2, 3.6)),
    ((-1.2, 5.0), (-0.5, 5.0)),
    ((-0.5, 5.0), (-0.5, 5.8)),
    ((-0.5, 5.8), (-1.2, 5.8)),
    ((7.0, 1.2), (7.0, 1.8)),
    ((7.0, 1.8), (7.6, 1.8)),
    ((7.6, 1.8), (7.6, 1.2)),
]


def _cast(pose: np.ndarray, angles: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    a = np.asarray([w[0] for w in _WALLS], dtype=float)
    e = np.asarray([w[1] for w in _WALLS], dtype=float) - a
    d = np.column_stack([np.cos(pose[2] + angles), np.sin(pose[2] + angles)])
    w = a - pose[:2]
    den = d[:, None, 0] * -e[None, :, 1] + d[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[None, :, 0] * -e[None, :, 1] + w[None, :, 1] * e[None, :, 0]) / den
        u = (d[:, None, 0] * w[None, :, 1] - d[:, None, 1] * w[None, :, 0]) / den
    t = np.where((t > 0.05) & (u >= 0) & (u <= 1), t, np.inf)
    r = t.min(axis=1)
    return np.where(np.isfinite(r), r + rng.normal(0.0, 0.01, r.size), np.nan)


def loop_log(laps: float = 1.3) -> tuple[LaserLog, np.ndarray]:
    """The robot drives the corridor's centreline; odometry has a scale and heading bias."""
    rng = np.random.default_rng(0)
    corners = np.array([[0, 0], [14, 0], [14, 8], [0, 8], [0, 0]], dtype=float)
    seg = np.diff(corners, axis=0)
    perimeter = float(np.hypot(*seg.T).sum())
    angles = np.deg2rad(np.arange(-90.0, 90.5, 1.0))
    truth, records = [], []
    odo = np.zeros(3)
    prev = None
    step = 0.1
    for n in range(int(laps * perimeter / step)):
        s = (n * step) % perimeter
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*seg.T))])
        j = int(np.searchsorted(cum, s, side="right") - 1)
        f = (s - cum[j]) / (cum[j + 1] - cum[j])
        xy = corners[j] + f * seg[j]
        # The heading turns at the corners in one step (the odometry sees it as well).
        heading = math.atan2(seg[j, 1], seg[j, 0])
        pose = np.array([xy[0], xy[1], heading])
        if prev is not None:
            c, si = math.cos(prev[2]), math.sin(prev[2])
            dx, dy = pose[0] - prev[0], pose[1] - prev[1]
            inc = np.array(
                [
                    c * dx + si * dy,
                    -si * dx + c * dy,
                    math.atan2(math.sin(pose[2] - prev[2]), math.cos(pose[2] - prev[2])),
                ]
            )
            inc = inc * np.array([1.02, 1.0, 1.0]) + np.array([0.0, 0.0, 0.001])
            co, so = math.cos(odo[2]), math.sin(odo[2])
            odo = np.array(
                [
                    odo[0] + co * inc[0] - so * inc[1],
                    odo[1] + so * inc[0] + co * inc[1],
                    odo[2] + inc[2],
                ]
            )
        prev = pose
        truth.append(pose)
        records.append(
            LaserRecord(
                t_s=0.2 * n,
                ranges_m=_cast(pose, angles, rng),
                angle_min_rad=float(angles[0]),
                angle_increment_rad=float(angles[1] - angles[0]),
                max_range_m=30.0,
                odom_pose=(float(odo[0]), float(odo[1]), float(odo[2])),
            )
        )
    return LaserLog(records, [], Path("simulated"), "carmen"), np.asarray(truth)
