"""``cslam-hil doctor``: report what the core was built with and check it works.

Prints the versions of the core, Eigen and Ceres, whether Ceres has SuiteSparse
(CHOLMOD), which BLAS serves CHOLMOD (OpenBLAS solves 3D pose graphs faster than Debian's
ATLAS; a warning, not a failure), and solves a small pose graph with Ceres. Exits non-zero
when the core does not load, Ceres lacks CHOLMOD, or the solve does not reach the known
optimum.
"""

from __future__ import annotations

import argparse
from typing import Any


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "doctor",
        help="check the C++ core, Eigen, Ceres (CHOLMOD) and a live solve",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        from cslam_hil import core
    except ImportError as exc:  # the extension did not build or does not match this Python
        print(f"FAIL  core: cannot import cslam_hil._core: {exc}")
        return 1

    info = core.build_info()
    check = core.self_check()
    ok = info.ceres_has_suitesparse and check.converged
    if args.json:
        report = {
            "ok": ok,
            "core_version": info.core_version,
            "eigen_version": info.eigen_version,
            "ceres_version": info.ceres_version,
            "ceres_has_suitesparse": info.ceres_has_suitesparse,
            "ceres_has_eigen_sparse": info.ceres_has_eigen_sparse,
            "blas_vendor": info.blas_vendor,
            "blas_library": info.blas_library,
            "lapack_library": info.lapack_library,
            "self_check": {
                "converged": check.converged,
                "initial_cost": check.initial_cost,
                "final_cost": check.final_cost,
                "max_pose_error": check.max_pose_error,
                "iterations": check.iterations,
                "linear_solver": check.linear_solver,
                "sparse_library": check.sparse_library,
                "message": check.message,
            },
        }
        from cslam_hil.cli.jsonl import report_json

        print(report_json(report))
        return 0 if ok else 1

    def line(good: bool, what: str) -> None:
        print(f"{'ok  ' if good else 'FAIL'}  {what}")

    line(True, f"cslam-hil core {info.core_version}")
    line(True, f"Eigen {info.eigen_version}")
    line(True, f"Ceres {info.ceres_version}")
    line(
        info.ceres_has_suitesparse,
        "Ceres has SuiteSparse (CHOLMOD)"
        if info.ceres_has_suitesparse
        else "Ceres was built without SuiteSparse: sparse Cholesky falls back to Eigen",
    )
    blas = f"BLAS {info.blas_vendor} ({info.blas_library or 'not found'})"
    if info.blas_vendor == "OpenBLAS":
        line(True, blas)
    else:
        print(
            f"warn  {blas}: sparse Cholesky of 3D graphs is faster with OpenBLAS "
            "(apt install libopenblas0-pthread, then make setup)"
        )
    line(
        check.converged,
        f"pose-graph solve: {check.linear_solver}/{check.sparse_library}, "
        f"cost {check.initial_cost:.3g} -> {check.final_cost:.3g} in {check.iterations} "
        f"iterations, max pose error {check.max_pose_error:.2e} ({check.message})",
    )
    print("all checks passed" if ok else "some checks failed")
    return 0 if ok else 1
