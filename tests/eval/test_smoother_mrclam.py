"""Mode smoother on a short slice of MRCLAM Dataset 6 raw: jointly it must beat the EKF there.

The slice is the first ``SLICE_S`` seconds of every robot's log (odometry, sightings and
Vicon cut alike), so the test runs in seconds; the whole run is bench/bench_smoother.py.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from cslam_hil.datasets.mrclam import MrclamDataset
from cslam_hil.eval.mrclam import evaluate
from cslam_hil.eval.mrclam.faults import time_slice
from cslam_hil.eval.types import EvalSettings

ROBOTS = (1, 2, 3, 4, 5)
SLICE_S = 150.0


@pytest.fixture(scope="module")
def sliced(mrclam_dataset6: MrclamDataset) -> MrclamDataset:
    return time_slice(mrclam_dataset6, SLICE_S)


@pytest.fixture(scope="module")
def ekf(sliced: MrclamDataset) -> dict[str, Any]:
    return evaluate(sliced, ROBOTS, "ekf", EvalSettings())


@pytest.fixture(scope="module")
def joint(sliced: MrclamDataset) -> dict[str, Any]:
    return evaluate(sliced, ROBOTS, "smoother", EvalSettings())


def test_joint_smoother_beats_the_ekf_on_every_robot(
    ekf: dict[str, Any], joint: dict[str, Any]
) -> None:
    # Measured: team 0.139 m against the EKF's 0.302 m. (Each robot alone the smoother does
    # not beat the EKF on this slice: 0.388 m, robot 2 0.67 against 0.46 m; on the whole run
    # it does, 0.297 against 0.463 m.)
    report = joint
    assert report["team_ate_rmse_m"] < 0.6 * ekf["team_ate_rmse_m"]
    for robot in "12345":
        f = report["robots"][robot]
        assert f["ate_rmse_m"] < ekf["robots"][robot]["ate_rmse_m"], robot
        assert f["termination"] == "converged"
        # Scored at the same odometry samples as the EKF, but the smoother's sit at the times
        # the commands act (stamp + the 0.15 s lead): the last ~10 (0.15 s at ~67 Hz) fall
        # past the slice's Vicon.
        assert f["scored_samples"] == pytest.approx(ekf["robots"][robot]["scored_samples"], abs=15)


def test_joint_and_sightings_improve_on_alone(sliced: MrclamDataset, joint: dict[str, Any]) -> None:
    alone = evaluate(sliced, ROBOTS, "smoother", EvalSettings(each_alone=True))
    sight = evaluate(sliced, ROBOTS, "smoother", EvalSettings(robot_sightings=True))
    assert joint["team_ate_rmse_m"] < alone["team_ate_rmse_m"]
    assert sight["team_ate_rmse_m"] < joint["team_ate_rmse_m"]
    assert sight["robots"]["1"]["sightings_used"] > 0
    assert joint["robots"]["1"]["sightings_used"] == 0
    # One shared map: every robot reports the same landmarks.
    maps = [joint["robots"][r]["landmark_rmse_m"] for r in "12345"]
    assert np.ptp(maps) == 0.0
