"""Batch smoother on SE(2) from the C++ core (``cpp/include/cslam/batch_smoother.h``).

Poses and landmarks of one or several robots in one least-squares problem: a prior,
odometry between poses (``r = Log(Z^-1 X_i^-1 X_j)``), range-bearing to landmarks and to
other robots' positions (``r = h(X, p) - z``) with a robust kernel, solved by
Levenberg-Marquardt on Ceres with the GIL released. Poses are rows ``(x_m, y_m, psi_rad)``,
landmarks ``(x_m, y_m)``; information matrices are in the tangent order ``(v_x, v_y, omega)``
(odometry, prior) and ``(range, bearing)`` (observations).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cslam_hil import _core
from cslam_hil.core.pose_graph import RobustKernel

__all__ = ["BatchSmoother", "SmootherOptions", "SmootherSummary", "range_bearing_residual"]

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike


@dataclass(frozen=True)
class SmootherOptions:
    """Mirrors ``cslam::SmootherOptions`` field by field."""

    max_iterations: int = 100
    function_tolerance: float = 1e-9  # stop when the relative cost decrease is below this
    gradient_tolerance: float = 1e-10
    parameter_tolerance: float = 1e-9
    initial_trust_region_radius: float = 1e4  # 1 / initial LM damping
    max_solve_seconds: float = 1e6
    num_threads: int = 1
    # > 0: re-initialize the poses window by window in stamp order first (batch_smoother.h)
    initialization_window_s: float = 0.0
    initialization_iterations: int = 10

    def to_core(self) -> _core.SmootherOptions:
        o = _core.SmootherOptions()
        o.max_iterations = self.max_iterations
        o.function_tolerance = self.function_tolerance
        o.gradient_tolerance = self.gradient_tolerance
        o.parameter_tolerance = self.parameter_tolerance
        o.initial_trust_region_radius = self.initial_trust_region_radius
        o.max_solve_seconds = self.max_solve_seconds
        o.num_threads = self.num_threads
        o.initialization_window_s = self.initialization_window_s
        o.initialization_iterations = self.initialization_iterations
        o.validate()
        return o


@dataclass(frozen=True)
class SmootherSummary:
    initial_cost: float  # 0.5 sum rho(|S r|^2), GTSAM's graph error with the same kernels
    final_cost: float
    iterations: int
    successful_iterations: int
    termination: str  # converged | max_iterations | failure | nothing_to_solve
    message: str
    solve_seconds: float  # wall time, problem construction included


def _rows(value: ArrayLike, cols: int, name: str) -> FloatArray:
    arr = np.ascontiguousarray(np.asarray(value, dtype=np.float64))
    if arr.ndim != 2 or arr.shape[1] != cols:
        raise ValueError(f"{name} must have shape (N, {cols}), got {arr.shape}")
    return arr


def _indices(value: ArrayLike) -> npt.NDArray[np.int64]:
    return np.ascontiguousarray(np.asarray(value, dtype=np.int64).reshape(-1))


def _information(value: ArrayLike, dim: int, n: int, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape == (dim, dim):
        arr = np.broadcast_to(arr, (n, dim, dim))
    if arr.shape != (n, dim, dim):
        raise ValueError(f"{name} must have shape ({dim}, {dim}) or ({n}, {dim}, {dim})")
    return np.ascontiguousarray(arr.reshape(n, dim * dim))


def _observations(
    observers: ArrayLike, targets: ArrayLike, z: ArrayLike, information: ArrayLike
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], FloatArray, FloatArray]:
    zz = _rows(z, 2, "z")
    return (
        _indices(observers),
        _indices(targets),
        zz,
        _information(information, 2, zz.shape[0], "information"),
    )


class BatchSmoother:
    """The core's ``BatchSmoother``: add variables and factors in bulk, then ``optimize``."""

    def __init__(self) -> None:
        self._core = _core.BatchSmoother()

    def add_poses(self, poses: ArrayLike, stamps_s: ArrayLike | None = None) -> int:
        """Adds (N, 3) initial poses with their times [s] (which only order the windowed
        initialization; zeros when ``None``); returns the index of the first."""
        rows = _rows(poses, 3, "poses")
        stamps = (
            np.zeros(rows.shape[0])
            if stamps_s is None
            else np.ascontiguousarray(np.asarray(stamps_s, dtype=np.float64).reshape(-1))
        )
        return int(self._core.add_poses(rows, stamps))

    def add_landmarks(self, points: ArrayLike) -> int:
        """Adds (M, 2) initial landmark positions; returns the index of the first."""
        return int(self._core.add_landmarks(_rows(points, 2, "points")))

    def add_pose_prior(self, pose: int, mean: ArrayLike, information: ArrayLike) -> None:
        self._core.add_pose_prior(
            int(pose), np.asarray(mean, dtype=np.float64), np.asarray(information, dtype=np.float64)
        )

    def add_odometry(
        self, from_poses: ArrayLike, to_poses: ArrayLike, deltas: ArrayLike, information: ArrayLike
    ) -> None:
        """``deltas`` (K, 3): each ``to`` pose in the frame of its ``from`` pose; information
        (3, 3) for all or (K, 3, 3)."""
        d = _rows(deltas, 3, "deltas")
        self._core.add_odometry(
            _indices(from_poses),
            _indices(to_poses),
            d,
            _information(information, 3, d.shape[0], "information"),
        )

    def add_landmark_observations(
        self,
        poses: ArrayLike,
        landmarks: ArrayLike,
        z: ArrayLike,
        information: ArrayLike,
        kernel: RobustKernel = RobustKernel.NONE,
        width: float = 1.0,
    ) -> None:
        """``z`` (K, 2) as (range_m, bearing_rad); ``width`` in whitened units."""
        self._core.add_landmark_observations(
            *_observations(poses, landmarks, z, information), int(kernel), float(width)
        )

    def add_pose_observations(
        self,
        observers: ArrayLike,
        targets: ArrayLike,
        z: ArrayLike,
        information: ArrayLike,
        kernel: RobustKernel = RobustKernel.NONE,
        width: float = 1.0,
    ) -> None:
        """Range-bearing of each target pose's position from its observer pose."""
        self._core.add_pose_observations(
            *_observations(observers, targets, z, information), int(kernel), float(width)
        )

    @property
    def num_poses(self) -> int:
        return int(self._core.num_poses())

    @property
    def num_landmarks(self) -> int:
        return int(self._core.num_landmarks())

    def poses(self) -> FloatArray:
        return np.asarray(self._core.poses())

    def landmarks(self) -> FloatArray:
        return np.asarray(self._core.landmarks())

    def observation_chi2(self) -> FloatArray:
        """``r^T Omega r`` of every range-bearing factor, landmarks and sightings, in the
        order added, without the kernel."""
        return np.asarray(self._core.observation_chi2())

    def optimize(self, options: SmootherOptions | None = None) -> SmootherSummary:
        s = self._core.optimize((options or SmootherOptions()).to_core())
        return SmootherSummary(
            initial_cost=s.initial_cost,
            final_cost=s.final_cost,
            iterations=s.iterations,
            successful_iterations=s.successful_iterations,
            termination=s.termination,
            message=s.message,
            solve_seconds=s.solve_seconds,
        )


def range_bearing_residual(
    z: ArrayLike, pose: ArrayLike, point: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(r, J_r_pose, J_r_point)`` of the smoother's range-bearing factor: ``r = h - z``
    (bearing wrapped), the pose Jacobian for its right perturbation ``X Exp(d)``."""
    r, J_x, J_p = _core.smoother_range_bearing_residual(
        np.asarray(z, dtype=np.float64),
        np.asarray(pose, dtype=np.float64),
        np.asarray(point, dtype=np.float64),
    )
    return np.asarray(r), np.asarray(J_x), np.asarray(J_p)
