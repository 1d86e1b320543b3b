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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from cslam_hil.datasets.mrclam import MrclamDataset, RobotLog
from cslam_hil.eval.mrclam.events import robot_events
from cslam_hil.eval.types import EvalSettings, NoiseParameters, RobotRun, UpdateLog

__all__ = [
    "START_SD",
    "UNKNOWN_MATCH_RADIUS_M",
    "ekf_options",
    "run",
]

if TYPE_CHECKING:
    from cslam_hil.core.ekf import EkfSlam, EkfSlamOptions

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

UNKNOWN_MATCH_RADIUS_M = 1.0
# Tiny but positive start covariance: the start pose is known (Vicon), and a singular
# covariance would leave the first NEES samples undefined.
START_SD = (1e-3, 1e-3, 1e-3)


def ekf_options(noise: NoiseParameters, settings: EvalSettings) -> EkfSlamOptions:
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
    options = replace(
        options,
        estimate_odometry_scale=settings.estimate_odometry_scale,
        input_delay_ns=round(settings.delay_s * 1e9),
    )
    options.validate()
    return options


def _reasons() -> tuple[str, ...]:
    from cslam_hil.core.ekf import RunResult

    return tuple(RunResult.REASONS)


# A scan screen (see LostPoseRecovery): (filter at the scan's time, the scan's (n, 5) values,
# its feature ids) -> (which sightings to apply, the screen's NIS per sighting).
Screen = Callable[["EkfSlam", FloatArray, IntArray], tuple[npt.NDArray[np.bool_], FloatArray]]

# Pose-covariance inflation of a recovery (see LostPoseRecovery).
RECOVERY_POSITION_SD_M = 0.2
RECOVERY_HEADING_SD_RAD = 0.2


@dataclass
class LostPoseRecovery:
    """Runs a filter's events in one batch call, or (with ``after_gated_scans`` > 0) scan
    by scan, adding ``diag(0.2 m, 0.2 m, 0.2 rad)^2`` to the pose covariance after that many
    consecutive scans whose every sighting was gated. The count carries over from one call
    to the next, so a caller may feed the events in pieces (CLSF between fusions).

    Why: commanded odometry is sometimes not executed (a robot blocked, or turning at a
    fifth of the commanded rate for seconds); the heading then leaves the covariance's reach
    and every later sighting fails the gate, from which a gated filter never returns by
    itself. Outliers are ~3 % and isolated, so several fully gated scans in a row signal a
    lost pose. The addition is PSD and keeps the cross-covariances.

    ``screen`` (CLSF): called once per scan, with the filter advanced to the scan's time and
    the scan's values and feature ids, it returns which sightings to apply and the NIS of
    its own test (NaN where it made none); a refused sighting counts as gated.
    """

    after_gated_scans: int
    screen: Screen | None = None
    streak: int = 0
    recoveries: int = 0

    def run(
        self,
        ekf: EkfSlam,
        t_ns: IntArray,
        kind: npt.NDArray[np.signedinteger[Any]],
        values: FloatArray,
        feature_id: IntArray,
    ) -> tuple[npt.NDArray[np.int8], FloatArray, IntArray, FloatArray, FloatArray]:
        """Per event (outcome, NIS) and the recorded rows (t, pose, covariance)."""
        from cslam_hil.core.ekf import EventKind

        record = (EventKind.ODOMETRY,)
        if self.after_gated_scans <= 0 and self.screen is None:
            r = ekf.run(t_ns, kind, values, feature_id=feature_id, record=record)
            return r.outcome, r.nis, r.t_ns, r.poses, r.pose_covariances
        rb = int(EventKind.RANGE_BEARING)
        gated = _reasons().index("gated")
        is_rb = kind == rb
        last_of_scan = is_rb & ~(np.roll(is_rb, -1) & (np.roll(t_ns, -1) == t_ns))
        if last_of_scan.size:
            last_of_scan[-1] = True
        outcome = np.full(t_ns.shape[0], -1, dtype=np.int8)
        nis = np.full(t_ns.shape[0], np.nan)
        rows: list[tuple[IntArray, FloatArray, FloatArray]] = []
        inflation = np.diag(
            [RECOVERY_POSITION_SD_M**2, RECOVERY_POSITION_SD_M**2, RECOVERY_HEADING_SD_RAD**2]
        )
        start = 0
        for end in np.flatnonzero(last_of_scan) + 1:
            chunk = slice(start, int(end))
            if self.screen is None:
                rows.append(_run_part(ekf, t_ns, kind, values, feature_id, chunk, outcome, nis))
            else:
                rows += self._run_screened(
                    ekf, t_ns, kind, values, feature_id, start, int(end), outcome, nis
                )
            scan = outcome[chunk][is_rb[chunk]]
            if scan.size:
                self.streak = self.streak + 1 if bool(np.all(scan == gated)) else 0
            if 0 < self.after_gated_scans <= self.streak:
                P = ekf.covariance
                P[:3, :3] += inflation
                ekf.set_state(ekf.state, P, ekf.feature_ids, ekf.feature_confirmed)
                self.streak = 0
                self.recoveries += 1
            start = int(end)
        if not rows:
            return outcome, nis, np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3, 3))
        return (
            outcome,
            nis,
            np.concatenate([row[0] for row in rows]),
            np.concatenate([row[1] for row in rows]),
            np.concatenate([row[2] for row in rows]),
        )

    def _run_screened(
        self,
        ekf: EkfSlam,
        t_ns: IntArray,
        kind: npt.NDArray[np.signedinteger[Any]],
        values: FloatArray,
        feature_id: IntArray,
        start: int,
        end: int,
        outcome: npt.NDArray[np.int8],
        nis: FloatArray,
    ) -> list[tuple[IntArray, FloatArray, FloatArray]]:
        """Events [start, end) ending with one scan: the events before it, then the scan's
        sightings that ``screen`` lets through; outcome and NIS written in place."""
        from cslam_hil.core.ekf import EventKind

        assert self.screen is not None
        rows: list[tuple[IntArray, FloatArray, FloatArray]] = []
        # The scan is the chunk's trailing range-bearing run at its last time stamp.
        first = end
        while (
            first > start
            and kind[first - 1] == int(EventKind.RANGE_BEARING)
            and t_ns[first - 1] == t_ns[end - 1]
        ):
            first -= 1
        if first > start:
            before = slice(start, first)
            rows.append(_run_part(ekf, t_ns, kind, values, feature_id, before, outcome, nis))
        ekf.advance_to(int(t_ns[end - 1]))
        keep, screen_nis = self.screen(ekf, values[first:end], feature_id[first:end])
        scan = np.arange(first, end)
        refused = scan[~keep]
        outcome[refused] = _reasons().index("gated")
        nis[refused] = screen_nis[~keep]
        applied = scan[keep]
        if applied.size:
            r = ekf.run(
                t_ns[applied], kind[applied], values[applied], feature_id[applied], record=()
            )
            outcome[applied] = r.outcome
            # A sighting that opens a sub-map feature has no innovation there: the screen's.
            nis[applied] = np.where(np.isnan(r.nis), screen_nis[keep], r.nis)
        return rows


def _run_part(
    ekf: EkfSlam,
    t_ns: IntArray,
    kind: npt.NDArray[np.signedinteger[Any]],
    values: FloatArray,
    feature_id: IntArray,
    part: slice,
    outcome: npt.NDArray[np.int8],
    nis: FloatArray,
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Runs the events of ``part``; outcome and NIS written in place, the recorded rows
    (after every odometry event) returned."""
    from cslam_hil.core.ekf import EventKind

    r = ekf.run(
        t_ns[part], kind[part], values[part], feature_id[part], record=(EventKind.ODOMETRY,)
    )
    outcome[part] = r.outcome
    nis[part] = r.nis
    return r.t_ns, r.poses, r.pose_covariances


def _run_robot(log: RobotLog, settings: EvalSettings) -> RobotRun:
    from cslam_hil.core.ekf import EkfSlam, EventKind

    started = time.perf_counter()
    noise = settings.noise
    options = ekf_options(noise, settings)
    ev = robot_events(log, settings)
    kind = ev.kind.astype(np.int64)
    ekf = EkfSlam(
        options, pose=ev.pose0, pose_covariance=np.diag(np.square(START_SD)), time_ns=ev.t0_ns
    )
    if ev.held_command is not None:
        # The last command before the start holds at the start.
        ekf.run(
            np.array([ev.t0_ns]),
            np.array([int(EventKind.ODOMETRY)]),
            np.array([[ev.held_command[0], ev.held_command[1], 0, 0, 0]]),
            record=(),
        )
    recovery = LostPoseRecovery(settings.recover_after_gated_scans)
    outcome, nis, rec_t, rec_pose, rec_cov = recovery.run(
        ekf, ev.t_ns, kind, ev.values, ev.feature_id
    )
    recoveries = recovery.recoveries
    runtime = time.perf_counter() - started
    reasons = _reasons()
    rb = kind == int(EventKind.RANGE_BEARING)
    codes = outcome[rb]
    counts = {r: int(np.sum(codes == i)) for i, r in enumerate(reasons)}
    accepted = counts.get("accepted", 0) + counts.get("initialized", 0)
    rejected = sum(v for k, v in counts.items() if k not in ("accepted", "initialized"))
    ids = ekf.feature_ids
    positions = ekf.feature_positions
    confirmed = ekf.feature_confirmed
    if settings.association == "known":
        landmarks = {int(i): positions[k] for k, i in enumerate(ids)}
    else:
        landmarks = None  # matched against the survey in run(), which has it
    accepted_nis = nis[rb & (outcome == reasons.index("accepted"))]
    extra: dict[str, object] = {
        "update_outcomes": counts,
        "mean_nis_accepted": float(np.mean(accepted_nis)) if accepted_nis.size else None,
        "features": int(ids.shape[0]),
        "features_confirmed": int(confirmed.sum()),
    }
    if settings.estimate_odometry_scale:
        scale = ekf.odometry_scale
        extra["odometry_scale"] = {"speed": float(scale[0]), "yaw_rate": float(scale[1])}
    if settings.recover_after_gated_scans:
        extra["recoveries"] = recoveries
    applied = np.isin(codes, [reasons.index("accepted"), reasons.index("initialized")])
    updates = UpdateLog(ev.t_ns[rb], ev.feature_id[rb].astype(np.int64), nis[rb], applied)
    t_ns = np.concatenate(([ev.t0_ns], rec_t))
    pose = np.vstack((ev.pose0, rec_pose))
    cov = np.concatenate((np.diag(np.square(START_SD))[None], rec_cov))
    run_result = RobotRun(
        t_ns=t_ns,
        pose=pose,
        pose_covariance=cov,
        landmarks_xy=landmarks,
        updates_accepted=int(accepted),
        updates_rejected=int(rejected),
        runtime_s=runtime,
        extra=extra,
        updates=updates,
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
