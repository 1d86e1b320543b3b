"""Mode ``deadreckoning``: integrate each robot's commanded v/omega from its ground-truth
start, with the covariance the noise model gives (so its NEES says whether the process
noise is right)."""

from __future__ import annotations

import time
from collections.abc import Sequence

from cslam_hil.datasets.mrclam import MrclamDataset
from cslam_hil.eval.mrclam.start import start_state
from cslam_hil.eval.types import EvalSettings, RobotRun
from cslam_hil.eval.unicycle import integrate_unicycle, propagate_unicycle_covariance


def run(
    dataset: MrclamDataset, robots: Sequence[int], settings: EvalSettings
) -> dict[int, RobotRun]:
    runs: dict[int, RobotRun] = {}
    for robot in robots:
        log = dataset.robots[robot]
        started = time.perf_counter()
        t0_ns, pose0 = start_state(log)
        t_ns, pose = integrate_unicycle(
            t0_ns, pose0, log.odometry_t_ns, log.odometry_v_mps, log.odometry_omega_radps
        )
        covariance = propagate_unicycle_covariance(t_ns, pose, settings.noise)
        runs[robot] = RobotRun(
            t_ns=t_ns,
            pose=pose,
            pose_covariance=covariance,
            landmarks_xy=None,
            updates_accepted=0,
            updates_rejected=0,
            runtime_s=time.perf_counter() - started,
        )
    return runs
