"""What the C++ core was built with, and its live Ceres check (``cslam-hil doctor``)."""

from __future__ import annotations

from dataclasses import dataclass

from cslam_hil import _core

__all__ = ["BuildInfo", "SelfCheck", "build_info", "self_check"]


@dataclass(frozen=True, slots=True)
class BuildInfo:
    """What the C++ core was built with."""

    core_version: str
    eigen_version: str
    ceres_version: str
    ceres_has_suitesparse: bool
    ceres_has_eigen_sparse: bool
    blas_vendor: str  # OpenBLAS, ATLAS, MKL, BLIS, reference or unknown
    blas_library: str  # the file that serves CHOLMOD's dgemm_
    lapack_library: str  # ... and its dpotrf_


def build_info() -> BuildInfo:
    info = _core.build_info()
    return BuildInfo(
        core_version=info.core_version,
        eigen_version=info.eigen_version,
        ceres_version=info.ceres_version,
        ceres_has_suitesparse=info.ceres_has_suitesparse,
        ceres_has_eigen_sparse=info.ceres_has_eigen_sparse,
        blas_vendor=info.blas_vendor,
        blas_library=info.blas_library,
        lapack_library=info.lapack_library,
    )


@dataclass(frozen=True, slots=True)
class SelfCheck:
    """Outcome of the core's live Ceres check (a small SE(2) pose graph)."""

    converged: bool
    initial_cost: float
    final_cost: float
    max_pose_error: float
    iterations: int
    linear_solver: str
    sparse_library: str
    message: str


def self_check() -> SelfCheck:
    s = _core.solve_self_check()
    return SelfCheck(
        converged=s.converged,
        initial_cost=s.initial_cost,
        final_cost=s.final_cost,
        max_pose_error=s.max_pose_error,
        iterations=s.iterations,
        linear_solver=s.linear_solver,
        sparse_library=s.sparse_library,
        message=s.message,
    )
