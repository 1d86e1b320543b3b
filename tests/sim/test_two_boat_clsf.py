"""The seed paper's two-boat CLSF experiment: saw-tooth covariance, CLSF beats a single
vehicle on the same measurements, NEES consistency over Monte Carlo runs, unknown start."""

from __future__ import annotations

import numpy as np
import pytest

from cslam_hil.core import chi_square_quantile
from cslam_hil.sim.two_boat_clsf import TwoBoatOptions, nees, position_norm, run_two_boats


@pytest.fixture(scope="module")
def runs() -> list:  # type: ignore[type-arg]
    return [run_two_boats(TwoBoatOptions(seed=s)) for s in range(4)]


def test_covariance_drops_at_every_fusion_saw_tooth(runs: list) -> None:  # type: ignore[type-arg]
    for run in runs:
        assert len(run.fusions) == 6
        ratios = []
        for f in run.fusions:
            assert f.vehicles == [1, 2]
            assert f.duplicates > 0
            for v in (1, 2):
                assert f.position_norm_after_m2[v] < f.position_norm_before_m2[v]
                ratios.append(f.position_norm_after_m2[v] / f.position_norm_before_m2[v])
        # The drops are large, not rounding effects: on average at least a quarter.
        assert np.mean(ratios) < 0.75
        for v in (1, 2):
            # Between fusions the uncertainty builds up again: the largest norm since the
            # previous fusion is well above the smallest one reached right after a fusion.
            norms = position_norm(run.clsf_cov[v])
            assert norms.max() > 1.5 * min(f.position_norm_after_m2[v] for f in run.fusions)


def test_clsf_beats_single_vehicle_on_the_same_measurements(runs: list) -> None:  # type: ignore[type-arg]
    clsf_norm, single_norm, clsf_err, single_err = [], [], [], []
    for run in runs:
        truth = run.truth[1][:, :2]
        clsf_norm.append(position_norm(run.clsf_cov[1]).mean())
        single_norm.append(position_norm(run.single_cov).mean())
        clsf_err.append(np.sqrt(np.mean(np.sum((run.clsf_pose[1][:, :2] - truth) ** 2, axis=1))))
        single_err.append(np.sqrt(np.mean(np.sum((run.single_pose[:, :2] - truth) ** 2, axis=1))))
    # Covariance is lower in every run; the error (a random quantity) on average.
    assert all(c < s for c, s in zip(clsf_norm, single_norm, strict=True))
    assert np.mean(clsf_norm) < 0.8 * np.mean(single_norm)
    assert np.mean(clsf_err) < np.mean(single_err)


def test_nees_of_both_boats_is_consistent_over_50_monte_carlo_runs() -> None:
    n_runs = 50
    per_run = [
        run_two_boats(TwoBoatOptions(seed=1000 + s, duration_s=200.0, run_single_vehicle=False))
        for s in range(n_runs)
    ]
    lo = chi_square_quantile(0.025, 3 * n_runs) / n_runs
    hi = chi_square_quantile(0.975, 3 * n_runs) / n_runs
    for v in (1, 2):
        # Average NEES over runs at every scan time (3 dof: x, y, heading).
        e = np.array([nees(r.truth[v], r.clsf_pose[v], r.clsf_cov[v]) for r in per_run])
        mean_nees = e.mean(axis=0)
        inside = (mean_nees > lo) & (mean_nees < hi)
        # The two-sided 95 % bounds hold at >= 90 % of the times (95 % expected for a
        # perfectly consistent filter; samples are correlated in time).
        assert inside.mean() >= 0.9, (v, inside.mean(), mean_nees.min(), mean_nees.max())
        # And the time-averaged NEES is close to its expected value, 3.
        assert 2.5 < mean_nees.mean() < 3.5


def test_unknown_relative_start_is_aligned_then_fused() -> None:
    run = run_two_boats(TwoBoatOptions(seed=7, unknown_start=True, run_single_vehicle=False))
    assert run.alignment_inliers >= 4
    assert run.alignment_error_m < 1.5
    # Once aligned, boat 2 takes part in every fusion and ends as accurate as boat 1.
    assert run.fusions[-1].vehicles == [1, 2]
    err2 = np.linalg.norm(run.clsf_pose[2][-1, :2] - run.truth[2][-1, :2])
    assert err2 < 1.0
    assert np.isfinite(run.clsf_pose[2][-1]).all()
