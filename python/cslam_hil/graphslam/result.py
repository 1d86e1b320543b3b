"""What one single-session graph-SLAM run returns (:func:`cslam_hil.graphslam.pipeline.run_graph_slam`).

Poses are rows ``(x_m, y_m, theta_rad)`` of the robot (not the laser) in the map frame, which
is the frame of the first keyframe's odometry pose. Keyframe points are the laser returns of
the keyframe in the robot frame, so ``pose (+) point`` places them on the map.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

__all__ = ["Closure", "GraphEdge", "GraphSlamResult"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

EdgeKindName = Literal["odometry", "loop"]


@dataclass(frozen=True)
class GraphEdge:
    """One constraint of the final graph: ``measurement`` is the pose of ``to_kf`` in ``from_kf``."""

    from_kf: int
    to_kf: int
    measurement: FloatArray  # (3,) x_m, y_m, theta_rad
    information: FloatArray  # (3, 3) in the tangent order (v_x, v_y, omega)
    kind: EdgeKindName
    active: bool = True  # False: switched off by the back end's outlier mechanism


@dataclass(frozen=True)
class Closure:
    """One loop-closure attempt between two keyframes, accepted or not (and why not)."""

    from_kf: int  # the older keyframe
    to_kf: int  # the current keyframe
    transform: FloatArray  # (3,) pose of to_kf in from_kf as matched (zeros if no match)
    inliers: int  # matched point pairs (scan matcher) or RANSAC inliers
    fitness: float  # fraction of to_kf's points matched within the inlier distance
    accepted: bool
    reason: str  # "accepted" or why it was rejected
    source: str = "proximity"  # candidate source: "proximity" or a place-recognition name


@dataclass(frozen=True)
class GraphSlamResult:
    keyframe_times_s: FloatArray  # (K,) time of each keyframe's scan, seconds (log's clock)
    keyframe_record_index: IntArray  # (K,) index of each keyframe's record in the log
    poses: FloatArray  # (K, 3) optimized robot poses
    odometry_poses: FloatArray  # (K, 3) raw odometry of the robot at the keyframes
    keyframe_points: list[FloatArray]  # K arrays (N_k, 2): returns in the robot frame, metres
    edges: list[GraphEdge]
    closures: list[Closure]
    runtime_s: float  # wall time of run_graph_slam
    log_duration_s: float  # last record time - first record time
    stats: dict[str, float] = field(default_factory=dict)  # counters and timings, for summaries

    @property
    def num_keyframes(self) -> int:
        return int(self.poses.shape[0])

    @property
    def real_time_factor(self) -> float:
        """Log seconds processed per wall second (inf for an instantaneous run)."""
        return self.log_duration_s / self.runtime_s if self.runtime_s > 0 else float("inf")

    @property
    def accepted_closures(self) -> list[Closure]:
        return [c for c in self.closures if c.accepted]
