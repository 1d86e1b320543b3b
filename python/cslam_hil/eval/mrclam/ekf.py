"""Mode ``ekf``: each robot alone through the C++ EKF-SLAM (``cslam_hil.core.ekf``), in one
batch call per robot.

Inputs: the commanded v/omega as a unicycle velocity input (lateral 0) and the landmark
sightings as range-bearing scans (sightings with the same time stamp form one scan).
With ``association="known"`` a sighting carries its landmark subject as the feature id;
with ``"unknown"`` it carries none and the filter associates by JCBB. Sightings of other
robots are not used (they are for the multi-vehicle filter). A pose is recorded after every
odometry sample, the same times dead reckoning reports, so the modes are scored alike.

The map for ``landmark_rmse_m``: with known association the feature ids are the subjects;
with unknown association each surveyed landmark is paired with the nearest confirmed
feature within ``UNKNOWN_MATCH_RADIUS_M`` (at most one feature per landmark).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from cslam_hil.datasets.mrclam import MrclamDataset, RobotLog
from cslam_hil.eval.mrclam.start import start_state
from cslam_hil.eval.types import EvalSettings, NoiseParameters, RobotRun

__all__ = ["ODOMETRY_DELAY_S", "UNKNOWN_MATCH_RADIUS_M", "ekf_options", "run"]

FloatArray = npt.NDArray[np.float64]

# The lead of the commanded odometry over the real motion, from the noise fit (speed
# 0.12 s, turn rate 0.18 s on Datasets 1 and 6): applied only with estimate_odometry_bias.
ODOMETRY_DELAY_S = 0.15
UNKNOWN_MATCH_RADIUS_M = 1.0
# Tiny but positive start covariance: the start pose is known (Vicon), and a singular
# covariance would leave the first NEES samples undefined.
_START_SD = (1e-3, 1e-3, 1e-3)


def ekf_options(noise: NoiseParameters, settings: EvalSettings) -> object:
    """The filter options for MRCLAM from the noise model and the settings."""
    from cslam_hil.core.ekf import EkfSlamOptions

    options = EkfSlamOptions(
        velocity_u_noise_density=noise.velocity_noise_density_mps_rthz,
        velocity_v_noise_density=noise.lateral_velocity_noise_density_mps_rthz,
        yaw_rate_noise_density=noise.yaw_rate_noise_density_radps_rthz,
        range_sigma_m=noise.range_sd_m,
        bearing_sigma_rad=noise.bearing_sd_rad,
        # Commanded odometry comes only when the command changes (gaps up to ~1 s): a gap
        # means the robot keeps doing what it was told, not a sensor dropout.
        input_timeout_s=5.0,
        association="known" if settings.association == "known" else "jcbb",
        # Predicted-visible region for deleting tentative features that are not seen again:
        # sightings in Dataset 6 span |bearing| <= 0.575 rad and 1.1-8.6 m; taken narrower
        # so a feature at the edge of the view is not counted as missed.
        promote_after_observations=2,
        delete_after_misses=3,
        field_of_view_rad=1.0,
        min_range_m=1.2,
        max_range_m=6.0,
    )
    if settings.estimate_odometry_bias:
        options = replace(
            options,
            estimate_odometry_scale=True,
            input_delay_ns=round(ODOMETRY_DELAY_S * 1e9),
        )
    options.validate()
    return options


def _run_robot(log: RobotLog, settings: EvalSettings) -> RobotRun:
    from cslam_hil.core.ekf import EkfSlam, EventKind

    started = time.perf_counter()
    noise = settings.noise
    options = ekf_options(noise, settings)
    t0_ns, pose0 = start_state(log)
    events = log.events()
    use = (events.kind != 2) & (events.t_ns >= t0_ns)  # robot sightings are not ours
    kind_src = events.kind[use]
    index = events.index[use]
    n = int(use.sum())
    kind = np.where(kind_src == 0, int(EventKind.ODOMETRY), int(EventKind.RANGE_BEARING))
    values = np.zeros((n, 5))
    feature_id = np.full(n, -1, dtype=np.int64)
    odo = kind_src == 0
    values[odo, 0] = log.odometry_v_mps[index[odo]]
    values[odo, 1] = log.odometry_omega_radps[index[odo]]
    lm = ~odo
    values[lm, 0] = log.landmarks.range_m[index[lm]]
    values[lm, 1] = log.landmarks.bearing_rad[index[lm]]
    values[lm, 2] = noise.range_sd_m**2
    values[lm, 3] = noise.bearing_sd_rad**2
    if settings.association == "known":
        feature_id[lm] = log.landmarks.subject[index[lm]]
    # The last command before the start holds at the start.
    before = np.searchsorted(log.odometry_t_ns, t0_ns, side="right") - 1
    ekf = EkfSlam(options, pose=pose0, pose_covariance=np.diag(np.square(_START_SD)), time_ns=t0_ns)
    if before >= 0:
        ekf.run(
            np.array([t0_ns]),
            np.array([int(EventKind.ODOMETRY)]),
            np.array([[log.odometry_v_mps[before], log.odometry_omega_radps[before], 0, 0, 0]]),
            record=(),
        )
    result = ekf.run(
        events.t_ns[use], kind, values, feature_id=feature_id, record=(EventKind.ODOMETRY,)
    )
    runtime = time.perf_counter() - started
    counts = result.counts.get("RANGE_BEARING", {})
    accepted = counts.get("accepted", 0) + counts.get("initialized", 0)
    rejected = sum(v for k, v in counts.items() if k not in ("accepted", "initialized"))
    ids = ekf.feature_ids
    positions = ekf.feature_positions
    confirmed = ekf.feature_confirmed
    if settings.association == "known":
        landmarks = {int(i): positions[k] for k, i in enumerate(ids)}
    else:
        landmarks = None  # matched against the survey in run(), which has it
    extra: dict[str, object] = {
        "update_outcomes": counts,
        "features": int(ids.shape[0]),
        "features_confirmed": int(confirmed.sum()),
    }
    if settings.estimate_odometry_bias:
        scale = ekf.odometry_scale
        extra["odometry_scale"] = {"speed": float(scale[0]), "yaw_rate": float(scale[1])}
        extra["odometry_delay_s"] = ODOMETRY_DELAY_S
    t_ns = np.concatenate(([t0_ns], result.t_ns))
    pose = np.vstack((pose0, result.poses))
    cov = np.concatenate((np.diag(np.square(_START_SD))[None], result.pose_covariances))
    run_result = RobotRun(
        t_ns=t_ns,
        pose=pose,
        pose_covariance=cov,
        landmarks_xy=landmarks,
        updates_accepted=int(accepted),
        updates_rejected=int(rejected),
        runtime_s=runtime,
        extra=extra,
    )
    if landmarks is None:
        run_result.extra["_features_xy"] = positions[confirmed]
    return run_result


def _match_unknown(features_xy: FloatArray, truth: dict[int, FloatArray]) -> dict[int, FloatArray]:
    """Each surveyed landmark -> the nearest confirmed feature within the radius."""
    out: dict[int, FloatArray] = {}
    if features_xy.shape[0] == 0:
        return out
    for subject, xy in truth.items():
        d = np.hypot(*(features_xy - xy).T)
        k = int(np.argmin(d))
        if d[k] <= UNKNOWN_MATCH_RADIUS_M:
            out[subject] = features_xy[k]
    return out


def run(
    dataset: MrclamDataset, robots: Sequence[int], settings: EvalSettings
) -> dict[int, RobotRun]:
    runs: dict[int, RobotRun] = {}
    truth = dataset.landmark_scoring_positions()
    for robot in robots:
        robot_run = _run_robot(dataset.robots[robot], settings)
        features = robot_run.extra.pop("_features_xy", None)
        if features is not None:
            robot_run.landmarks_xy = _match_unknown(np.asarray(features), truth)
        runs[robot] = robot_run
    return runs
