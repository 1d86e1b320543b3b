"""Odometry noise of the Victoria Park truck, estimated against GPS.

GPS has no heading and metre-level noise, so the fit uses quantities that do not depend on
the unknown rotation between the dead-reckoning frame and GPS:

* **Speed.** For fix pairs ``T`` seconds apart, the GPS chord length minus the dead-reckoned
  chord length. With white speed noise of density ``s_v`` and GPS noise ``sigma``, its
  variance is ``s_v^2 T + 2 sigma^2``; the slope of a least-squares line through the
  (trimmed) variances at ``T = 2, 5, 10 s`` gives ``s_v^2`` (the intercept absorbs GPS
  noise; on this file it comes out slightly negative, i.e. GPS noise is not resolved).
* **Yaw rate.** For three fixes ``T`` apart, the change of chord direction between the two
  consecutive chords, GPS minus dead reckoning; the heading error of dead reckoning grows
  as a random walk of density ``s_r``, so over ``T = 20 s`` (chords over 15 m, where GPS
  noise moves the direction by under 0.05 rad) its variance is about ``s_r^2 T``.

Trimmed SDs (10 % farthest dropped) keep the GPS jumps out. Pure computation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cslam_hil.datasets.victoria_park import VictoriaParkDataset
from cslam_hil.eval.victoria_park import dead_reckoning

__all__ = ["VictoriaParkNoiseFit", "fit_odometry_noise_against_gps"]

FloatArray = npt.NDArray[np.float64]
_SPEED_WINDOWS_S = (2.0, 5.0, 10.0)
_YAW_WINDOW_S = 20.0
_MIN_CHORD_M = 15.0
_TRIM = 0.10
_PAIR_TOLERANCE_S = 0.15


@dataclass(frozen=True)
class VictoriaParkNoiseFit:
    velocity_noise_density_mps_rthz: float
    yaw_rate_noise_density_radps_rthz: float
    speed_windows: int
    yaw_windows: int


def _trimmed_var(values: FloatArray) -> float:
    deviation = np.abs(values - np.median(values))
    keep = deviation <= np.quantile(deviation, 1.0 - _TRIM)
    return float(np.var(values[keep]))


def fit_odometry_noise_against_gps(dataset: VictoriaParkDataset) -> VictoriaParkNoiseFit:
    run = dead_reckoning(dataset)
    origin = int(run.t_ns[0])
    t_est = (run.t_ns - origin).astype(np.float64) * 1e-9
    inside = (dataset.gps.t_ns >= run.t_ns[0]) & (dataset.gps.t_ns <= run.t_ns[-1])
    tq = (dataset.gps.t_ns[inside] - origin).astype(np.float64) * 1e-9
    gps = dataset.gps.xy_m[inside]
    est = np.column_stack(
        (np.interp(tq, t_est, run.pose[:, 0]), np.interp(tq, t_est, run.pose[:, 1]))
    )

    def partner(
        i: npt.NDArray[np.int64], T: float
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
        j = np.clip(np.searchsorted(tq, tq[i] + T), 0, tq.shape[0] - 1)
        return j, np.abs(tq[j] - tq[i] - T) < _PAIR_TOLERANCE_S

    all_i = np.arange(tq.shape[0])
    variances, windows, speed_count = [], [], 0
    for T in _SPEED_WINDOWS_S:
        j, ok = partner(all_i, T)
        i, j = all_i[ok], j[ok]
        chord_gps = np.hypot(*(gps[j] - gps[i]).T)
        chord_est = np.hypot(*(est[j] - est[i]).T)
        moving = chord_est > 0.5 * T  # standing still says nothing about speed noise
        variances.append(_trimmed_var((chord_gps - chord_est)[moving]))
        windows.append(T)
        speed_count += int(moving.sum())
    slope, _ = np.polyfit(np.array(windows), np.array(variances), 1)

    j, ok = partner(all_i, _YAW_WINDOW_S)
    i, j = all_i[ok], j[ok]
    k, ok2 = partner(j, _YAW_WINDOW_S)
    i, j, k = i[ok2], j[ok2], k[ok2]

    def direction(
        points: FloatArray, a: npt.NDArray[np.int64], b: npt.NDArray[np.int64]
    ) -> FloatArray:
        d = points[b] - points[a]
        return np.asarray(np.arctan2(d[:, 1], d[:, 0]))

    turn_gps = direction(gps, j, k) - direction(gps, i, j)
    turn_est = direction(est, j, k) - direction(est, i, j)
    long_chords = (np.hypot(*(gps[j] - gps[i]).T) > _MIN_CHORD_M) & (
        np.hypot(*(gps[k] - gps[j]).T) > _MIN_CHORD_M
    )
    residual = np.angle(np.exp(1j * (turn_gps - turn_est)))[long_chords]
    return VictoriaParkNoiseFit(
        velocity_noise_density_mps_rthz=float(np.sqrt(max(slope, 0.0))),
        yaw_rate_noise_density_radps_rthz=float(np.sqrt(_trimmed_var(residual) / _YAW_WINDOW_S)),
        speed_windows=speed_count,
        yaw_windows=int(residual.shape[0]),
    )
