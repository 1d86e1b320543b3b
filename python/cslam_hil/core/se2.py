"""SE(2) geometry from the C++ core (``cpp/include/cslam/se2.h``).

Poses are SE(2) vectors ``(x_m, y_m, psi_rad)``; points are ``(x_m, y_m)``. Functions
accept anything numpy can turn into float64 arrays of the right shape and return new
arrays. ``*_jacobians`` variants also return the Jacobians ``J_out_in`` of the coordinate
maps, as in ``cpp/include/cslam/se2.h``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from cslam_hil import _core

__all__ = [
    "between",
    "between_jacobians",
    "compose",
    "compose_covariance",
    "compose_jacobians",
    "exp",
    "exp_jacobians",
    "inverse",
    "inverse_jacobians",
    "inverse_transform_point",
    "log",
    "log_jacobians",
    "transform_point",
    "transform_point_jacobians",
    "wrap_angle",
]

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike


def _pose(value: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,) as (x_m, y_m, psi_rad), got {arr.shape}")
    return arr


def _poses(value: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    return np.ascontiguousarray(arr)


def _matrix3(value: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3), got {arr.shape}")
    return arr


def _point(value: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (2,):
        raise ValueError(f"{name} must have shape (2,) as (x_m, y_m), got {arr.shape}")
    return arr


def wrap_angle(angle_rad: ArrayLike) -> FloatArray:
    """Wrap angles to (-pi, pi]; works elementwise on arrays of any shape."""
    arr = np.asarray(angle_rad, dtype=np.float64)
    flat = _core.se2_wrap_angles(np.ascontiguousarray(arr.reshape(-1)))
    return np.asarray(flat, dtype=np.float64).reshape(arr.shape)


def compose(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """``a (+) b``. Either argument may be a single pose (3,) or a stack (N, 3)."""
    a_arr = np.asarray(a, dtype=np.float64)
    b_arr = np.asarray(b, dtype=np.float64)
    if a_arr.ndim == 1 and b_arr.ndim == 1:
        return np.asarray(_core.se2_compose(_pose(a_arr, "a"), _pose(b_arr, "b"))[0])
    out = _core.se2_compose_batch(
        _poses(np.atleast_2d(a_arr), "a"), _poses(np.atleast_2d(b_arr), "b")
    )
    return np.asarray(out)


def compose_jacobians(a: ArrayLike, b: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(a (+) b, J_out_a, J_out_b)`` for single poses."""
    out, J_out_a, J_out_b = _core.se2_compose(_pose(a, "a"), _pose(b, "b"))
    return np.asarray(out), np.asarray(J_out_a), np.asarray(J_out_b)


def compose_covariance(
    a: ArrayLike, P_a: ArrayLike, b: ArrayLike, P_b: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """``(a (+) b, J_a P_a J_a^T + J_b P_b J_b^T)`` for independent single poses: the
    composition with its first-order covariance (symmetric), in one call into the core."""
    out, P = _core.se2_compose_covariance(
        _pose(a, "a"), _matrix3(P_a, "P_a"), _pose(b, "b"), _matrix3(P_b, "P_b")
    )
    return np.asarray(out), np.asarray(P)


def inverse(a: ArrayLike) -> FloatArray:
    """``(-) a`` for a single pose."""
    return np.asarray(_core.se2_inverse(_pose(a, "a"))[0])


def inverse_jacobians(a: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``((-) a, J_out_a)``."""
    out, J_out_a = _core.se2_inverse(_pose(a, "a"))
    return np.asarray(out), np.asarray(J_out_a)


def between(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """``(-) a (+) b``: b expressed in frame a. Accepts (3,) or (N, 3) like :func:`compose`."""
    a_arr = np.asarray(a, dtype=np.float64)
    b_arr = np.asarray(b, dtype=np.float64)
    if a_arr.ndim == 1 and b_arr.ndim == 1:
        return np.asarray(_core.se2_between(_pose(a_arr, "a"), _pose(b_arr, "b"))[0])
    out = _core.se2_between_batch(
        _poses(np.atleast_2d(a_arr), "a"), _poses(np.atleast_2d(b_arr), "b")
    )
    return np.asarray(out)


def between_jacobians(a: ArrayLike, b: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``((-) a (+) b, J_out_a, J_out_b)``."""
    out, J_out_a, J_out_b = _core.se2_between(_pose(a, "a"), _pose(b, "b"))
    return np.asarray(out), np.asarray(J_out_a), np.asarray(J_out_b)


def transform_point(a: ArrayLike, point: ArrayLike) -> FloatArray:
    """``a (+) m`` for one point (2,) or many (N, 2)."""
    pts = np.asarray(point, dtype=np.float64)
    if pts.ndim == 1:
        return np.asarray(_core.se2_transform_point(_pose(a, "a"), _point(pts, "point"))[0])
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"point must have shape (2,) or (N, 2), got {pts.shape}")
    return np.asarray(_core.se2_transform_points(_pose(a, "a"), np.ascontiguousarray(pts)))


def transform_point_jacobians(
    a: ArrayLike, point: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(a (+) m, J_out_a (2x3), J_out_m (2x2))``."""
    out, J_out_a, J_out_m = _core.se2_transform_point(_pose(a, "a"), _point(point, "point"))
    return np.asarray(out), np.asarray(J_out_a), np.asarray(J_out_m)


def inverse_transform_point(a: ArrayLike, point: ArrayLike) -> FloatArray:
    """``(-) a (+) p``: a point of a's parent frame expressed in frame a."""
    return np.asarray(_core.se2_inverse_transform_point(_pose(a, "a"), _point(point, "point"))[0])


def exp(tau: ArrayLike) -> FloatArray:
    """Exponential map of se(2) coordinates ``(v_x, v_y, omega)`` to a pose; (3,) or (N, 3)."""
    arr = np.asarray(tau, dtype=np.float64)
    if arr.ndim == 2:
        return np.asarray(_core.se2_exp_batch(_poses(arr, "tau")))
    return np.asarray(_core.se2_exp(_pose(arr, "tau"))[0])


def exp_jacobians(tau: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``(Exp(tau), J_out_tau)``."""
    out, J = _core.se2_exp(_pose(tau, "tau"))
    return np.asarray(out), np.asarray(J)


def log(pose: ArrayLike) -> FloatArray:
    """Logarithmic map of a pose to se(2) coordinates ``(v_x, v_y, omega)``; (3,) or (N, 3)."""
    arr = np.asarray(pose, dtype=np.float64)
    if arr.ndim == 2:
        return np.asarray(_core.se2_log_batch(_poses(arr, "pose")))
    return np.asarray(_core.se2_log(_pose(arr, "pose"))[0])


def log_jacobians(pose: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``(Log(pose), J_out_pose)``."""
    out, J = _core.se2_log(_pose(pose, "pose"))
    return np.asarray(out), np.asarray(J)
