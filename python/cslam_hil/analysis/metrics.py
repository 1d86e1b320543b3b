"""Trajectory and map error metrics against a reference (ground truth or GPS).

Conventions: poses are rows ``(x_m, y_m, psi_rad)``, times integer nanoseconds. The
reference is interpolated to the estimate's times (linear in position, linear in unwrapped
heading); estimate times that fall outside the reference span, or inside a reference gap
longer than ``max_gap_ns``, are not scored, so a dropout of the reference never turns into
a straight-line "truth".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "AteResult",
    "RigidTransform2D",
    "align_rigid_2d",
    "ate",
    "interpolate_poses",
    "landmark_rmse",
    "mean_nees",
    "pooled_rmse",
    "wrap_angle",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


def wrap_angle(angle_rad: npt.ArrayLike) -> FloatArray:
    """Wrap to (-pi, pi]."""
    a = np.asarray(angle_rad, dtype=np.float64)
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    return np.asarray(wrapped, dtype=np.float64)


def interpolate_poses(
    query_t_ns: IntArray,
    reference_t_ns: IntArray,
    reference_pose: FloatArray,
    max_gap_ns: int | None = None,
) -> tuple[FloatArray, BoolArray]:
    """Reference poses at ``query_t_ns`` and a mask of the queries that could be scored.

    A query is valid when it lies within the reference span and the two reference samples
    around it are at most ``max_gap_ns`` apart (any gap when ``None``). Heading is
    interpolated on the unwrapped angle and wrapped again.
    """
    reference_t_ns = np.asarray(reference_t_ns, dtype=np.int64)
    reference_pose = np.asarray(reference_pose, dtype=np.float64)
    query_t_ns = np.asarray(query_t_ns, dtype=np.int64)
    if reference_pose.ndim != 2 or reference_pose.shape[1] != 3:
        raise ValueError(f"reference_pose must be (N, 3), got {reference_pose.shape}")
    if reference_t_ns.shape[0] != reference_pose.shape[0] or reference_t_ns.shape[0] < 2:
        raise ValueError("reference needs at least two samples with one time each")
    if np.any(np.diff(reference_t_ns) < 0):
        raise ValueError("reference times must be non-decreasing")
    # Times relative to the first reference sample keep float64 exact at ns resolution.
    origin = int(reference_t_ns[0])
    tr = (reference_t_ns - origin).astype(np.float64)
    tq = (query_t_ns - origin).astype(np.float64)
    out = np.empty((query_t_ns.shape[0], 3))
    out[:, 0] = np.interp(tq, tr, reference_pose[:, 0])
    out[:, 1] = np.interp(tq, tr, reference_pose[:, 1])
    out[:, 2] = wrap_angle(np.interp(tq, tr, np.unwrap(reference_pose[:, 2])))
    valid = (query_t_ns >= reference_t_ns[0]) & (query_t_ns <= reference_t_ns[-1])
    if max_gap_ns is not None:
        n = reference_t_ns.shape[0]
        before = np.clip(np.searchsorted(reference_t_ns, query_t_ns, side="right") - 1, 0, n - 2)
        gap = reference_t_ns[before + 1] - reference_t_ns[before]
        on_sample = (reference_t_ns[before] == query_t_ns) | (
            reference_t_ns[before + 1] == query_t_ns
        )
        valid &= (gap <= max_gap_ns) | on_sample
    return out, valid


@dataclass(frozen=True)
class AteResult:
    """Absolute trajectory error of the positions: RMS and maximum over the scored samples,
    and the per-sample errors (``t_ns`` of the scored estimate samples)."""

    rmse_m: float
    max_error_m: float
    count: int
    t_ns: IntArray
    error_xy_m: FloatArray
    error_heading_rad: FloatArray

    @property
    def error_norm_m(self) -> FloatArray:
        return np.asarray(np.hypot(self.error_xy_m[:, 0], self.error_xy_m[:, 1]))


def ate(
    estimate_t_ns: IntArray,
    estimate_pose: FloatArray,
    reference_t_ns: IntArray,
    reference_pose: FloatArray,
    max_gap_ns: int | None = None,
) -> AteResult:
    """ATE of ``estimate_pose`` (N, 3) against the reference interpolated to its times.

    No alignment is applied: the estimate and the reference share a frame (MRCLAM starts
    every robot at its ground-truth pose). Use ``align_rigid_2d`` first where they do not.
    """
    estimate_pose = np.asarray(estimate_pose, dtype=np.float64)
    if estimate_pose.ndim != 2 or estimate_pose.shape[1] != 3:
        raise ValueError(f"estimate_pose must be (N, 3), got {estimate_pose.shape}")
    estimate_t_ns = np.asarray(estimate_t_ns, dtype=np.int64)
    if estimate_t_ns.shape[0] != estimate_pose.shape[0]:
        raise ValueError("estimate_t_ns and estimate_pose differ in length")
    truth, valid = interpolate_poses(estimate_t_ns, reference_t_ns, reference_pose, max_gap_ns)
    if not np.any(valid):
        raise ValueError("no estimate sample lies within the reference's time span")
    error_xy = estimate_pose[valid, :2] - truth[valid, :2]
    error_heading = wrap_angle(estimate_pose[valid, 2] - truth[valid, 2])
    norms = np.hypot(error_xy[:, 0], error_xy[:, 1])
    return AteResult(
        rmse_m=float(np.sqrt(np.mean(norms**2))),
        max_error_m=float(np.max(norms)),
        count=int(norms.shape[0]),
        t_ns=estimate_t_ns[valid],
        error_xy_m=error_xy,
        error_heading_rad=error_heading,
    )


@dataclass(frozen=True)
class RigidTransform2D:
    """``target ~= rotation @ source + translation``: a rotation by ``yaw_rad`` and a
    translation, no scale; ``rmse_m`` is the residual after alignment."""

    rotation: FloatArray
    translation_m: FloatArray
    yaw_rad: float
    rmse_m: float

    def apply(self, points_xy: FloatArray) -> FloatArray:
        points = np.asarray(points_xy, dtype=np.float64)
        return np.asarray(points @ self.rotation.T + self.translation_m)


def align_rigid_2d(source_xy: FloatArray, target_xy: FloatArray) -> RigidTransform2D:
    """Least-squares rotation and translation (no scale) taking ``source_xy`` onto
    ``target_xy``, both (N, 2) with corresponding rows.

    The closed form of Umeyama (IEEE PAMI 13(4), 1991) without the scale: with centred
    point sets and ``H = sum (s_i - s_bar)(t_i - t_bar)^T = U S V^T``,
    ``R = V diag(1, det(V U^T)) U^T`` and ``t = t_bar - R s_bar``; the ``det`` term keeps
    ``R`` a rotation (never a reflection).
    """
    source = np.asarray(source_xy, dtype=np.float64)
    target = np.asarray(target_xy, dtype=np.float64)
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 2:
        raise ValueError(
            f"need two (N, 2) arrays of equal shape, got {source.shape}, {target.shape}"
        )
    if source.shape[0] < 2:
        raise ValueError("need at least two corresponding points")
    source_mean = source.mean(axis=0)
    target_mean = target.mean(axis=0)
    H = (source - source_mean).T @ (target - target_mean)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, d if d != 0 else 1.0]) @ U.T
    t = target_mean - R @ source_mean
    residual = source @ R.T + t - target
    return RigidTransform2D(
        rotation=R,
        translation_m=t,
        yaw_rad=float(np.arctan2(R[1, 0], R[0, 0])),
        rmse_m=float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))),
    )


def landmark_rmse(
    estimate_xy: Mapping[int, npt.ArrayLike], reference_xy: Mapping[int, npt.ArrayLike]
) -> tuple[float, int]:
    """RMS position error over the landmarks present in both maps, and how many there were.

    Returns ``(nan, 0)`` when no landmark is shared.
    """
    common = sorted(set(estimate_xy) & set(reference_xy))
    if not common:
        return float("nan"), 0
    errors = np.array(
        [
            np.asarray(estimate_xy[k], dtype=float) - np.asarray(reference_xy[k], dtype=float)
            for k in common
        ]
    )
    return float(np.sqrt(np.mean(np.sum(errors**2, axis=1)))), len(common)


def mean_nees(error: FloatArray, covariance: FloatArray) -> float:
    """Mean normalized estimation error squared ``e^T P^-1 e`` over rows of ``error``
    (N, d) with covariances (N, d, d). For a consistent filter it averages d."""
    error = np.asarray(error, dtype=np.float64)
    covariance = np.asarray(covariance, dtype=np.float64)
    if error.ndim != 2 or covariance.shape != (*error.shape, error.shape[1]):
        raise ValueError(
            f"error (N, d) and covariance (N, d, d) expected, got {error.shape}, {covariance.shape}"
        )
    if error.shape[0] == 0:
        return float("nan")
    solved = np.linalg.solve(covariance, error[..., None])[..., 0]
    return float(np.mean(np.sum(error * solved, axis=1)))


def pooled_rmse(errors_m: Sequence[FloatArray]) -> float:
    """RMS of the position-error norms of several trajectories pooled sample by sample
    (a robot with more samples weighs more), e.g. a team's ATE."""
    pieces = [np.asarray(e, dtype=np.float64).ravel() for e in errors_m]
    pooled = np.concatenate(pieces) if pieces else np.zeros(0)
    if pooled.size == 0:
        return float("nan")
    return float(np.sqrt(np.mean(pooled**2)))
