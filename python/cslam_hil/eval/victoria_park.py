"""Evaluation on Victoria Park against GPS.

Both the dead reckoning and the filter start at the graph's pose 0 = (0, 0, 0), so their
frame is unrelated to the GPS's local metres. Scoring: the estimate is interpolated (linear
in position) to every GPS fix time inside the drive, one 2D rigid transform (rotation plus
translation, no scale; ``metrics.align_rigid_2d``) is fitted by least squares from those
estimate positions onto the fixes, and the RMS and maximum of the remaining distances are
reported. GPS itself has metre-level error and genuine jumps, which stay in (the reference
methods measured here were scored the same way). Every fix inside the estimate's time span
is scored: the graph has no poses while the truck stands, but its position does not change
then, so interpolating across a stop is exact up to the few centimetres of the step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from cslam_hil.analysis import metrics
from cslam_hil.datasets.victoria_park import VictoriaParkDataset

__all__ = ["VictoriaParkRun", "dead_reckoning", "evaluate_victoria_park", "score_against_gps"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass
class VictoriaParkRun:
    """Poses (N, 3) at ``t_ns`` and what the method reports besides."""

    t_ns: IntArray
    pose: FloatArray
    runtime_s: float
    extra: dict[str, Any]


def dead_reckoning(dataset: VictoriaParkDataset) -> VictoriaParkRun:
    """Compose the graph's odometry increments from (0, 0, 0): the filter's motion input
    with no correction."""
    started = time.perf_counter()
    odometry = dataset.graph.odometry
    poses = np.zeros((odometry.shape[0] + 1, 3))
    psi = np.concatenate(([0.0], np.cumsum(odometry[:, 2])))
    c, s = np.cos(psi[:-1]), np.sin(psi[:-1])
    poses[1:, 0] = np.cumsum(c * odometry[:, 0] - s * odometry[:, 1])
    poses[1:, 1] = np.cumsum(s * odometry[:, 0] + c * odometry[:, 1])
    poses[:, 2] = metrics.wrap_angle(psi)
    return VictoriaParkRun(
        t_ns=dataset.pose_t_ns, pose=poses, runtime_s=time.perf_counter() - started, extra={}
    )


def score_against_gps(run: VictoriaParkRun, dataset: VictoriaParkDataset) -> dict[str, Any]:
    """RMS/max error after the rigid alignment, and the alignment itself."""
    gps_t = dataset.gps.t_ns
    inside = (gps_t >= run.t_ns[0]) & (gps_t <= run.t_ns[-1])
    use = inside
    origin = int(run.t_ns[0])
    tq = (gps_t[use] - origin).astype(np.float64)
    te = (run.t_ns - origin).astype(np.float64)
    estimate_xy = np.column_stack(
        (np.interp(tq, te, run.pose[:, 0]), np.interp(tq, te, run.pose[:, 1]))
    )
    gps_xy = dataset.gps.xy_m[use]
    transform = metrics.align_rigid_2d(estimate_xy, gps_xy)
    error = np.hypot(*(transform.apply(estimate_xy) - gps_xy).T)
    return {
        "rms_error_vs_gps_m": float(np.sqrt(np.mean(error**2))),
        "median_error_vs_gps_m": float(np.median(error)),
        "max_error_vs_gps_m": float(np.max(error)),
        "gps_fixes_scored": int(use.sum()),
        "alignment": {
            "yaw_rad": transform.yaw_rad,
            "translation_m": [float(v) for v in transform.translation_m],
        },
        "runtime_s": run.runtime_s,
        **run.extra,
    }


def evaluate_victoria_park(
    dataset: VictoriaParkDataset, runs: dict[str, VictoriaParkRun]
) -> dict[str, Any]:
    """Score every run against GPS; the report of ``cslam-hil eval victoria-park``."""
    return {
        "dataset": str(dataset.path),
        "poses": dataset.graph.pose_count,
        "tree_sightings": int(dataset.graph.sighting_pose.shape[0]),
        "gps_fixes": int(dataset.gps.t_ns.shape[0]),
        "scoring": (
            "estimate interpolated to GPS fix times, one least-squares 2D rigid transform "
            "(rotation + translation, no scale) from estimate onto GPS, RMS of the remaining "
            "distances"
        ),
        "methods": {name: score_against_gps(run, dataset) for name, run in runs.items()},
    }
