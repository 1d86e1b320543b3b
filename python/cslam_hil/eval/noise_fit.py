"""Estimate an MRCLAM noise model from the data against Vicon ground truth.

Method (``python -m cslam_hil.eval.noise_fit DIR [DIR ...]`` prints the figures):

* **Odometry.** The track is cut into windows of ``window_s`` seconds. For each window the
  ground-truth motion (forward, lateral, heading increments in the body frame at the
  window's start) is compared with the motion the commanded v/omega integrate to over the
  same window. A white input noise of density ``s`` gives increments of variance
  ``s^2 T``, so ``s = robust_sd(residual) / sqrt(T)``. Robust SDs (1.4826 MAD) keep Vicon
  glitches and collisions from inflating the model. Windows where the robot neither moves
  nor is commanded to are left out (they hold no information about the noise but would
  shrink it). The spread is the SD of the inliers, the residuals within ``outlier_sds``
  (5) robust SDs (1.4826 MAD) of the median: the filter's Gaussian has to cover the bulk
  of the errors, heavy shoulders included, while gross errors are left for its NIS gate (a
  MAD alone models only the core and makes the filter overconfident; a plain SD lets a
  handful of collisions and Vicon glitches set the noise).
* **Odometry bias.** The same windows give the scale and delay of the commands: the delay
  ``d`` minimizing the residual of ``scale * commanded(t - d)`` over a grid, and the
  least-squares scale at that delay, for speed and turn rate separately.
* **Range-bearing.** Each landmark sighting is predicted from the ground-truth pose at its
  time and the surveyed landmark position; the same inlier SD gives the measurement noise,
  and the share of sightings outside the inliers in range or bearing the outlier rate.

Pure computation over a loaded ``MrclamDataset``; printing happens only in ``main``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from cslam_hil.analysis.metrics import interpolate_poses, wrap_angle
from cslam_hil.datasets.mrclam import MrclamDataset, RobotLog, load_mrclam
from cslam_hil.eval.types import NoiseParameters
from cslam_hil.eval.unicycle import integrate_unicycle

__all__ = ["NoiseFit", "fit_noise", "main"]

FloatArray = npt.NDArray[np.float64]
_MAD_TO_SD = 1.4826
_GT_MAX_GAP_NS = 500_000_000


@dataclass(frozen=True)
class NoiseFit:
    """Fitted figures (units in the names); ``*_windows``/``sightings`` are sample counts."""

    window_s: float
    outlier_sds: float
    velocity_noise_density_mps_rthz: float
    lateral_velocity_noise_density_mps_rthz: float
    yaw_rate_noise_density_radps_rthz: float
    windows: int
    speed_scale: float
    speed_delay_s: float
    yaw_rate_scale: float
    yaw_rate_delay_s: float
    range_sd_m: float
    bearing_sd_rad: float
    range_bias_m: float
    bearing_bias_rad: float
    outlier_fraction: float
    sightings: int

    @property
    def odometry_delay_s(self) -> float:
        """The one lead a filter applies to both command channels: their mean."""
        return 0.5 * (self.speed_delay_s + self.yaw_rate_delay_s)

    def noise_parameters(self, source: str) -> NoiseParameters:
        """The filters' noise model from this fit (unrounded)."""
        return NoiseParameters(
            velocity_noise_density_mps_rthz=self.velocity_noise_density_mps_rthz,
            lateral_velocity_noise_density_mps_rthz=self.lateral_velocity_noise_density_mps_rthz,
            yaw_rate_noise_density_radps_rthz=self.yaw_rate_noise_density_radps_rthz,
            range_sd_m=self.range_sd_m,
            bearing_sd_rad=self.bearing_sd_rad,
            source=source,
            odometry_delay_s=self.odometry_delay_s,
        )


def _robust_sd(values: FloatArray) -> float:
    return float(_MAD_TO_SD * np.median(np.abs(values - np.median(values))))


def _inliers(values: FloatArray, outlier_sds: float) -> npt.NDArray[np.bool_]:
    """Values within ``outlier_sds`` robust SDs (1.4826 MAD) of the median."""
    return np.asarray(np.abs(values - np.median(values)) <= outlier_sds * _robust_sd(values))


def _inlier_sd(values: FloatArray, outlier_sds: float) -> float:
    """SD of the inliers: the spread the filter's Gaussian has to cover."""
    return float(np.std(values[_inliers(values, outlier_sds)]))


def _window_residuals(
    dataset: MrclamDataset, window_s: float, delay_s: float, speed_scale: float, yaw_scale: float
) -> tuple[FloatArray, FloatArray]:
    truths, cmds = [], []
    for log in dataset.robots.values():
        truth_inc, cmd_inc = _per_window(log, window_s, delay_s, speed_scale, yaw_scale)
        truths.append(truth_inc)
        cmds.append(cmd_inc)
    return np.concatenate(truths), np.concatenate(cmds)


def _per_window(
    log: RobotLog, window_s: float, delay_s: float, speed_scale: float, yaw_scale: float
) -> tuple[FloatArray, FloatArray]:
    """Ground-truth and commanded body-frame increments of every usable window, the
    commanded one integrated from the window's start alone (no drift carried over)."""
    delay_ns = round(delay_s * 1e9)
    t_cmd = log.odometry_t_ns + delay_ns
    start = max(int(t_cmd[0]), int(log.groundtruth_t_ns[0]))
    end = min(int(t_cmd[-1]), int(log.groundtruth_t_ns[-1]))
    step = round(window_s * 1e9)
    edges = np.arange(start, end, step, dtype=np.int64)
    truth, valid = interpolate_poses(
        edges, log.groundtruth_t_ns, log.groundtruth_pose, max_gap_ns=_GT_MAX_GAP_NS
    )
    # Integrate in the body frame from the origin: starting every window at (0, 0, 0) and
    # reading the pose at the window's end gives its increment. One pass over the whole
    # stream gives heading and position as cumulative sums; differencing them between
    # window edges and rotating by the commanded heading at the edge gives each window's
    # increment independently of the others.
    cmd_t, cmd_pose = integrate_unicycle(
        int(edges[0]),
        np.zeros(3),
        t_cmd,
        speed_scale * log.odometry_v_mps,
        yaw_scale * log.odometry_omega_radps,
        end_t_ns=int(edges[-1]),
    )
    # Unwrapped commanded heading for exact differencing.
    origin = int(cmd_t[0])
    tq = (edges - origin).astype(np.float64)
    tc = (cmd_t - origin).astype(np.float64)
    cx = np.interp(tq, tc, cmd_pose[:, 0])
    cy = np.interp(tq, tc, cmd_pose[:, 1])
    cpsi = np.interp(tq, tc, np.unwrap(cmd_pose[:, 2]))
    dx, dy = np.diff(cx), np.diff(cy)
    c, s = np.cos(cpsi[:-1]), np.sin(cpsi[:-1])
    cmd_inc = np.column_stack((c * dx + s * dy, -s * dx + c * dy, np.diff(cpsi)))
    d = np.diff(truth, axis=0)
    tc_, ts_ = np.cos(truth[:-1, 2]), np.sin(truth[:-1, 2])
    truth_inc = np.column_stack(
        (tc_ * d[:, 0] + ts_ * d[:, 1], -ts_ * d[:, 0] + tc_ * d[:, 1], wrap_angle(d[:, 2]))
    )
    moving = (np.abs(cmd_inc[:, 0]) + np.abs(truth_inc[:, 0]) > 0.01 * window_s) | (
        np.abs(cmd_inc[:, 2]) + np.abs(truth_inc[:, 2]) > 0.02 * window_s
    )
    keep = valid[:-1] & valid[1:] & moving
    return truth_inc[keep], cmd_inc[keep]


def _fit_bias(dataset: MrclamDataset, window_s: float) -> tuple[float, float, float, float]:
    """(speed scale, speed delay, yaw-rate scale, yaw-rate delay) minimizing the robust
    residual spread over a delay grid; scales by least squares (truth ~ scale * command)."""
    best: dict[int, tuple[float, float, float]] = {}
    for delay in np.arange(0.0, 0.62, 0.04):
        truth, cmd = _window_residuals(dataset, window_s, float(delay), 1.0, 1.0)
        for axis in (0, 2):
            scale = float(np.dot(truth[:, axis], cmd[:, axis]) / np.dot(cmd[:, axis], cmd[:, axis]))
            spread = _robust_sd(truth[:, axis] - scale * cmd[:, axis])
            if axis not in best or spread < best[axis][0]:
                best[axis] = (spread, float(delay), scale)
    return best[0][2], best[0][1], best[2][2], best[2][1]


def _sighting_residuals(dataset: MrclamDataset) -> tuple[FloatArray, FloatArray]:
    truth_xy = dataset.landmark_scoring_positions()
    ranges, bearings = [], []
    for log in dataset.robots.values():
        sightings = log.landmarks
        pose, valid = interpolate_poses(
            sightings.t_ns, log.groundtruth_t_ns, log.groundtruth_pose, max_gap_ns=_GT_MAX_GAP_NS
        )
        known = np.array([int(s) in truth_xy for s in sightings.subject], dtype=bool)
        use = valid & known
        lm = np.array([truth_xy[int(s)] for s in sightings.subject[use]]).reshape(-1, 2)
        dx = lm[:, 0] - pose[use, 0]
        dy = lm[:, 1] - pose[use, 1]
        ranges.append(sightings.range_m[use] - np.hypot(dx, dy))
        bearings.append(wrap_angle(sightings.bearing_rad[use] - np.arctan2(dy, dx) + pose[use, 2]))
    return np.concatenate(ranges), np.concatenate(bearings)


def fit_noise(
    datasets: Sequence[MrclamDataset], window_s: float = 1.0, outlier_sds: float = 5.0
) -> NoiseFit:
    """Fit the noise model to all robots of all ``datasets`` pooled."""
    if not datasets:
        raise ValueError("need at least one dataset")
    truths, cmds = [], []
    for dataset in datasets:
        truth, cmd = _window_residuals(dataset, window_s, 0.0, 1.0, 1.0)
        truths.append(truth)
        cmds.append(cmd)
    truth = np.concatenate(truths)
    cmd = np.concatenate(cmds)
    residual = truth - cmd
    root_t = np.sqrt(window_s)
    biases = [_fit_bias(d, window_s) for d in datasets]
    sighting = [_sighting_residuals(d) for d in datasets]
    range_res = np.concatenate([r for r, _ in sighting])
    bearing_res = np.concatenate([b for _, b in sighting])
    outlier = ~_inliers(range_res, outlier_sds) | ~_inliers(bearing_res, outlier_sds)
    return NoiseFit(
        window_s=window_s,
        outlier_sds=outlier_sds,
        velocity_noise_density_mps_rthz=_inlier_sd(residual[:, 0], outlier_sds) / root_t,
        lateral_velocity_noise_density_mps_rthz=(_inlier_sd(residual[:, 1], outlier_sds) / root_t),
        yaw_rate_noise_density_radps_rthz=_inlier_sd(residual[:, 2], outlier_sds) / root_t,
        windows=int(residual.shape[0]),
        speed_scale=float(np.mean([b[0] for b in biases])),
        speed_delay_s=float(np.mean([b[1] for b in biases])),
        yaw_rate_scale=float(np.mean([b[2] for b in biases])),
        yaw_rate_delay_s=float(np.mean([b[3] for b in biases])),
        range_sd_m=_inlier_sd(range_res, outlier_sds),
        bearing_sd_rad=_inlier_sd(bearing_res, outlier_sds),
        range_bias_m=float(np.median(range_res)),
        bearing_bias_rad=float(np.median(bearing_res)),
        outlier_fraction=float(outlier.mean()),
        sightings=int(range_res.shape[0]),
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dirs", nargs="+", help="MRCLAM dataset directories (pooled)")
    parser.add_argument("--window-s", type=float, default=1.0)
    parser.add_argument("--outlier-sds", type=float, default=5.0)
    args = parser.parse_args(argv)
    datasets = [load_mrclam(d) for d in args.dirs]
    fit = fit_noise(datasets, window_s=args.window_s, outlier_sds=args.outlier_sds)
    print(json.dumps(asdict(fit), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
