"""Evaluation on MRCLAM: run one mode over the listed robots and score each against Vicon.

Modes are a registry: ``MODES`` maps a mode name to the module that implements it. Each
such module defines

    def run(dataset: MrclamDataset, robots: Sequence[int], settings: EvalSettings)
        -> dict[int, RobotRun]

returning one ``RobotRun`` per listed robot (single-robot modes run each robot alone;
multi-robot modes such as CLSF may use all of them together). Scoring is the same for
every mode (``score``): adding a mode is one module plus one line here.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from cslam_hil.analysis import metrics
from cslam_hil.datasets.mrclam import MrclamDataset
from cslam_hil.eval import diagnostics
from cslam_hil.eval.mrclam_modes import MODES
from cslam_hil.eval.types import EvalSettings, RobotRun

__all__ = [
    "GROUNDTRUTH_MAX_GAP_NS",
    "MODES",
    "Diagnosis",
    "evaluate",
    "evaluate_with_diagnoses",
    "mode_runner",
    "score",
]


# Vicon drops out now and then (up to ~2 s in Dataset 6); estimate samples inside a longer
# gap than this are not scored rather than compared with a straight line.
GROUNDTRUTH_MAX_GAP_NS = 500_000_000


class ModeRunner(Protocol):
    def __call__(
        self, dataset: MrclamDataset, robots: Sequence[int], settings: EvalSettings
    ) -> dict[int, RobotRun]: ...


def mode_runner(mode: str) -> ModeRunner:
    """The ``run`` function of a registered mode."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; known: {', '.join(sorted(MODES))}")
    runner: ModeRunner = importlib.import_module(MODES[mode]).run
    return runner


@dataclass(frozen=True)
class Diagnosis:
    """One robot's consistency over time (``None`` where its mode has no covariance or
    no update log)."""

    t0_ns: int
    consistency: diagnostics.Consistency | None
    nis: diagnostics.NisWindows | None


def score(
    dataset: MrclamDataset, runs: dict[int, RobotRun]
) -> tuple[dict[str, dict[str, Any]], float, dict[str, Diagnosis]]:
    """Per-robot figures, the team ATE (RMS of all robots' position errors pooled) and
    each robot's diagnosis."""
    landmarks_truth = dataset.landmark_scoring_positions()
    figures: dict[str, dict[str, Any]] = {}
    diagnoses: dict[str, Diagnosis] = {}
    pooled = []
    for robot in sorted(runs):
        run = runs[robot]
        log = dataset.robots[robot]
        result = metrics.ate(
            run.t_ns,
            run.pose,
            log.groundtruth_t_ns,
            log.groundtruth_pose,
            max_gap_ns=GROUNDTRUTH_MAX_GAP_NS,
        )
        pooled.append(result.error_norm_m)
        nees = float("nan")
        diagnosis: dict[str, Any] = {}
        t0_ns = int(run.t_ns[0])
        consistency = nis = None
        if run.pose_covariance is not None:
            scored = np.isin(run.t_ns, result.t_ns)
            cov = run.pose_covariance[scored]
            definite = np.linalg.det(cov) > 0.0
            error = np.column_stack((result.error_xy_m, result.error_heading_rad))
            nees = metrics.mean_nees(error[definite], cov[definite])
            consistency = diagnostics.consistency(result.t_ns, result.error_xy_m, cov[:, :2, :2])
            diagnosis |= consistency.summary(t0_ns)
        if run.updates is not None:
            nis = diagnostics.nis_windows(run.updates, t0_ns)
            diagnosis |= nis.summary()
            diagnosis["updates_by_landmark"] = diagnostics.updates_by_subject(run.updates)
        lm_rmse, lm_count = (
            metrics.landmark_rmse(run.landmarks_xy, landmarks_truth)
            if run.landmarks_xy is not None
            else (float("nan"), 0)
        )
        figures[str(robot)] = {
            "ate_rmse_m": result.rmse_m,
            "max_error_m": result.max_error_m,
            "landmark_rmse_m": _finite_or_none(lm_rmse),
            "landmarks_mapped": lm_count,
            "mean_nees": _finite_or_none(nees),
            "updates_accepted": run.updates_accepted,
            "updates_rejected": run.updates_rejected,
            "runtime_s": run.runtime_s,
            "scored_samples": result.count,
            **diagnosis,
            **run.extra,
        }
        diagnoses[str(robot)] = Diagnosis(t0_ns, consistency, nis)
    return figures, metrics.pooled_rmse(pooled), diagnoses


def evaluate(
    dataset: MrclamDataset, robots: Sequence[int], mode: str, settings: EvalSettings
) -> dict[str, Any]:
    """Run ``mode`` and return the report the ``eval mrclam`` command prints."""
    return evaluate_with_diagnoses(dataset, robots, mode, settings)[0]


def evaluate_with_diagnoses(
    dataset: MrclamDataset, robots: Sequence[int], mode: str, settings: EvalSettings
) -> tuple[dict[str, Any], dict[str, Diagnosis]]:
    """``evaluate``'s report and each robot's diagnosis over time (for figures)."""
    runs = mode_runner(mode)(dataset, robots, settings)
    figures, team, diagnoses = score(dataset, runs)
    report = {
        "dataset": str(dataset.path),
        "layout": dataset.layout,
        "mode": mode,
        "association": settings.association if mode != "deadreckoning" else None,
        "odometry_delay_s": settings.delay_s if mode != "deadreckoning" else None,
        "estimate_odometry_scale": settings.estimate_odometry_scale
        if mode != "deadreckoning"
        else None,
        "recover_after_gated_scans": settings.recover_after_gated_scans
        if mode != "deadreckoning"
        else None,
        "each_alone": settings.each_alone if mode == "smoother" else None,
        "robots": figures,
        "team_ate_rmse_m": team,
        "noise": settings.noise.as_dict(),
        "landmark_label_swap_for_scoring": dataset.landmark_label_swap,
        "groundtruth_max_gap_s": GROUNDTRUTH_MAX_GAP_NS * 1e-9,
    }
    return report, diagnoses


def _finite_or_none(value: float) -> float | None:
    return value if np.isfinite(value) else None
