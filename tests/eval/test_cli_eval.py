"""`cslam-hil eval` end to end (dead reckoning, which needs no filter), and Victoria Park's
dead reckoning against its golden figure."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cslam_hil.cli.main import main
from cslam_hil.datasets.victoria_park import load_victoria_park
from cslam_hil.eval.victoria_park import dead_reckoning, evaluate_victoria_park


def test_eval_mrclam_prints_one_json_object(
    shared_data: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(
        [
            "eval",
            "mrclam",
            str(shared_data / "mrclam" / "MRCLAM_Dataset6"),
            "--robots",
            "2,4",
            "--mode",
            "deadreckoning",
            "--json",
        ]
    )
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert sorted(report["robots"]) == ["2", "4"]
    for figures in report["robots"].values():
        for key in (
            "ate_rmse_m",
            "max_error_m",
            "landmark_rmse_m",
            "mean_nees",
            "updates_accepted",
            "updates_rejected",
            "runtime_s",
        ):
            assert key in figures
        assert figures["landmark_rmse_m"] is None  # dead reckoning keeps no map
    assert report["robots"]["2"]["ate_rmse_m"] == pytest.approx(2.9675, abs=2e-3)
    # Team ATE pools the samples of both robots: between the two robots' figures.
    a, b = report["robots"]["2"]["ate_rmse_m"], report["robots"]["4"]["ate_rmse_m"]
    assert min(a, b) < report["team_ate_rmse_m"] < max(a, b)
    assert report["mode"] == "deadreckoning"
    assert report["noise"]["range_sd_m"] > 0


def test_eval_rejects_bad_robot_list(shared_data: Path) -> None:
    with pytest.raises(SystemExit):
        main(["eval", "mrclam", str(shared_data / "mrclam" / "MRCLAM_Dataset6"), "--robots", "7"])


def test_victoria_park_dead_reckoning_against_gps(shared_data: Path) -> None:
    dataset = load_victoria_park(shared_data / "victoria_park")
    report = evaluate_victoria_park(dataset, {"deadreckoning": dead_reckoning(dataset)})
    dr = report["methods"]["deadreckoning"]
    # Golden figure of this scoring; the reference measured here is 92.7 m.
    assert dr["rms_error_vs_gps_m"] == pytest.approx(92.43, abs=0.1)
    assert dr["rms_error_vs_gps_m"] == pytest.approx(92.7, rel=0.02)
    assert dr["gps_fixes_scored"] > 4400
    assert np.isfinite(dr["alignment"]["yaw_rad"])
