"""The consistency diagnostics of ``eval mrclam``: hand-made errors and NIS series with
known answers, then the command's figures on a real robot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cslam_hil.cli.main import main
from cslam_hil.eval.diagnostics import consistency, nis_windows, updates_by_subject
from cslam_hil.eval.types import UpdateLog

S = 1_000_000_000


def test_mahalanobis_distance_of_a_constructed_error() -> None:
    # Error (3, 4) under covariance diag(1, 4) plus a correlated one, both worked by hand.
    t = np.array([0, S], dtype=np.int64)
    e = np.array([[3.0, 4.0], [1.0, 1.0]])
    p = np.array([[[1.0, 0.0], [0.0, 4.0]], [[2.0, 1.0], [1.0, 2.0]]])
    c = consistency(t, e, p)
    # 9/1 + 16/4 = 13; [1 1] inv([[2 1] [1 2]]) [1 1]^T = (2 - 2 + 2) / 3 = 2/3.
    assert c.mahalanobis_sq == pytest.approx([13.0, 2.0 / 3.0])
    assert c.bound == pytest.approx(11.829, abs=1e-3)  # chi-square(2) at 99.73 %
    assert c.share_within == 0.5
    assert c.first_beyond_ns == 0
    assert c.first_sustained_beyond_ns is None  # one sample is not 5 s


def test_a_lost_filter_is_told_from_a_glitch() -> None:
    t = np.arange(0, 20 * S, S // 10, dtype=np.int64)  # 10 Hz for 20 s
    e = np.zeros((t.size, 2))
    e[20, 0] = 10.0  # a glitch at 2 s
    e[100:, 0] = 10.0  # lost from 10 s on
    p = np.tile(np.eye(2), (t.size, 1, 1))
    p[5] = 0.0  # not positive definite: not judged
    c = consistency(t, e, p)
    assert np.isnan(c.mahalanobis_sq[5])
    assert c.first_beyond_ns == 2 * S
    assert c.first_sustained_beyond_ns == 10 * S
    assert c.share_within == pytest.approx(1.0 - 101 / (t.size - 1))


def test_nis_windows_and_their_chi_square_bounds() -> None:
    # Window 0: four accepted updates of NIS 1, 2, 3, 4 and one gated; window 1: none
    # accepted; window 2: one accepted update.
    t = np.array([1, 2, 3, 4, 5, 31, 65], dtype=np.int64) * S
    nis = np.array([1.0, 2.0, 3.0, 4.0, 20.0, 30.0, 2.0])
    accepted = np.array([True, True, True, True, False, False, True])
    w = nis_windows(UpdateLog(t, np.zeros(7, dtype=np.int64), nis, accepted), 0)
    assert w.start_ns.tolist() == [0, 30 * S, 60 * S]
    assert w.mean_nis[0] == pytest.approx(2.5)
    assert np.isnan(w.mean_nis[1])
    assert w.accepted.tolist() == [4, 0, 1]
    assert w.gated_share[:2] == pytest.approx([0.2, 1.0])
    # Mean of n chi-square(2): chi-square(2n) / n; for n = 1 the 2.5 % and 97.5 % points of
    # chi-square(2) are -2 ln(0.975) and -2 ln(0.025).
    assert w.lower[2] == pytest.approx(-2 * np.log(0.975), rel=1e-6)
    assert w.upper[2] == pytest.approx(-2 * np.log(0.025), rel=1e-6)
    assert w.lower[0] == pytest.approx(2.180 / 4, abs=1e-3)  # chi-square(8) at 2.5 %
    assert w.summary()["nis_windows"] == 2


def test_updates_are_counted_per_landmark() -> None:
    log = UpdateLog(
        np.arange(5, dtype=np.int64),
        np.array([7, 7, 9, 7, 9], dtype=np.int64),
        np.ones(5),
        np.array([True, False, True, True, False]),
    )
    assert updates_by_subject(log) == {
        "7": {"accepted": 2, "rejected": 1},
        "9": {"accepted": 1, "rejected": 1},
    }


def test_eval_mrclam_reports_and_draws_the_diagnostics(
    shared_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    figures = tmp_path / "figures"
    args = ["eval", "mrclam", str(shared_data / "mrclam" / "MRCLAM_Dataset6"), "--robots", "3"]
    assert main([*args, "--figures", str(figures), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    robot = report["robots"]["3"]
    assert 0.0 <= robot["share_within_3_sigma"] <= 1.0
    assert robot["nis_windows"] > 20  # a 30 s window over a ~25 min run
    lm = robot["updates_by_landmark"]
    assert sum(v["accepted"] + v["rejected"] for v in lm.values()) == (
        robot["updates_accepted"] + robot["updates_rejected"]
    )
    assert report["figures"] == [str(figures / "robot3_consistency.png")]
    assert (figures / "robot3_consistency.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
