"""Dead reckoning: the integrator against closed forms, and Dataset 6 against golden figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cslam_hil.datasets.mrclam import load_mrclam
from cslam_hil.eval.mrclam import evaluate
from cslam_hil.eval.types import MRCLAM_NOISE, EvalSettings
from cslam_hil.eval.unicycle import integrate_unicycle, propagate_unicycle_covariance


def test_constant_turn_lands_on_the_circle() -> None:
    # v = 1 m/s, omega = pi/2 rad/s for 1 s from the origin: a quarter circle of radius 2/pi.
    t = np.arange(0, 11, dtype=np.int64) * 100_000_000
    t_out, pose = integrate_unicycle(0, (0, 0, 0), t, np.ones(11), np.full(11, np.pi / 2))
    r = 2 / np.pi
    np.testing.assert_allclose(pose[-1], [r, r, np.pi / 2], atol=1e-12)
    assert t_out[-1] == 1_000_000_000


def test_covariance_matches_the_step_by_step_recursion() -> None:
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.integers(5, 30, size=200)).astype(np.int64) * 1_000_000
    v = rng.uniform(0, 0.3, 200)
    w = rng.uniform(-1, 1, 200)
    t_out, pose = integrate_unicycle(int(t[0]), (1.0, -2.0, 0.3), t, v, w)
    cov = propagate_unicycle_covariance(t_out, pose, MRCLAM_NOISE)
    qv = MRCLAM_NOISE.velocity_noise_density_mps_rthz**2
    ql = MRCLAM_NOISE.lateral_velocity_noise_density_mps_rthz**2
    qr = MRCLAM_NOISE.yaw_rate_noise_density_radps_rthz**2
    P = np.zeros((3, 3))
    for k in range(pose.shape[0] - 1):
        dt = (t_out[k + 1] - t_out[k]) * 1e-9
        dx, dy = pose[k + 1, :2] - pose[k, :2]
        c, s = np.cos(pose[k, 2]), np.sin(pose[k, 2])
        F = np.array([[1, 0, -dy], [0, 1, dx], [0, 0, 1]])
        G = dt * np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        P = F @ P @ F.T + G @ np.diag([qv, ql, qr]) @ G.T / dt
    np.testing.assert_allclose(cov[-1], P, rtol=1e-9, atol=1e-15)


# Golden figures of `cslam-hil eval mrclam MRCLAM_Dataset6 --mode deadreckoning` (the issue's
# reference measured here: team 2.85 m).
GOLDEN_ATE_M = {1: 2.6154, 2: 2.9675, 3: 4.1597, 4: 1.8304, 5: 1.7634}
GOLDEN_TEAM_ATE_M = 2.8424


def test_dataset6_dead_reckoning_matches_golden(shared_data: Path) -> None:
    dataset = load_mrclam(shared_data / "mrclam" / "MRCLAM_Dataset6")
    report = evaluate(dataset, (1, 2, 3, 4, 5), "deadreckoning", EvalSettings())
    for robot, golden in GOLDEN_ATE_M.items():
        assert report["robots"][str(robot)]["ate_rmse_m"] == pytest.approx(golden, abs=2e-3)
    assert report["team_ate_rmse_m"] == pytest.approx(GOLDEN_TEAM_ATE_M, abs=2e-3)
    assert report["team_ate_rmse_m"] == pytest.approx(2.85, abs=0.05)
