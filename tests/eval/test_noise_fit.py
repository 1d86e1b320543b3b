"""The noise constants the evaluation uses are what the fits on the shared data give."""

from __future__ import annotations

from pathlib import Path

import pytest

from cslam_hil.datasets.mrclam import load_mrclam
from cslam_hil.datasets.victoria_park import load_victoria_park
from cslam_hil.eval.noise_fit import fit_noise
from cslam_hil.eval.types import MRCLAM_NOISE
from cslam_hil.eval.victoria_park_ekf import VICTORIA_PARK_NOISE
from cslam_hil.eval.victoria_park_noise import fit_odometry_noise_against_gps


def test_mrclam_noise_constants_reproduce_from_the_data(shared_data: Path) -> None:
    root = shared_data / "mrclam"
    fit = fit_noise(
        [load_mrclam(root / "MRCLAM_Dataset6"), load_mrclam(root / "MRCLAM_Dataset1_resampled50Hz")]
    )
    # The constants are the fit rounded to two significant digits.
    for name in (
        "velocity_noise_density_mps_rthz",
        "lateral_velocity_noise_density_mps_rthz",
        "yaw_rate_noise_density_radps_rthz",
        "range_sd_m",
        "bearing_sd_rad",
    ):
        assert getattr(fit, name) == pytest.approx(getattr(MRCLAM_NOISE, name), rel=0.05), name
    # SOURCE.txt: commands overstate the motion by 7-10 % and lead it by 0.16-0.3 s; ~3 %
    # of sightings are outliers.
    assert 0.90 <= fit.speed_scale <= 0.94
    assert 0.90 <= fit.yaw_rate_scale <= 0.94
    assert 0.08 <= fit.speed_delay_s <= 0.3
    assert 0.12 <= fit.yaw_rate_delay_s <= 0.3
    assert 0.015 <= fit.outlier_fraction <= 0.04


def test_victoria_park_noise_constants_reproduce_from_gps(shared_data: Path) -> None:
    fit = fit_odometry_noise_against_gps(load_victoria_park(shared_data / "victoria_park"))
    assert fit.velocity_noise_density_mps_rthz == pytest.approx(
        VICTORIA_PARK_NOISE.velocity_noise_density_mps_rthz, rel=0.05
    )
    assert fit.yaw_rate_noise_density_radps_rthz == pytest.approx(
        VICTORIA_PARK_NOISE.yaw_rate_noise_density_radps_rthz, rel=0.05
    )
    assert fit.speed_windows > 1000
    assert fit.yaw_windows > 500
