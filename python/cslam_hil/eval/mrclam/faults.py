"""Faults injected into one robot's MRCLAM log, for robustness runs on the shared data.

Each fault is a plain function of the loaded data (the files are never touched):

* ``swapped_barcodes``: the robot reads the barcodes of the two landmarks it sees most as
  each other, for the whole run (a misread that a label cannot reveal);
* ``outlier_ranges``: 5 % of its landmark sightings get a range drawn uniformly from
  0.5-8 m (the arena's span), the bearing kept;
* ``clock_offset``: its odometry is stamped 0.3 s late (commands and camera on two clocks);
* ``dropout``: no sightings at all (landmarks or robots) for 20 s, from its first landmark
  sighting 40 s or more after the start.

:func:`robustness` runs a mode clean and with each fault on each robot in turn, and reports
what degrades: team and faulted-robot ATE against the clean run, and the least share of
samples any robot keeps within 3 sigma of its own covariance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cslam_hil.datasets.mrclam import MrclamDataset, RangeBearing, RobotLog

__all__ = [
    "FAULTS",
    "Degradation",
    "dropout_window",
    "inject",
    "robustness",
    "time_slice",
]

FAULTS = ("swapped_barcodes", "outlier_ranges", "clock_offset", "dropout")
OUTLIER_SHARE = 0.05
OUTLIER_RANGE_M = (0.5, 8.0)
CLOCK_OFFSET_S = 0.3
DROPOUT_START_S = 40.0
DROPOUT_S = 20.0


def _cut(s: RangeBearing, keep: np.ndarray) -> RangeBearing:
    return RangeBearing(s.t_ns[keep], s.subject[keep], s.range_m[keep], s.bearing_rad[keep])


def _slice_log(log: RobotLog, end_ns: int) -> RobotLog:
    odo = log.odometry_t_ns <= end_ns
    gt = log.groundtruth_t_ns <= end_ns
    return replace(
        log,
        odometry_t_ns=log.odometry_t_ns[odo],
        odometry_v_mps=log.odometry_v_mps[odo],
        odometry_omega_radps=log.odometry_omega_radps[odo],
        landmarks=_cut(log.landmarks, log.landmarks.t_ns <= end_ns),
        robot_sightings=_cut(log.robot_sightings, log.robot_sightings.t_ns <= end_ns),
        groundtruth_t_ns=log.groundtruth_t_ns[gt],
        groundtruth_pose=log.groundtruth_pose[gt],
    )


def start_ns(dataset: MrclamDataset) -> int:
    """The common start: the latest first ground-truth sample of the robots."""
    return max(int(log.groundtruth_t_ns[0]) for log in dataset.robots.values())


def time_slice(dataset: MrclamDataset, seconds: float) -> MrclamDataset:
    """The first ``seconds`` after the common start of every robot's log (odometry,
    sightings and Vicon cut alike)."""
    end = start_ns(dataset) + round(seconds * 1e9)
    return replace(dataset, robots={r: _slice_log(log, end) for r, log in dataset.robots.items()})


def dropout_window(dataset: MrclamDataset, robot: int) -> tuple[int, int]:
    """[t0, t1) of the ``dropout`` fault: 20 s from the robot's first landmark sighting at
    least 40 s after the common start (so the window takes sightings away)."""
    lm = dataset.robots[robot].landmarks
    earliest = start_ns(dataset) + round(DROPOUT_START_S * 1e9)
    later = lm.t_ns[lm.t_ns >= earliest]
    t0 = int(later[0]) if later.size else earliest
    return t0, t0 + round(DROPOUT_S * 1e9)


def inject(dataset: MrclamDataset, robot: int, fault: str, seed: int = 0) -> MrclamDataset:
    """``dataset`` with ``fault`` (one of :data:`FAULTS`) in robot ``robot``'s log."""
    if fault not in FAULTS:
        raise ValueError(f"unknown fault {fault!r}; known: {', '.join(FAULTS)}")
    if robot not in dataset.robots:
        raise ValueError(f"robot {robot} is not loaded")
    log = dataset.robots[robot]
    lm = log.landmarks
    if fault == "swapped_barcodes":
        subjects, counts = np.unique(lm.subject, return_counts=True)
        if subjects.size < 2:
            raise ValueError(f"robot {robot} sees fewer than two landmarks: nothing to swap")
        a, b = subjects[np.argsort(counts)[-2:]]
        subject = lm.subject.copy()
        subject[lm.subject == a] = b
        subject[lm.subject == b] = a
        log = replace(log, landmarks=replace(lm, subject=subject))
    elif fault == "outlier_ranges":
        rng = np.random.default_rng(seed)
        hit = rng.random(len(lm)) < OUTLIER_SHARE
        range_m = lm.range_m.copy()
        range_m[hit] = rng.uniform(*OUTLIER_RANGE_M, size=int(hit.sum()))
        log = replace(log, landmarks=replace(lm, range_m=range_m))
    elif fault == "clock_offset":
        log = replace(log, odometry_t_ns=log.odometry_t_ns + round(CLOCK_OFFSET_S * 1e9))
    else:
        t0, t1 = dropout_window(dataset, robot)

        def outside(s: RangeBearing) -> RangeBearing:
            return _cut(s, (s.t_ns < t0) | (s.t_ns >= t1))

        log = replace(log, landmarks=outside(lm), robot_sightings=outside(log.robot_sightings))
    return replace(dataset, robots=dataset.robots | {robot: log})


@dataclass(frozen=True)
class Degradation:
    """One faulted run against the clean one."""

    fault: str
    robot: int  # the robot whose log carries the fault
    team_ate_m: float
    clean_team_ate_m: float
    robot_ate_m: float
    clean_robot_ate_m: float
    least_within_3_sigma: float  # over all robots of the run
    least_robot: int  # the robot with that share

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def robustness(
    dataset: MrclamDataset,
    robots: Sequence[int],
    mode: str,
    settings: Any,
    faults: Sequence[str] = FAULTS,
    clean: dict[str, Any] | None = None,
) -> list[Degradation]:
    """Runs ``mode`` clean (unless its report is given), then once per (fault, robot) with
    the fault in that robot only."""
    from cslam_hil.eval.mrclam import evaluate

    if clean is None:
        clean = evaluate(dataset, robots, mode, settings)
    out: list[Degradation] = []
    for fault in faults:
        for robot in robots:
            report = evaluate(inject(dataset, robot, fault), robots, mode, settings)
            shares = {int(r): f["share_within_3_sigma"] for r, f in report["robots"].items()}
            least = min(shares, key=lambda r: shares[r])
            out.append(
                Degradation(
                    fault=fault,
                    robot=robot,
                    team_ate_m=report["team_ate_rmse_m"],
                    clean_team_ate_m=clean["team_ate_rmse_m"],
                    robot_ate_m=report["robots"][str(robot)]["ate_rmse_m"],
                    clean_robot_ate_m=clean["robots"][str(robot)]["ate_rmse_m"],
                    least_within_3_sigma=shares[least],
                    least_robot=least,
                )
            )
    return out
