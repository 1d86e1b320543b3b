"""Dead reckoning of a unicycle from speed and turn-rate samples, with the covariance the
noise model implies. No filter involved: the baseline every estimator must beat."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from cslam_hil.eval.types import NoiseParameters

__all__ = ["integrate_unicycle", "propagate_unicycle_covariance", "segment_covariances"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def _steps(start_t_ns: int, t_ns: IntArray, end_t_ns: int) -> tuple[IntArray, FloatArray, IntArray]:
    """Step boundaries from ``start_t_ns`` to ``end_t_ns`` at every sample time in between,
    the duration of each step and the index of the sample that holds during it (the last
    one at or before the step's start)."""
    inside = (t_ns > start_t_ns) & (t_ns < end_t_ns)
    bounds = np.concatenate(([start_t_ns], t_ns[inside], [end_t_ns])).astype(np.int64)
    bounds = np.unique(bounds)
    holding = np.searchsorted(t_ns, bounds[:-1], side="right") - 1
    dt_s = np.diff(bounds).astype(np.float64) * 1e-9
    return bounds, dt_s, holding


def integrate_unicycle(
    start_t_ns: int,
    start_pose: npt.ArrayLike,
    t_ns: IntArray,
    v_mps: FloatArray,
    omega_radps: FloatArray,
    end_t_ns: int | None = None,
) -> tuple[IntArray, FloatArray]:
    """Poses at ``start_t_ns`` and at every sample time after it up to ``end_t_ns`` (the
    last sample when ``None``), integrating each sample exactly (a circular arc) until the
    next one: ``x' = v cos psi, y' = v sin psi, psi' = omega``, zero-order hold.

    Before the first sample the robot is taken to be at rest.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    v = np.asarray(v_mps, dtype=np.float64)
    w = np.asarray(omega_radps, dtype=np.float64)
    if not (t_ns.shape == v.shape == w.shape):
        raise ValueError("t_ns, v_mps and omega_radps must have the same length")
    end = int(t_ns[-1]) if end_t_ns is None else int(end_t_ns)
    bounds, dt, holding = _steps(int(start_t_ns), t_ns, end)
    at_rest = holding < 0
    vk = np.where(at_rest, 0.0, v[np.maximum(holding, 0)])
    wk = np.where(at_rest, 0.0, w[np.maximum(holding, 0)])
    pose0 = np.asarray(start_pose, dtype=np.float64)
    dpsi = wk * dt
    psi = pose0[2] + np.concatenate(([0.0], np.cumsum(dpsi)))
    # Arc chord: v dt sinc(dpsi/2) along the mid-step heading (exact for constant v, omega).
    chord = vk * dt * np.sinc(dpsi / (2.0 * np.pi))
    mid = psi[:-1] + 0.5 * dpsi
    x = pose0[0] + np.concatenate(([0.0], np.cumsum(chord * np.cos(mid))))
    y = pose0[1] + np.concatenate(([0.0], np.cumsum(chord * np.sin(mid))))
    poses = np.column_stack((x, y, np.pi - np.mod(np.pi - psi, 2.0 * np.pi)))
    return bounds, poses


def propagate_unicycle_covariance(
    t_ns: IntArray, pose: FloatArray, noise: NoiseParameters
) -> FloatArray:
    """Covariance of dead-reckoned ``pose`` (N, 3) at ``t_ns``, starting from zero, with the
    inputs' white noise: ``P+ = F P F^T + Q_j``, ``Q_j = G diag(s_v^2, s_lat^2, s_r^2) G^T / dt``
    per step, ``F`` and ``G`` the first-order Jacobians of the step.

    The step Jacobians ``F = [[1, 0, -dy], [0, 1, dx], [0, 0, 1]]`` compose by adding
    their lever arms, so ``P_k = sum_j Phi_kj Q_j Phi_kj^T`` with
    ``Phi_kj = [[1, 0, -(y_k - y_j)], [0, 1, x_k - x_j], [0, 0, 1]]``: expanding the
    products leaves cumulative sums, which is exact and vectorized.
    """
    n = np.asarray(pose).shape[0]
    return segment_covariances(t_ns, pose, noise, np.zeros(n, dtype=np.int64), np.arange(n))


def segment_covariances(
    t_ns: IntArray,
    pose: FloatArray,
    noise: NoiseParameters,
    start: IntArray,
    end: IntArray,
) -> FloatArray:
    """Covariance (map frame) of dead-reckoned ``pose[end[i]]`` given ``pose[start[i]]``
    exactly, for each pair: the steps from ``start[i]`` to ``end[i]`` only, with the lever
    arms of :func:`propagate_unicycle_covariance` (whose sums it differences), so the
    covariance of every odometry segment of a trajectory comes from one pass."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    pose = np.asarray(pose, dtype=np.float64)
    s_idx = np.asarray(start, dtype=np.int64)
    e_idx = np.asarray(end, dtype=np.int64)
    if s_idx.shape != e_idx.shape or np.any(s_idx > e_idx):
        raise ValueError("start and end must pair up with start <= end")
    dt = np.diff(t_ns).astype(np.float64) * 1e-9
    c = np.cos(pose[:-1, 2])
    s = np.sin(pose[:-1, 2])
    qv = noise.velocity_noise_density_mps_rthz**2
    ql = noise.lateral_velocity_noise_density_mps_rthz**2
    qr = noise.yaw_rate_noise_density_radps_rthz**2
    # Q_j enters at pose j + 1; its heading part reaches position through the lever arm
    # from pose j + 1 to pose k. Relative coordinates keep the cancellation small.
    x = pose[1:, 0] - pose[0, 0]
    y = pose[1:, 1] - pose[0, 1]
    q00 = dt * (qv * c * c + ql * s * s)
    q01 = dt * (qv - ql) * c * s
    q11 = dt * (qv * s * s + ql * c * c)
    q22 = dt * qr

    def cum(values: FloatArray) -> FloatArray:
        total = np.concatenate(([0.0], np.cumsum(values)))
        return np.asarray(total[e_idx] - total[s_idx])

    S00, S01, S11, S22 = cum(q00), cum(q01), cum(q11), cum(q22)
    Sx, Sy = cum(q22 * x), cum(q22 * y)
    Sxx, Syy, Sxy = cum(q22 * x * x), cum(q22 * y * y), cum(q22 * x * y)
    xk = np.concatenate(([0.0], x))[e_idx]
    yk = np.concatenate(([0.0], y))[e_idx]
    out = np.empty((e_idx.shape[0], 3, 3))
    out[:, 0, 0] = S00 + yk * yk * S22 - 2.0 * yk * Sy + Syy
    out[:, 1, 1] = S11 + xk * xk * S22 - 2.0 * xk * Sx + Sxx
    out[:, 0, 1] = out[:, 1, 0] = S01 - (xk * yk * S22 - yk * Sx - xk * Sy + Sxy)
    out[:, 0, 2] = out[:, 2, 0] = -(yk * S22 - Sy)
    out[:, 1, 2] = out[:, 2, 1] = xk * S22 - Sx
    out[:, 2, 2] = S22
    return out
