"""Values shared by the evaluation modes: the noise model, the settings a run takes and the
trajectory each robot's run produces (scored afterwards in one place, ``eval.scoring``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

__all__ = [
    "MRCLAM_NOISE",
    "Association",
    "EvalSettings",
    "NoiseParameters",
    "RobotRun",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Association = Literal["known", "unknown"]


@dataclass(frozen=True)
class NoiseParameters:
    """Noise model of a unicycle robot with range-bearing sensing.

    Process noise enters as white noise on the inputs: ``Q = G diag(s_v^2, s_lat^2, s_r^2)
    G^T dt`` (docs/algorithms.md, the boat motion model), so the densities are per
    square-root second.
    """

    #: Forward-speed noise density [m/s/sqrt(Hz)] = [m/sqrt(s)].
    velocity_noise_density_mps_rthz: float
    #: Lateral (side-slip) speed noise density [m/sqrt(s)]: a unicycle commands none.
    lateral_velocity_noise_density_mps_rthz: float
    #: Yaw-rate noise density [rad/sqrt(s)].
    yaw_rate_noise_density_radps_rthz: float
    #: Range measurement standard deviation [m].
    range_sd_m: float
    #: Bearing measurement standard deviation [rad].
    bearing_sd_rad: float
    #: How they were chosen, printed with the results.
    source: str = ""
    #: Lead of the commanded odometry over the motion [s], applied by the filters: a
    #: property of the robots' command path, fitted with the noise, not set per dataset.
    odometry_delay_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


# Fitted by ``python -m cslam_hil.eval.noise_fit`` on MRCLAM Dataset 6 (raw) and Dataset 1
# (resampled) pooled, all ten robot logs, against Vicon: 1 s windows, SD of the residuals
# within 5 robust SDs of the median; rounded to two digits. Used unchanged for every robot
# and every MRCLAM dataset.
MRCLAM_NOISE = NoiseParameters(
    velocity_noise_density_mps_rthz=0.011,
    lateral_velocity_noise_density_mps_rthz=0.0025,
    yaw_rate_noise_density_radps_rthz=0.031,
    range_sd_m=0.16,
    bearing_sd_rad=0.014,
    source=(
        "fitted against Vicon on MRCLAM Dataset 6 raw + Dataset 1 resampled, all robots pooled "
        "(python -m cslam_hil.eval.noise_fit): 1 s windows, SD of the residuals within 5 "
        "robust SDs (1.4826 MAD) of the median, rounded to two digits; odometry delay the "
        "mean of the speed and turn-rate leads (0.12 and 0.18 s)"
    ),
    odometry_delay_s=0.15,
)


@dataclass(frozen=True)
class EvalSettings:
    """What a mode needs besides the data."""

    #: Landmark association: by the dataset's labels, or by the filter's own association.
    association: Association = "known"
    #: The noise model (same for every robot).
    noise: NoiseParameters = MRCLAM_NOISE
    #: Lead of the commanded odometry over the motion [s]; None takes the noise model's.
    odometry_delay_s: float | None = None
    #: Let the filter estimate the odometry scale factors (an option of the EKF).
    estimate_odometry_scale: bool = False
    #: Multi-robot modes (clsf): fuse the sub-maps this often [s]; 0 takes the mode's default.
    fuse_every_s: float = 0.0
    #: Multi-robot modes (clsf, centralized): use robot-to-robot sightings as measurements.
    robot_sightings: bool = False
    #: Mode smoother: one problem per robot instead of one for all the listed robots.
    each_alone: bool = False
    #: Inflate the pose covariance after this many consecutive fully gated scans (0: never).
    #: 5 was the most robust of 0, 3, 5, 8 on MRCLAM Datasets 1 and 6 with every noise
    #: figure scaled by 0.8 and 1.25 (team ATE 0.34-0.59 m in 7 of 8 cases, against
    #: 0.48-1.74 m for the plain filter).
    recover_after_gated_scans: int = 5

    @property
    def delay_s(self) -> float:
        """The odometry lead the filters apply: the setting's, else the noise model's."""
        delay = (
            self.noise.odometry_delay_s if self.odometry_delay_s is None else self.odometry_delay_s
        )
        if not delay >= 0.0:
            raise ValueError(f"odometry_delay_s must be >= 0, got {delay}")
        return float(delay)


@dataclass(frozen=True)
class UpdateLog:
    """Every measurement update a filter tried: its time, the subject it was associated
    with (-1 when none), its NIS (NaN when no innovation was formed, e.g. a feature's
    initialization), whether it was applied, and the measurement's degrees of freedom."""

    t_ns: IntArray
    subject: IntArray
    nis: FloatArray
    accepted: npt.NDArray[np.bool_]
    dof: int = 2


@dataclass
class RobotRun:
    """One robot's output from a mode: poses at ``t_ns`` (N, 3), their covariances when the
    mode has them (N, 3, 3), the final map by landmark subject (``None`` when the mode keeps
    no map), update counts and the wall-clock time the robot's run took."""

    t_ns: IntArray
    pose: FloatArray
    pose_covariance: FloatArray | None
    landmarks_xy: dict[int, FloatArray] | None
    updates_accepted: int
    updates_rejected: int
    runtime_s: float
    extra: dict[str, Any] = field(default_factory=dict)
    #: Every update the mode tried, for the consistency diagnostics (modes with a filter).
    updates: UpdateLog | None = None
