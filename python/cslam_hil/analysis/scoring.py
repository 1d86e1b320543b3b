"""Trajectory scores: ATE, RPE, NEES and covariance norms of a track against a reference.

ATE is the RMS of the horizontal position error at the estimate's times, with the
reference interpolated there, in the common ENU frame (no alignment: the estimate and GPS
share the frame fixed by the geodetic origin, and aligning would hide a drift of the whole
map). ``ate_aligned_rmse_m`` also gives the RMS after the best 2D rigid alignment
(rotation + translation, Umeyama/Kabsch without scale), what evo reports as APE with
``--align``. RPE compares relative displacements over a fixed travelled distance.
NEES is the squared position error weighted by the estimate's own 2x2 covariance; for a
consistent filter its mean is 2 (the 95 % band over time comes from the chi-square law).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cslam_hil.analysis.tracks import FloatArray, Track, TruthData, cov_norm_m2

__all__ = ["TrackScore", "align_2d", "score_track"]


@dataclass(frozen=True)
class TrackScore:
    samples: int
    ate_rmse_m: float
    ate_aligned_rmse_m: float
    max_error_m: float
    mean_error_x_m: float
    mean_error_y_m: float
    rpe_rmse_m: float | None  # per ``rpe_distance_m`` travelled
    rpe_distance_m: float
    mean_cov_norm_m2: float
    final_cov_norm_m2: float
    mean_nees: float | None  # None when the reference has its own error (GPS)
    nees_in_95_fraction: float | None
    t_ns: npt.NDArray[np.int64]
    error_xy_m: FloatArray  # (N, 2) estimate minus reference
    nees: FloatArray | None


def align_2d(src: FloatArray, dst: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rotation R (2x2) and translation t minimizing sum |R src + t - dst|^2 (Kabsch)."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    H = (src - ms).T @ (dst - md)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, float(np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0)])
    R = Vt.T @ D @ U.T
    return R, md - R @ ms


def _rpe(track: Track, ref_xy: FloatArray, distance_m: float) -> float | None:
    """RMS of |(est_j - est_i) - (ref_j - ref_i)| over pairs ``distance_m`` apart (ref path)."""
    steps = np.hypot(*np.diff(ref_xy, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    if arc[-1] < distance_m:
        return None
    j = np.searchsorted(arc, arc + distance_m)
    ok = j < len(arc)
    i = np.nonzero(ok)[0]
    j = j[ok]
    d_est = track.xy_m[j] - track.xy_m[i]
    d_ref = ref_xy[j] - ref_xy[i]
    err = np.hypot(*(d_est - d_ref).T)
    return float(np.sqrt(np.mean(err**2)))


def score_track(
    track: Track,
    truth: TruthData,
    *,
    start_ns: int | None = None,
    rpe_distance_m: float = 10.0,
    with_nees: bool = True,
) -> TrackScore | None:
    """Score ``track`` against ``truth`` from ``start_ns`` on; None when nothing overlaps."""
    if track.vehicle not in truth.trajectories:
        return None
    tr = track.window(start_ns)
    if len(tr) == 0:
        return None
    ref, inside = truth.position_at(tr.vehicle, tr.t_ns)
    if not np.any(inside):
        return None
    tr = Track(
        tr.vehicle,
        tr.label,
        tr.t_ns[inside],
        tr.xy_m[inside],
        tr.yaw_rad[inside],
        tr.P_xy_m2[inside],
    )
    ref = ref[inside]
    err = tr.xy_m - ref
    dist = np.hypot(err[:, 0], err[:, 1])
    if len(tr) >= 3:
        R, t = align_2d(tr.xy_m, ref)
        aligned = tr.xy_m @ R.T + t
        ate_aligned = float(np.sqrt(np.mean(np.sum((aligned - ref) ** 2, axis=1))))
    else:
        ate_aligned = float(np.sqrt(np.mean(dist**2)))
    norms = cov_norm_m2(tr.P_xy_m2)
    nees = None
    frac = None
    if with_nees:
        P = tr.P_xy_m2 + 1e-12 * np.eye(2)
        det = P[:, 0, 0] * P[:, 1, 1] - P[:, 0, 1] * P[:, 1, 0]
        ok = det > 0
        inv = np.empty_like(P)
        inv[:, 0, 0] = P[:, 1, 1]
        inv[:, 1, 1] = P[:, 0, 0]
        inv[:, 0, 1] = -P[:, 0, 1]
        inv[:, 1, 0] = -P[:, 1, 0]
        inv /= np.where(ok, det, 1.0)[:, None, None]
        nees = np.einsum("ni,nij,nj->n", err, inv, err)
        nees[~ok] = np.nan
        # 95 % two-sided chi-square(2) bounds for one sample: [0.0506, 7.378].
        finite = nees[np.isfinite(nees)]
        frac = float(np.mean((finite >= 0.0506) & (finite <= 7.378))) if finite.size else None
    return TrackScore(
        samples=len(tr),
        ate_rmse_m=float(np.sqrt(np.mean(dist**2))),
        ate_aligned_rmse_m=ate_aligned,
        max_error_m=float(np.max(dist)),
        mean_error_x_m=float(np.mean(err[:, 0])),
        mean_error_y_m=float(np.mean(err[:, 1])),
        rpe_rmse_m=_rpe(tr, ref, rpe_distance_m),
        rpe_distance_m=rpe_distance_m,
        mean_cov_norm_m2=float(np.mean(norms)),
        final_cov_norm_m2=float(norms[-1]),
        mean_nees=(
            float(np.nanmean(nees)) if nees is not None and np.any(np.isfinite(nees)) else None
        ),
        nees_in_95_fraction=frac,
        t_ns=tr.t_ns,
        error_xy_m=err,
        nees=nees,
    )
