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


def test_doctor_reports_the_blas_that_serves_cholmod() -> None:
    out = subprocess.run(
        [*_cslam_hil(), "doctor", "--json"], capture_output=True, text=True, check=False
    )
    report = json.loads(out.stdout)
    # The set-up installs OpenBLAS and links it ahead of Ceres' ATLAS (cpp/CMakeLists.txt).
    assert report["blas_vendor"] == "OpenBLAS", report["blas_library"]
    assert Path(report["blas_library"]).is_file()
    assert Path(report["lapack_library"]).is_file()


def test_help_imports_no_heavy_module() -> None:
    # --help builds every subcommand's parser; none may pull numpy, matplotlib, asyncio,
    # the compiled core or importlib.metadata (each costs 0.05-0.6 s of start-up).
    probe = (
        "import sys, contextlib, io\n"
        "from cslam_hil.cli import main\n"
        "with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):\n"
        "    main.main(['--help'])\n"
        "heavy = {'numpy', 'matplotlib', 'asyncio', 'cslam_hil._core', 'importlib.metadata'}\n"
        "print(sorted(heavy & set(sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
