"""EKF-SLAM on Victoria Park with unknown association, through the C++ filter in one batch.

Motion input: GTSAM's odometry increment from pose k to k+1 (vehicle frame) becomes a
constant body velocity ``(dx, dy) / dt`` and yaw rate ``dpsi / dt`` held over the step
``dt = t_{k+1} - t_k`` (times from ``victoria_park.pose_times_ns``), which integrates back
to the same increment. Tree sightings ``(lx, ly)`` in the frame of pose k become range and
bearing at ``t_k``; the file's tree ids are not used (JCBB associates).

Noise (``VICTORIA_PARK_NOISE``): the graph's own odometry covariances (1 cm and 2 mrad per
~0.2 s step) suit a smoother that has every loop closure; a filter given them is
overconfident within a few hundred metres and then rejects or mis-associates most sightings.
Instead the speed and yaw-rate densities are fitted against GPS by
``victoria_park_noise.fit_odometry_noise_against_gps`` (0.275 m/sqrt(s), 0.028 rad/sqrt(s)).
Side slip cannot be told apart from heading error in GPS chords; it is set to 0.1 m/sqrt(s),
about a third of the speed density (the wheels resist sliding sideways); the figure against
GPS is flat between 0.05 and 0.1. Sightings keep the file's covariance (0.4 m^2 on each axis,
mapped exactly into range-bearing as diag(0.4, 0.4 / r^2)).

Association: JCBB with individual and joint gates at 0.95 (a chi-square(2) gate of 5.99):
with the default 0.99 a few wrong pairings at loop closures bend the map (21 m against GPS);
anywhere from 0.90 to 0.98 gives the same ~5.3 m.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from cslam_hil.datasets.victoria_park import VictoriaParkDataset
from cslam_hil.eval.types import NoiseParameters
from cslam_hil.eval.victoria_park import VictoriaParkRun

__all__ = ["ASSOCIATION_GATE_PROBABILITY", "MIN_STEP_NS", "VICTORIA_PARK_NOISE", "run_ekf"]

VICTORIA_PARK_NOISE = NoiseParameters(
    velocity_noise_density_mps_rthz=0.28,
    lateral_velocity_noise_density_mps_rthz=0.1,
    yaw_rate_noise_density_radps_rthz=0.028,
    # Used only when sighting_covariance_from_file is False: sqrt(0.4) m and its bearing
    # equivalent at the sightings' median range (~12 m).
    range_sd_m=0.63,
    bearing_sd_rad=0.05,
    source=(
        "speed and yaw-rate densities fitted against GPS "
        "(cslam_hil.eval.victoria_park_noise), side slip a third of the speed density, "
        "sightings with the file's covariance 0.4 m^2 per axis"
    ),
)
# Individual and joint compatibility gates of the association (see the module notes).
ASSOCIATION_GATE_PROBABILITY = 0.95
# Steps shorter than this are lengthened (a few poses crawl by millimetres a few ms apart).
MIN_STEP_NS = 1_000_000


def run_ekf(
    dataset: VictoriaParkDataset,
    noise: NoiseParameters = VICTORIA_PARK_NOISE,
    sighting_covariance_from_file: bool = True,
    known_association: bool = False,
    **option_overrides: Any,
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
    if sighting_covariance_from_file:
        # An isotropic (x, y) covariance s^2 I is exactly diag(s^2, s^2 / r^2) in (range,
        # bearing); the file's is 0.4 m^2 on each axis for every sighting.
        var_xy = 0.5 * (graph.sighting_covariance[:, 0, 0] + graph.sighting_covariance[:, 1, 1])
        values[:n_sight, 2] = var_xy
        values[:n_sight, 3] = var_xy / np.square(values[:n_sight, 0])
    else:
        values[:n_sight, 2] = noise.range_sd_m**2
        values[:n_sight, 3] = noise.bearing_sd_rad**2
    values[n_sight : n_sight + n_steps, 0] = graph.odometry[:, 0] / dt
    values[n_sight : n_sight + n_steps, 1] = graph.odometry[:, 1] / dt
    values[n_sight + n_steps : n_sight + 2 * n_steps, 0] = graph.odometry[:, 2] / dt
    feature_id = np.full(t.shape[0], -1, dtype=np.int64)
    if known_association:  # a diagnostic: the file's own association
        feature_id[:n_sight] = graph.sighting_tree_id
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
        individual_gate_probability=ASSOCIATION_GATE_PROBABILITY,
        joint_gate_probability=ASSOCIATION_GATE_PROBABILITY,
        promote_after_observations=2,
        delete_after_misses=3,
        # The SICK LMS scans 180 deg ahead; trees were extracted up to ~30 m.
        field_of_view_rad=np.pi,
        max_range_m=30.0,
    )
    options = replace(options, **option_overrides)
    options.validate()
    ekf = EkfSlam(
        options, pose=(0.0, 0.0, 0.0), pose_covariance=np.eye(3) * 1e-9, time_ns=int(t_pose[0])
    )
    result = ekf.run(
        t[order],
        kind[order],
        values[order],
        feature_id=feature_id[order],
        record=(EventKind.VELOCITY, EventKind.SAMPLE),
    )
    counts = result.counts.get("RANGE_BEARING", {})
    return VictoriaParkRun(
        t_ns=result.t_ns,
        pose=result.poses,
        runtime_s=time.perf_counter() - started,
        extra={
            "noise": noise.as_dict(),
            "sighting_covariance": "file (0.4 m^2 per axis)"
            if sighting_covariance_from_file
            else "noise.range_sd_m / bearing_sd_rad",
            "association": "known (file ids, diagnostic)" if known_association else "jcbb",
            "association_gate_probability": options.individual_gate_probability,
            "update_outcomes": counts,
            "features": int(ekf.num_features),
            "features_confirmed": int(ekf.feature_confirmed.sum()),
        },
    )
