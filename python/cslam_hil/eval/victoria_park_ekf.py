"""EKF-SLAM on Victoria Park with unknown association, through the C++ filter in one batch.

Motion input: GTSAM's odometry increment from pose k to k+1 (vehicle frame) becomes a
constant body velocity ``(dx, dy) / dt`` and yaw rate ``dpsi / dt`` held over the step
``dt = t_{k+1} - t_k`` (times from ``victoria_park.pose_times_ns``), which integrates back
to the same increment. Tree sightings ``(lx, ly)`` in the frame of pose k become range and
bearing at ``t_k``; the file's tree ids are not used (JCBB associates).

Noise (``VICTORIA_PARK_NOISE``): the graph's own odometry covariances (1 cm and 2 mrad per
~0.2 s step) are those of a smoother that re-linearizes and has every loop closure; a
filter given them is overconfident after a few hundred metres and gates out most sightings
as incompatible. The densities below are instead set from what the data show: speed noise
from the ~1 % length disagreement a 4 km loop of wheel odometry accumulates against GPS,
lateral noise from the side slip a truck on grass has at ~3 m/s (~0.1 m/s), yaw-rate noise
from the heading drift of the dead reckoning (tens of degrees over the drive), and the
sighting noise from the trunk radius and laser beam spacing (0.5 deg at 30 m).
"""

from __future__ import annotations

import time

import numpy as np

from cslam_hil.datasets.victoria_park import VictoriaParkDataset
from cslam_hil.eval.types import NoiseParameters
from cslam_hil.eval.victoria_park import VictoriaParkRun

__all__ = ["MIN_STEP_NS", "VICTORIA_PARK_NOISE", "run_ekf"]

VICTORIA_PARK_NOISE = NoiseParameters(
    velocity_noise_density_mps_rthz=0.1,
    lateral_velocity_noise_density_mps_rthz=0.1,
    yaw_rate_noise_density_radps_rthz=0.01,
    range_sd_m=0.5,
    bearing_sd_rad=0.02,
    source="set from the data's scales (see cslam_hil.eval.victoria_park_ekf)",
)
# Steps shorter than this are lengthened (a few poses crawl by millimetres a few ms apart).
MIN_STEP_NS = 1_000_000


def run_ekf(
    dataset: VictoriaParkDataset, noise: NoiseParameters = VICTORIA_PARK_NOISE
) -> VictoriaParkRun:
    from cslam_hil.core.ekf import EkfSlam, EkfSlamOptions, EventKind

    started = time.perf_counter()
    graph = dataset.graph
    t_pose = dataset.pose_t_ns.copy()
    for k in range(1, t_pose.shape[0]):
        t_pose[k] = max(t_pose[k], t_pose[k - 1] + MIN_STEP_NS)
    dt = np.diff(t_pose).astype(np.float64) * 1e-9
    n_steps = graph.odometry.shape[0]
    n_sight = graph.sighting_pose.shape[0]
    # Per step: sightings of pose k (at t_k), then the inputs for the step k -> k+1.
    t = np.concatenate((t_pose[graph.sighting_pose], t_pose[:-1], t_pose[:-1], t_pose[-1:]))
    kind = np.concatenate(
        (
            np.full(n_sight, int(EventKind.RANGE_BEARING)),
            np.full(n_steps, int(EventKind.VELOCITY)),
            np.full(n_steps, int(EventKind.YAW_RATE)),
            [int(EventKind.SAMPLE)],
        )
    )
    order_key = np.concatenate((np.zeros(n_sight), np.ones(n_steps), np.full(n_steps, 2.0), [3.0]))
    values = np.zeros((t.shape[0], 5))
    lx, ly = graph.sighting_xy_m[:, 0], graph.sighting_xy_m[:, 1]
    values[:n_sight, 0] = np.hypot(lx, ly)
    values[:n_sight, 1] = np.arctan2(ly, lx)
    values[:n_sight, 2] = noise.range_sd_m**2
    values[:n_sight, 3] = noise.bearing_sd_rad**2
    values[n_sight : n_sight + n_steps, 0] = graph.odometry[:, 0] / dt
    values[n_sight : n_sight + n_steps, 1] = graph.odometry[:, 1] / dt
    values[n_sight + n_steps : n_sight + 2 * n_steps, 0] = graph.odometry[:, 2] / dt
    order = np.lexsort((np.arange(t.shape[0]), order_key, t))
    options = EkfSlamOptions(
        velocity_u_noise_density=noise.velocity_noise_density_mps_rthz,
        velocity_v_noise_density=noise.lateral_velocity_noise_density_mps_rthz,
        yaw_rate_noise_density=noise.yaw_rate_noise_density_radps_rthz,
        range_sigma_m=noise.range_sd_m,
        bearing_sigma_rad=noise.bearing_sd_rad,
        # Inputs are piecewise constant by construction; the longest step is a ~20 s stop.
        input_timeout_s=60.0,
        association="jcbb",
        promote_after_observations=2,
        delete_after_misses=3,
        # The SICK LMS scans 180 deg ahead; trees were extracted up to ~30 m.
        field_of_view_rad=np.pi,
        max_range_m=30.0,
    )
    options.validate()
    ekf = EkfSlam(
        options, pose=(0.0, 0.0, 0.0), pose_covariance=np.eye(3) * 1e-9, time_ns=int(t_pose[0])
    )
    result = ekf.run(
        t[order],
        kind[order],
        values[order],
        record=(EventKind.VELOCITY, EventKind.SAMPLE),
    )
    counts = result.counts.get("RANGE_BEARING", {})
    return VictoriaParkRun(
        t_ns=result.t_ns,
        pose=result.poses,
        runtime_s=time.perf_counter() - started,
        extra={
            "noise": noise.as_dict(),
            "update_outcomes": counts,
            "features": int(ekf.num_features),
            "features_confirmed": int(ekf.feature_confirmed.sum()),
        },
    )
