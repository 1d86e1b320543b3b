"""Standard exchange formats from a log: TUM trajectories (for evo) and g2o pose graphs.

TUM: one line per pose, ``timestamp tx ty tz qx qy qz qw`` (seconds, metres, unit
quaternion of the yaw about z), the format evo's ``evo_ape tum`` reads. ``read_tum`` reads
such a file back as planar poses (the yaw of each quaternion).

g2o: the track as a pose graph: keyframes every ``keyframe_distance_m`` travelled (or
``keyframe_period_s``), ``VERTEX_SE2 id x y theta`` and odometry edges
``EDGE_SE2 i j dx dy dtheta I11 I12 I13 I22 I23 I33`` between consecutive keyframes (the
relative pose in frame i, and the upper triangle of its information matrix, row by row).
A log holds marginal covariances only, not the cross-covariance of consecutive poses, so the
edge information comes from a stated odometry noise model: sigma grows with the distance
(``odom_sigma_per_m``) and the time between the keyframes.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cslam_hil.analysis.tracks import Track

FloatArray = npt.NDArray[np.float64]

__all__ = ["read_number_table", "read_tum", "write_g2o", "write_tum", "write_tum_poses"]


def write_tum(track: Track, path: Path) -> int:
    return write_tum_poses(path, track.t_ns / 1e9, np.column_stack([track.xy_m, track.yaw_rad]))


def write_tum_poses(path: Path, t_s: npt.ArrayLike, poses: npt.ArrayLike) -> int:
    """Planar poses ``(N, 3)`` rows ``(x_m, y_m, yaw_rad)`` at times ``t_s`` as a TUM file."""
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if t.shape[0] != p.shape[0]:
        raise ValueError(f"{t.shape[0]} times for {p.shape[0]} poses")
    lines = []
    for ti, (x, y, yaw) in zip(t.tolist(), p.tolist(), strict=True):
        qz, qw = math.sin(0.5 * yaw), math.cos(0.5 * yaw)
        lines.append(f"{ti:.9f} {x:.6f} {y:.6f} 0.0 0.0 0.0 {qz:.9f} {qw:.9f}")
    path.write_text("\n".join(lines) + ("\n" if lines else ""))
    return len(lines)


def read_number_table(path: str | Path, fields: int, layout: str) -> FloatArray:
    """A text file of ``fields`` finite numbers a line as ``(N, fields)``. Blank lines and
    ``#`` comments are skipped; anything else malformed is a ValueError naming the line
    (``layout`` names the fields in the message)."""
    rows: list[list[float]] = []
    for line_no, line in enumerate(Path(path).read_text().splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        parts = text.split()
        if len(parts) != fields:
            raise ValueError(
                f"{path}:{line_no}: expected {fields} fields ({layout}), got {len(parts)}"
            )
        try:
            row = [float(v) for v in parts]
        except ValueError:
            raise ValueError(f"{path}:{line_no}: a field is not a number") from None
        if not all(math.isfinite(v) for v in row):
            raise ValueError(f"{path}:{line_no}: a field is not finite")
        rows.append(row)
    return np.asarray(rows, dtype=np.float64).reshape(-1, fields)


def read_tum(path: str | Path) -> tuple[FloatArray, FloatArray]:
    """A TUM trajectory as times ``(N,)`` and planar poses ``(N, 3)`` (x, y, yaw of the
    quaternion), as :func:`read_number_table` reads it; a zero quaternion is a ValueError."""
    a = read_number_table(path, 8, "t x y z qx qy qz qw")
    qx, qy, qz, qw = a[:, 4], a[:, 5], a[:, 6], a[:, 7]
    zero = (qx == 0) & (qy == 0) & (qz == 0) & (qw == 0)
    if zero.any():
        raise ValueError(f"{path}: zero quaternion in data row {int(np.argmax(zero)) + 1}")
    # Yaw of the rotation (z-y-x Euler angles); both terms scale with |q|^2, which cancels.
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz)
    return a[:, 0].copy(), np.column_stack([a[:, 1], a[:, 2], yaw])


def _keyframes(track: Track, distance_m: float, period_s: float) -> list[int]:
    keep = [0] if len(track) else []
    for k in range(1, len(track)):
        i = keep[-1]
        d = float(np.hypot(*(track.xy_m[k] - track.xy_m[i])))
        dyaw = abs(math.remainder(float(track.yaw_rad[k] - track.yaw_rad[i]), math.tau))
        dt = (int(track.t_ns[k]) - int(track.t_ns[i])) * 1e-9
        if d >= distance_m or dyaw >= math.radians(15) or dt >= period_s:
            keep.append(k)
    return keep


def write_g2o(
    track: Track,
    path: Path,
    *,
    keyframe_distance_m: float = 1.0,
    keyframe_period_s: float = 5.0,
    odom_sigma_per_m: float = 0.02,
    yaw_sigma_per_s_rad: float = 0.002,
) -> tuple[int, int]:
    """Write the track as a g2o SE(2) pose graph; returns (vertices, edges)."""
    keys = _keyframes(track, keyframe_distance_m, keyframe_period_s)
    lines = []
    for n, k in enumerate(keys):
        x, y = track.xy_m[k]
        lines.append(f"VERTEX_SE2 {n} {x:.6f} {y:.6f} {float(track.yaw_rad[k]):.9f}")
    edges = 0
    for n in range(1, len(keys)):
        i, j = keys[n - 1], keys[n]
        c, s = math.cos(track.yaw_rad[i]), math.sin(track.yaw_rad[i])
        dxw, dyw = track.xy_m[j] - track.xy_m[i]
        dx, dy = c * dxw + s * dyw, -s * dxw + c * dyw
        dth = math.remainder(float(track.yaw_rad[j] - track.yaw_rad[i]), math.tau)
        dist = math.hypot(dx, dy)
        dt = (int(track.t_ns[j]) - int(track.t_ns[i])) * 1e-9
        sig_xy = max(odom_sigma_per_m * dist, 1e-3)
        sig_th = max(yaw_sigma_per_s_rad * dt, 1e-4)
        ixx = 1.0 / sig_xy**2
        ith = 1.0 / sig_th**2
        lines.append(
            f"EDGE_SE2 {n - 1} {n} {dx:.6f} {dy:.6f} {dth:.9f} {ixx:.6g} 0 0 {ixx:.6g} 0 {ith:.6g}"
        )
        edges += 1
    lines.append("FIX 0")
    path.write_text("\n".join(lines) + "\n")
    return len(keys), edges
