"""EKF-SLAM on the real recordings against the issue's targets (needs the C++ filter)."""

from __future__ import annotations

from pathlib import Path

import pytest

from cslam_hil.datasets.mrclam import load_mrclam
from cslam_hil.datasets.victoria_park import load_victoria_park
from cslam_hil.eval.mrclam import evaluate
from cslam_hil.eval.types import EvalSettings
from cslam_hil.eval.victoria_park import dead_reckoning, evaluate_victoria_park


@pytest.fixture(scope="module")
def dataset6(shared_data: Path):  # type: ignore[no-untyped-def]
    return load_mrclam(shared_data / "mrclam" / "MRCLAM_Dataset6")


@pytest.fixture(scope="module")
def dead_reckoning6(dataset6):  # type: ignore[no-untyped-def]
    return evaluate(dataset6, (1, 2, 3, 4, 5), "deadreckoning", EvalSettings())


@pytest.mark.parametrize("recover_after_gated_scans", [5, 0])
def test_mrclam_dataset6_known_association_meets_targets(  # type: ignore[no-untyped-def]
    dataset6, dead_reckoning6, recover_after_gated_scans: int
) -> None:
    settings = EvalSettings(
        association="known", recover_after_gated_scans=recover_after_gated_scans
    )
    report = evaluate(dataset6, (1, 2, 3, 4, 5), "ekf", settings)
    for robot in "12345":
        ekf = report["robots"][robot]
        assert ekf["ate_rmse_m"] < dead_reckoning6["robots"][robot]["ate_rmse_m"]
        assert ekf["updates_accepted"] > 8 * ekf["updates_rejected"]
        assert ekf["landmarks_mapped"] == 15
    # Measured 0.492 m with the 0.15 s lead (0.480 m without; plain filter 0.463 m); the
    # issue's plain reference EKF reaches 0.57 m.
    assert report["team_ate_rmse_m"] <= 0.57


def test_mrclam_dataset6_unknown_association_beats_dead_reckoning(
    dataset6, dead_reckoning6
) -> None:  # type: ignore[no-untyped-def]
    report = evaluate(dataset6, (1, 2, 3, 4, 5), "ekf", EvalSettings(association="unknown"))
    assert report["team_ate_rmse_m"] < dead_reckoning6["team_ate_rmse_m"]


def test_victoria_park_ekf_against_gps(shared_data: Path) -> None:
    from cslam_hil.eval.victoria_park_ekf import run_ekf

    dataset = load_victoria_park(shared_data / "victoria_park")
    report = evaluate_victoria_park(
        dataset, {"deadreckoning": dead_reckoning(dataset), "ekf": run_ekf(dataset)}
    )
    ekf = report["methods"]["ekf"]
    # Measured 5.28 m (references here: EKF 5.9 m, GTSAM batch 6.1 m, limited by GPS).
    assert ekf["rms_error_vs_gps_m"] < 6.0
    assert ekf["update_outcomes"]["accepted"] > 0.9 * report["tree_sightings"]
    assert report["methods"]["deadreckoning"]["rms_error_vs_gps_m"] > 80.0
