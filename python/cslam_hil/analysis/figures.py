"""The seed paper's figures, drawn with matplotlib (Agg backend, PNG files).

1. ``tracks.png``: every boat's estimated track with 2-sigma covariance ellipses at regular
   intervals, the reference track, estimated features with their ellipses, true features.
2. ``error_xy_<boat>.png``: position error in X and in Y over time with the +-2 sigma bounds,
   fused (CLSF) and single-boat EKF-SLAM on the same axes.
3. ``cov_norm.png``: the norm of each boat's position covariance over time (the saw-tooth at
   each fusion: vertical lines), CLSF against single-boat EKF-SLAM.
4. ``clsf_vs_single.png``: horizontal error magnitude of each boat, CLSF vs single.
5. ``nees.png``: position NEES over time with the chi-square(2) 95 % bounds (truth only).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.patches import Ellipse

from cslam_hil.analysis.scoring import TrackScore
from cslam_hil.analysis.tracks import FloatArray, LogData, TruthData, cov_norm_m2

__all__ = ["write_figures"]

COLORS = ["tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown"]
STYLE = {"clsf": "-", "single": "--"}


def _ellipse(
    ax: Any, xy: FloatArray, P: FloatArray, color: str, n_sigma: float = 2.0, **kw: object
) -> None:
    vals, vecs = np.linalg.eigh(0.5 * (P + P.T))
    vals = np.maximum(vals, 0.0)
    angle = math.degrees(math.atan2(vecs[1, 1], vecs[0, 1]))
    w, h = 2 * n_sigma * math.sqrt(vals[1]), 2 * n_sigma * math.sqrt(vals[0])
    ax.add_patch(
        Ellipse((float(xy[0]), float(xy[1])), w, h, angle=angle, fill=False, edgecolor=color, **kw)
    )


def _rel_s(t_ns: npt.NDArray[np.int64], t0_ns: int) -> FloatArray:
    out: FloatArray = (t_ns - t0_ns).astype(np.float64) * 1e-9
    return out


def _t0(log: LogData) -> int:
    starts = [int(t.t_ns[0]) for t in log.tracks.values() if len(t)]
    starts += [int(g.t_ns[0]) for g in log.gps.values() if len(g.t_ns)]
    return min(starts) if starts else 0


def fig_tracks(
    log: LogData, truth: TruthData | None, path: Path, ellipse_every_s: float = 20.0
) -> None:
    fig, ax = plt.subplots(figsize=(9, 8))
    for i, v in enumerate(log.vehicles()):
        color = COLORS[i % len(COLORS)]
        if truth is not None and v in truth.trajectories:
            _, xy, _ = truth.trajectories[v]
            ax.plot(xy[:, 0], xy[:, 1], color="0.6", lw=0.8, label="reference" if i == 0 else None)
        for label in log.labels(v):
            tr = log.tracks[(v, label)]
            if not len(tr):
                continue
            ax.plot(
                tr.xy_m[:, 0],
                tr.xy_m[:, 1],
                STYLE.get(label, ":"),
                color=color,
                lw=1.2,
                label=f"{v} {label}",
            )
            if label != "single":
                last = -math.inf
                for k in range(len(tr)):
                    t = tr.t_ns[k] * 1e-9
                    if t - last >= ellipse_every_s:
                        last = t
                        _ellipse(ax, tr.xy_m[k], tr.P_xy_m2[k], color, lw=0.8)
    if log.feature_maps:
        fm = log.feature_maps[-1]
        if len(fm.xy_m):
            ax.plot(fm.xy_m[:, 0], fm.xy_m[:, 1], "k+", ms=9, label="estimated features")
            for k in range(len(fm.xy_m)):
                _ellipse(ax, fm.xy_m[k], fm.P_xy_m2[k], "k", lw=0.7)
    if truth is not None and len(truth.features_xy_m):
        corners = [
            truth.features_xy_m[k]
            for k, n in enumerate(truth.feature_names)
            if n.startswith("barge_corner")
        ]
        if len(corners) == 4:
            ax.fill(*np.asarray(corners).T, color="0.85", zorder=0, label="barge")
        ax.plot(
            truth.features_xy_m[:, 0],
            truth.features_xy_m[:, 1],
            "o",
            mfc="none",
            mec="darkorange",
            ms=8,
            label="true features",
        )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("Tracks with 2-sigma covariance ellipses; features")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_error_xy(
    log: LogData, scores: dict[tuple[str, str], TrackScore], vehicle: str, path: Path, t0: int
) -> None:
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for j, (ax, name) in enumerate(zip(axes, ("X (east)", "Y (north)"), strict=True)):
        for label, color in (("clsf", "tab:blue"), ("single", "tab:red")):
            s = scores.get((vehicle, label))
            if s is None:
                continue
            t = _rel_s(s.t_ns, t0)
            tr = log.tracks[(vehicle, label)].window(int(s.t_ns[0]), int(s.t_ns[-1]))
            ax.plot(t, s.error_xy_m[:, j], color=color, lw=0.9, label=f"{label} error")
            if len(tr) == len(t):
                sig = 2.0 * np.sqrt(np.maximum(tr.P_xy_m2[:, j, j], 0.0))
                ax.plot(t, sig, color=color, lw=0.6, ls=":", label=f"{label} ±2σ")
                ax.plot(t, -sig, color=color, lw=0.6, ls=":")
        for tf in log.fusion_times_ns:
            ax.axvline((tf - t0) * 1e-9, color="0.8", lw=0.5)
        ax.set_ylabel(f"error {name} (m)")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, ncol=4)
    axes[0].set_title(f"{vehicle}: position error over time (vertical lines: fusions)")
    axes[1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_cov_norm(log: LogData, path: Path, t0: int) -> None:
    vehicles = log.vehicles()
    fig, axes = plt.subplots(
        len(vehicles), 1, figsize=(10, 2.6 * max(1, len(vehicles))), sharex=True, squeeze=False
    )
    for ax, v in zip(axes[:, 0], vehicles, strict=True):
        for label, color in (("clsf", "tab:blue"), ("single", "tab:red"), ("estimate", "k")):
            tr = log.tracks.get((v, label))
            if tr is None or not len(tr):
                continue
            ax.semilogy(
                _rel_s(tr.t_ns, t0), cov_norm_m2(tr.P_xy_m2), color=color, lw=0.9, label=label
            )
        for tf in log.fusion_times_ns:
            ax.axvline((tf - t0) * 1e-9, color="0.8", lw=0.5)
        ax.set_ylabel(f"{v}\n‖P_xy‖₂ (m²)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0, 0].set_title("Norm of the position covariance (saw-tooth: fusions)")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_clsf_vs_single(
    log: LogData, scores: dict[tuple[str, str], TrackScore], path: Path, t0: int
) -> None:
    vehicles = log.vehicles()
    fig, axes = plt.subplots(
        len(vehicles), 1, figsize=(10, 2.6 * max(1, len(vehicles))), sharex=True, squeeze=False
    )
    for ax, v in zip(axes[:, 0], vehicles, strict=True):
        for label, color in (("clsf", "tab:blue"), ("single", "tab:red"), ("estimate", "k")):
            s = scores.get((v, label))
            if s is None:
                continue
            ax.plot(
                _rel_s(s.t_ns, t0),
                np.hypot(*s.error_xy_m.T),
                color=color,
                lw=0.9,
                label=f"{label} (ATE {s.ate_rmse_m:.2f} m)",
            )
        ax.set_ylabel(f"{v}\n|error| (m)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0, 0].set_title("Same boat, same data: CLSF vs single-boat EKF-SLAM")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_nees(scores: dict[tuple[str, str], TrackScore], path: Path, t0: int) -> None:
    fig, ax = plt.subplots(figsize=(10, 4))
    any_line = False
    for i, ((v, label), s) in enumerate(sorted(scores.items())):
        if s.nees is None:
            continue
        any_line = True
        ax.semilogy(
            _rel_s(s.t_ns, t0),
            np.maximum(s.nees, 1e-4),
            STYLE.get(label, ":"),
            color=COLORS[i // 2 % len(COLORS)],
            lw=0.7,
            label=f"{v} {label}",
        )
    ax.axhline(7.378, color="k", lw=0.8, ls="--", label="χ²(2) 95 % bounds")
    ax.axhline(0.0506, color="k", lw=0.8, ls="--")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position NEES")
    ax.set_title("Consistency: NEES of the position against ground truth")
    ax.grid(True, alpha=0.3)
    if any_line:
        ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_figures(
    log: LogData, truth: TruthData | None, scores: dict[tuple[str, str], TrackScore], out: Path
) -> list[Path]:
    """Draw every figure into ``out``; returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = _t0(log)
    files = [out / "tracks.png"]
    fig_tracks(log, truth, files[-1])
    for v in log.vehicles():
        if any((v, lbl) in scores for lbl in log.labels(v)):
            files.append(out / f"error_xy_{v}.png")
            fig_error_xy(log, scores, v, files[-1], t0)
    files.append(out / "cov_norm.png")
    fig_cov_norm(log, files[-1], t0)
    if scores:
        files.append(out / "clsf_vs_single.png")
        fig_clsf_vs_single(log, scores, files[-1], t0)
        if any(s.nees is not None for s in scores.values()):
            files.append(out / "nees.png")
            fig_nees(scores, files[-1], t0)
    return files
