"""CLSF and the centralized joint EKF on MRCLAM Dataset 6 raw against the issue's targets.

References (issue 4): each robot alone 0.57 m team ATE (mode ekf here: 0.463 m), centralized
joint EKF 0.24 m, with robot sightings 0.16 m. Targets: CLSF <= 0.27 m and every robot better
than alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from cslam_hil.datasets.mrclam import load_mrclam
from cslam_hil.eval.mrclam import evaluate
from cslam_hil.eval.types import EvalSettings

ROBOTS = (1, 2, 3, 4, 5)


@pytest.fixture(scope="module")
def dataset6(shared_data: Path) -> Any:
    return load_mrclam(shared_data / "mrclam" / "MRCLAM_Dataset6")


@pytest.fixture(scope="module")
def alone(dataset6: Any) -> dict[str, Any]:
    return evaluate(dataset6, ROBOTS, "ekf", EvalSettings())


@pytest.fixture(scope="module")
def centralized(dataset6: Any) -> dict[str, Any]:
    return evaluate(dataset6, ROBOTS, "centralized", EvalSettings())


def test_clsf_meets_the_team_target_and_improves_every_robot(
    dataset6: Any, alone: dict[str, Any], centralized: dict[str, Any]
) -> None:
    report = evaluate(dataset6, ROBOTS, "clsf", EvalSettings())
    # Measured with the 0.15 s odometry lead: 0.250 m (centralized 0.234 m, alone 0.492 m).
    assert report["team_ate_rmse_m"] <= 0.27
    assert report["team_ate_rmse_m"] <= 1.1 * centralized["team_ate_rmse_m"]
    for robot in "12345":
        f = report["robots"][robot]
        assert f["ate_rmse_m"] < alone["robots"][robot]["ate_rmse_m"], robot
        assert f["fusions"] > 400  # every 2 s over the ~15 min run
        assert f["landmarks_mapped"] == 15
    # The team's map is better than the best single robot's.
    assert report["robots"]["1"]["landmark_rmse_m"] < min(
        alone["robots"][r]["landmark_rmse_m"] for r in "12345"
    )


def test_centralized_joint_ekf_reproduces_the_reference(
    alone: dict[str, Any], centralized: dict[str, Any]
) -> None:
    # Issue's centralized joint EKF: 0.24 m; measured here 0.234 m (0.15 s lead).
    assert centralized["team_ate_rmse_m"] <= 0.25
    for robot in "12345":
        assert centralized["robots"][robot]["ate_rmse_m"] < alone["robots"][robot]["ate_rmse_m"]


def test_robot_sightings_improve_clsf_and_centralized(
    dataset6: Any, centralized: dict[str, Any]
) -> None:
    settings = EvalSettings(robot_sightings=True)
    clsf = evaluate(dataset6, ROBOTS, "clsf", settings)
    joint = evaluate(dataset6, ROBOTS, "centralized", settings)
    # Measured without the lead 0.152 m (CLSF) and 0.182 m (joint EKF); the joint
    # EKF with sightings 0.16 m.
    assert clsf["team_ate_rmse_m"] <= 0.17
    assert joint["team_ate_rmse_m"] < centralized["team_ate_rmse_m"]
    assert clsf["robots"]["1"]["sightings_applied"] > 3000
