"""The installed ``cslam-hil`` command: --version, --help and doctor."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cslam_hil import __version__


def _cslam_hil() -> list[str]:
    exe = shutil.which("cslam-hil", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.fail("the cslam-hil console script is not installed next to this Python")
    return [exe]


def test_version_prints_package_version() -> None:
    out = subprocess.run([*_cslam_hil(), "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"cslam-hil {__version__}"


def test_help_lists_doctor() -> None:
    out = subprocess.run([*_cslam_hil(), "--help"], capture_output=True, text=True, check=True)
    assert "doctor" in out.stdout


def test_doctor_reports_cholmod_and_converged_solve() -> None:
    out = subprocess.run(
        [*_cslam_hil(), "doctor", "--json"], capture_output=True, text=True, check=False
    )
    report = json.loads(out.stdout)
    assert out.returncode == 0, out.stdout
    assert report["ceres_has_suitesparse"] is True
    assert report["ceres_version"].startswith("2.")
    assert report["eigen_version"].startswith("3.")
    solve = report["self_check"]
    assert solve["converged"] is True
    assert solve["linear_solver"] == "SPARSE_NORMAL_CHOLESKY"
    assert solve["sparse_library"] == "SUITE_SPARSE"
    assert solve["final_cost"] < 1e-12 < solve["initial_cost"]
