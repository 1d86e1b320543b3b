"""The diagnostics of ``eval mrclam --figures DIR``: per robot, its position error against
its own 3-sigma bound and the windowed NIS against its 95 % bounds (matplotlib, Agg, PNG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from cslam_hil.eval.mrclam import Diagnosis

__all__ = ["write_diagnosis_figures"]


def write_diagnosis_figures(diagnoses: dict[str, Diagnosis], out: Path, title: str) -> list[Path]:
    """One PNG per robot that has a covariance or an update log; returns the files."""
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for robot, d in sorted(diagnoses.items()):
        if d.consistency is None and d.nis is None:
            continue
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        c = d.consistency
        if c is not None:
            t = (c.t_ns - d.t0_ns) * 1e-9
            top.semilogy(t, np.sqrt(c.mahalanobis_sq), lw=0.6, label="position error / own sigma")
            top.axhline(
                np.sqrt(c.bound), color="r", lw=1.0, label="3 sigma (chi-square 2, 99.73 %)"
            )
            if c.first_sustained_beyond_ns is not None:
                top.axvline(
                    (c.first_sustained_beyond_ns - d.t0_ns) * 1e-9,
                    color="k",
                    ls="--",
                    lw=0.8,
                    label="first beyond for 5 s",
                )
            top.set_ylabel("Mahalanobis distance")
            top.set_title(
                f"{title}: robot {robot}, {100 * c.share_within:.0f} % of samples within 3 sigma"
            )
            top.legend(loc="lower right", fontsize=8, framealpha=0.7)
        n = d.nis
        if n is not None and n.start_ns.size:
            t = (n.start_ns - d.t0_ns) * 1e-9
            bottom.step(t, n.mean_nis, where="post", label="mean NIS of accepted updates")
            bottom.fill_between(
                t, n.lower, n.upper, step="post", alpha=0.25, color="g", label="95 % bounds"
            )
            twin = bottom.twinx()
            twin.step(t, n.gated_share, where="post", color="0.5", lw=0.8)
            twin.set_ylabel("share gated", color="0.5")
            twin.set_ylim(0.0, 1.0)
            bottom.set_ylabel("NIS (window mean)")
            bottom.legend(loc="upper right", fontsize=8, framealpha=0.7)
        bottom.set_xlabel("time since the robot's start [s]")
        fig.tight_layout()
        path = out / f"robot{robot}_consistency.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)
    return files
