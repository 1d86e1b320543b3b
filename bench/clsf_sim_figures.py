"""Figures of the two-boat CLSF simulation (the seed paper's plots), written as PNG files.

    .venv/bin/python bench/clsf_sim_figures.py OUT_DIR [--seed N]

draws with matplotlib (a dependency of the package: the demo's report uses it too). Writes
``clsf_tracks.png`` (true and estimated tracks with 3-sigma position ellipses every 20 s,
features and the fused map), ``clsf_x_error.png`` (boat 1's x error with its +-2 sigma
envelope, CLSF and single-vehicle EKF-SLAM) and ``clsf_cov_norm.png`` (each boat's position
covariance norm over time: the saw-tooth under CLSF, against boat 1 alone).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cslam_hil.sim.two_boat_clsf import TwoBoatOptions, position_norm, run_two_boats


def _ellipse(mean: np.ndarray, cov: np.ndarray, k: float = 3.0) -> np.ndarray:
    w, v = np.linalg.eigh(cov[:2, :2])
    a = np.linspace(0, 2 * np.pi, 60)
    circle = np.stack((np.cos(a), np.sin(a)))
    return np.asarray(mean[:2, None] + k * v @ (np.sqrt(np.maximum(w, 0))[:, None] * circle))


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    run = run_two_boats(TwoBoatOptions(seed=args.seed))
    colours = {1: "tab:blue", 2: "tab:orange"}

    fig, ax = plt.subplots(figsize=(9, 6))
    ax.plot(*run.features_truth.T, "k+", label="features (truth)")
    ax.plot(*run.global_features.T, "gx", label="global map (CLSF)")
    every = 20
    for v in (1, 2):
        ax.plot(*run.truth[v][:, :2].T, "-", color=colours[v], lw=0.8, label=f"boat {v} truth")
        ax.plot(*run.clsf_pose[v][:, :2].T, "--", color=colours[v], lw=0.8, label=f"boat {v} CLSF")
        for k in range(0, run.t_s.size, every):
            ax.plot(*_ellipse(run.clsf_pose[v][k], run.clsf_cov[v][k]), color=colours[v], lw=0.5)
    ax.plot(*run.single_pose[:, :2].T, ":", color="tab:red", lw=0.8, label="boat 1 alone")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(
        f"Two boats, CLSF fusion every {TwoBoatOptions().fuse_every_s:.0f} s (3-sigma ellipses)"
    )
    fig.savefig(args.out_dir / "clsf_tracks.png", dpi=130)

    fig, ax = plt.subplots(figsize=(9, 4))
    for name, pose, cov, colour in (
        ("CLSF", run.clsf_pose[1], run.clsf_cov[1], "tab:blue"),
        ("single vehicle", run.single_pose, run.single_cov, "tab:red"),
    ):
        err = pose[:, 0] - run.truth[1][:, 0]
        sd = np.sqrt(cov[:, 0, 0])
        ax.plot(run.t_s, err, color=colour, lw=0.8, label=f"{name} x error")
        ax.plot(run.t_s, 2 * sd, color=colour, lw=0.5, ls="--")
        ax.plot(run.t_s, -2 * sd, color=colour, lw=0.5, ls="--", label=f"{name} +-2 sigma")
    for f in run.fusions:
        ax.axvline(f.t_s, color="grey", lw=0.3)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("boat 1 x error [m]")
    ax.legend(fontsize=7)
    fig.savefig(args.out_dir / "clsf_x_error.png", dpi=130)

    fig, ax = plt.subplots(figsize=(9, 4))
    for v in (1, 2):
        ax.plot(run.t_s, position_norm(run.clsf_cov[v]), color=colours[v], label=f"boat {v} CLSF")
    ax.plot(run.t_s, position_norm(run.single_cov), color="tab:red", label="boat 1 alone")
    for f in run.fusions:
        ax.axvline(f.t_s, color="grey", lw=0.3)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("position covariance norm [m^2]")
    ax.legend(fontsize=7)
    fig.savefig(args.out_dir / "clsf_cov_norm.png", dpi=130)
    print(f"wrote {args.out_dir}/clsf_tracks.png, clsf_x_error.png, clsf_cov_norm.png")


if __name__ == "__main__":
    main()
