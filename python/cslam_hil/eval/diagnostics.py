"""Consistency diagnostics of an estimator run against ground truth: where a filter stops
believing its own covariance, and which measurements it accepted or refused.

Three views, all pure computation over arrays a mode already produces:

* **Error against its own covariance.** The squared Mahalanobis distance of the position
  error, ``d^2 = e_xy^T P_xy^-1 e_xy``, against the chi-square(2) quantile of the 3-sigma
  probability (0.9973, so 11.83). A consistent filter is beyond it 0.27 % of the time;
  a diverging one stays beyond it. Reported: the share of samples within, the first time
  beyond, and the first time beyond for ``SUSTAINED_S`` in a row (a single Vicon glitch
  crosses the bound; a lost filter stays across it).
* **NIS over time.** The mean NIS of the accepted updates in windows of ``NIS_WINDOW_S``,
  against the two-sided 95 % bounds of the mean of that many chi-square(dof) samples.
  Gated updates are left out of the mean (their NIS is above the gate by construction);
  their share per window is reported beside it, since a filter that refuses true
  sightings shows up as a low accepted NIS and a high gated share.
* **Updates per landmark.** Accepted and refused counts by subject, which show a misread
  barcode (one landmark refused from every robot) or a poorly observed feature.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from cslam_hil.core.ekf import chi_square_quantile
from cslam_hil.eval.types import UpdateLog

__all__ = [
    "NIS_WINDOW_S",
    "SUSTAINED_S",
    "THREE_SIGMA_PROBABILITY",
    "Consistency",
    "NisWindows",
    "consistency",
    "nis_windows",
    "updates_by_subject",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

THREE_SIGMA_PROBABILITY = 0.9973
SUSTAINED_S = 5.0
NIS_WINDOW_S = 30.0


@dataclass(frozen=True)
class Consistency:
    t_ns: IntArray
    mahalanobis_sq: FloatArray  # NaN where the covariance is not positive definite
    bound: float
    share_within: float
    first_beyond_ns: int | None
    first_sustained_beyond_ns: int | None

    def summary(self, t0_ns: int) -> dict[str, Any]:
        def rel(t: int | None) -> float | None:
            return None if t is None else (t - t0_ns) * 1e-9

        return {
            "share_within_3_sigma": self.share_within,
            "first_beyond_3_sigma_s": rel(self.first_beyond_ns),
            "first_sustained_beyond_3_sigma_s": rel(self.first_sustained_beyond_ns),
        }


def consistency(
    t_ns: IntArray,
    error_xy_m: FloatArray,
    covariance_xy: FloatArray,
    sustained_s: float = SUSTAINED_S,
) -> Consistency:
    """The position error ``error_xy_m`` (N, 2) at ``t_ns`` against ``covariance_xy``
    (N, 2, 2), the estimator's own position covariance at the same samples."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    e = np.asarray(error_xy_m, dtype=np.float64)
    p = np.asarray(covariance_xy, dtype=np.float64)
    if e.shape != (t_ns.shape[0], 2) or p.shape != (t_ns.shape[0], 2, 2):
        raise ValueError(
            f"t (N,), error (N, 2), covariance (N, 2, 2) expected, got "
            f"{t_ns.shape}, {e.shape}, {p.shape}"
        )
    bound = chi_square_quantile(THREE_SIGMA_PROBABILITY, 2)
    det = p[:, 0, 0] * p[:, 1, 1] - p[:, 0, 1] * p[:, 1, 0]
    definite = (det > 0.0) & (p[:, 0, 0] > 0.0)
    d2 = np.full(t_ns.shape[0], np.nan)
    if np.any(definite):
        pd, ed, dd = p[definite], e[definite], det[definite]
        # The 2x2 inverse written out: one pass, no per-sample solve.
        d2[definite] = (
            pd[:, 1, 1] * ed[:, 0] ** 2
            - (pd[:, 0, 1] + pd[:, 1, 0]) * ed[:, 0] * ed[:, 1]
            + pd[:, 0, 0] * ed[:, 1] ** 2
        ) / dd
    judged = np.isfinite(d2)
    beyond = judged & (d2 > bound)
    share = float(1.0 - beyond.sum() / judged.sum()) if judged.any() else float("nan")
    first = int(t_ns[np.argmax(beyond)]) if beyond.any() else None
    return Consistency(
        t_ns=t_ns,
        mahalanobis_sq=d2,
        bound=bound,
        share_within=share,
        first_beyond_ns=first,
        first_sustained_beyond_ns=_first_run(t_ns[judged], beyond[judged], sustained_s),
    )


def _first_run(t_ns: IntArray, flag: BoolArray, min_s: float) -> int | None:
    """Start of the first stretch where ``flag`` holds at every sample for ``min_s``."""
    if not flag.any():
        return None
    edges = np.diff(np.concatenate(([0], flag.astype(np.int8), [0])))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1  # last flagged index of each run
    long_enough = (t_ns[ends] - t_ns[starts]) >= int(min_s * 1e9)
    return int(t_ns[starts[np.argmax(long_enough)]]) if long_enough.any() else None


@dataclass(frozen=True)
class NisWindows:
    start_ns: IntArray
    mean_nis: FloatArray  # NaN for a window without an accepted update
    accepted: IntArray
    gated_share: FloatArray
    lower: FloatArray
    upper: FloatArray

    def summary(self) -> dict[str, Any]:
        judged = np.isfinite(self.mean_nis)
        n = int(judged.sum())
        above = int(np.sum(self.mean_nis[judged] > self.upper[judged]))
        below = int(np.sum(self.mean_nis[judged] < self.lower[judged]))
        return {
            "nis_windows": n,
            "nis_windows_above_bound": above,
            "nis_windows_below_bound": below,
            "nis_window_s": NIS_WINDOW_S,
        }


def nis_windows(updates: UpdateLog, t0_ns: int, window_s: float = NIS_WINDOW_S) -> NisWindows:
    """Mean accepted NIS per window of ``window_s`` from ``t0_ns``, with the 95 % bounds
    of the mean of that many chi-square(dof) samples (the sum of n is chi-square(n dof))."""
    width = int(window_s * 1e9)
    t = np.asarray(updates.t_ns, dtype=np.int64)
    formed = np.isfinite(updates.nis)
    if t.size == 0:
        empty_i = np.zeros(0, dtype=np.int64)
        empty_f = np.zeros(0)
        return NisWindows(empty_i, empty_f, empty_i, empty_f, empty_f, empty_f)
    index = (t - t0_ns) // width
    count = int(index.max()) + 1 if index.size else 0
    index = np.clip(index, 0, None)
    acc = updates.accepted & formed
    n_acc = np.bincount(index[acc], minlength=count).astype(np.int64)
    sum_acc = np.bincount(index[acc], weights=updates.nis[acc], minlength=count)
    n_gated = np.bincount(index[formed & ~updates.accepted], minlength=count)
    n_formed = np.bincount(index[formed], minlength=count)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n_acc > 0, sum_acc / np.maximum(n_acc, 1), np.nan)
        gated_share = np.where(n_formed > 0, n_gated / np.maximum(n_formed, 1), np.nan)
    lower = np.full(count, np.nan)
    upper = np.full(count, np.nan)
    for k in np.flatnonzero(n_acc > 0):
        dof = int(n_acc[k]) * updates.dof
        lower[k] = chi_square_quantile(0.025, dof) / n_acc[k]
        upper[k] = chi_square_quantile(0.975, dof) / n_acc[k]
    return NisWindows(
        start_ns=t0_ns + np.arange(count, dtype=np.int64) * width,
        mean_nis=mean,
        accepted=n_acc,
        gated_share=gated_share,
        lower=lower,
        upper=upper,
    )


def updates_by_subject(updates: UpdateLog) -> dict[str, Mapping[str, int]]:
    """Accepted and refused updates per associated subject (as strings, for JSON)."""
    out: dict[str, Mapping[str, int]] = {}
    for subject in np.unique(updates.subject):
        mine = updates.subject == subject
        out[str(int(subject))] = {
            "accepted": int(np.sum(updates.accepted[mine])),
            "rejected": int(np.sum(~updates.accepted[mine])),
        }
    return out
