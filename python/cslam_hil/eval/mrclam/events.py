"""One MRCLAM robot's odometry and landmark sightings as ``EkfSlam.run`` event arrays.

Shared by the single-robot EKF mode and the CLSF mode, which feed the same events to their
local filters. Robot-to-robot sightings are left out (the modes that use them read them
from the dataset themselves).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cslam_hil.datasets.mrclam import EVENT_ODOMETRY, EVENT_ROBOT_SIGHTING, RobotLog
from cslam_hil.eval.mrclam.start import start_state
from cslam_hil.eval.types import EvalSettings

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class RobotEvents:
    """Events from the robot's ground-truth start on, in time order."""

    t0_ns: int  # the start: first ground-truth sample
    pose0: FloatArray  # the ground-truth pose there
    t_ns: IntArray
    kind: npt.NDArray[np.int32]  # EventKind.ODOMETRY or EventKind.RANGE_BEARING
    values: FloatArray  # (N, 5) as EkfSlam.run documents
    feature_id: IntArray  # landmark subject with known association, else -1
    held_command: FloatArray | None  # (v, omega) commanded before t0: it holds at t0


def robot_events(log: RobotLog, settings: EvalSettings) -> RobotEvents:
    from cslam_hil.core.ekf import EventKind

    noise = settings.noise
    t0_ns, pose0 = start_state(log)
    events = log.events()
    use = (events.kind != EVENT_ROBOT_SIGHTING) & (events.t_ns >= t0_ns)
    kind_src = events.kind[use]
    index = events.index[use]
    n = int(use.sum())
    odo = kind_src == EVENT_ODOMETRY
    kind = np.where(odo, int(EventKind.ODOMETRY), int(EventKind.RANGE_BEARING)).astype(np.int32)
    values = np.zeros((n, 5))
    feature_id = np.full(n, -1, dtype=np.int64)
    values[odo, 0] = log.odometry_v_mps[index[odo]]
    values[odo, 1] = log.odometry_omega_radps[index[odo]]
    lm = ~odo
    values[lm, 0] = log.landmarks.range_m[index[lm]]
    values[lm, 1] = log.landmarks.bearing_rad[index[lm]]
    values[lm, 2] = noise.range_sd_m**2
    values[lm, 3] = noise.bearing_sd_rad**2
    if settings.association == "known":
        feature_id[lm] = log.landmarks.subject[index[lm]]
    before = int(np.searchsorted(log.odometry_t_ns, t0_ns, side="right")) - 1
    held = (
        np.array([log.odometry_v_mps[before], log.odometry_omega_radps[before]])
        if before >= 0
        else None
    )
    return RobotEvents(t0_ns, pose0, events.t_ns[use], kind, values, feature_id, held)
