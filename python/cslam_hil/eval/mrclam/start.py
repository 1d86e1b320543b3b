"""Where and when every MRCLAM run starts: at the later of the first odometry sample and the
first ground-truth sample, at the ground-truth pose interpolated there (the issue's "each
robot started at its ground-truth initial pose")."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from cslam_hil.analysis.metrics import interpolate_poses
from cslam_hil.datasets.mrclam import RobotLog

__all__ = ["start_state"]


def start_state(log: RobotLog) -> tuple[int, npt.NDArray[np.float64]]:
    """``(t0_ns, pose0)`` for one robot."""
    t0_ns = int(max(log.odometry_t_ns[0], log.groundtruth_t_ns[0]))
    pose, _ = interpolate_poses(
        np.array([t0_ns], dtype=np.int64), log.groundtruth_t_ns, log.groundtruth_pose
    )
    return t0_ns, pose[0]
