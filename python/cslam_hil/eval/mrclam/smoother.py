"""Mode ``smoother``: the listed robots' whole trajectories and the landmarks in one batch
least-squares problem (:class:`cslam_hil.core.smoother.BatchSmoother`), solved after the
fact: every measurement informs every pose, past and future, which no filter can do.

Jointly by default: one problem for all listed robots, sharing the landmarks; with
``each_alone`` one problem per robot; with ``robot_sightings`` (joint only) a sighting of
robot b by robot a at time t is a range-bearing factor between a's and b's poses at t.

The problem, from the same models and noise as the filters (``EvalSettings.noise``):

* poses at the times something is measured (a landmark or robot sighting by the robot, or
  of it), at its start and end, and at least every ``NODE_INTERVAL_S``;
* between consecutive poses an odometry factor: the commanded speed and turn rate integrated
  exactly (``eval.unicycle``: constant-input arcs, zero-order hold) and the covariance of the
  input white noise over the segment (``segment_covariances``), taken into the end pose's
  frame, the frame of the residual ``Log(Z^-1 X_i^-1 X_j)``. Integrating exactly between
  measurement times loses nothing against a pose per odometry sample: the poses in between
  have no other factor;
* range-bearing factors to the landmarks (known ids: ``Barcodes.dat`` subjects as the other
  modes use them) and, optionally, to other robots, each under a Huber kernel of width
  ``HUBER_WIDTH`` whitened units. Why Huber: about 3 % of MRCLAM sightings are barcode
  misreads or bad ranges, many sigma off, so a plain quadratic would let each pull the map;
  Huber bounds their influence while staying convex, which matters because the start is
  dead reckoning, metres off: a redescending kernel (Cauchy, Geman-McClure) from there
  discounts the good sightings of a drifted robot as outliers and stops in a wrong minimum;
* a prior at each robot's start (``eval.mrclam.start``: the ground-truth pose at the later of
  the first odometry and first Vicon sample) with the filters' start SD of 1e-3.

Initial values: dead reckoning for the poses, each landmark from its first sighting.

Reported poses, scored like the other modes at the odometry times: between two solved poses
``X_s`` and ``X_e`` the dead-reckoned motion from ``X_s``, corrected by the fraction of the
segment's time elapsed of the mismatch ``Log((X_s (+) D_e)^-1 X_e)`` at its end (the
smoothed estimate of a white-noise-driven motion between two known poses, to first order).
No covariance is reported (``mean_nees`` is null): marginals of the whole problem are not
computed.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from cslam_hil.datasets.mrclam import MrclamDataset, RobotLog
from cslam_hil.eval.mrclam.clsf import sightings
from cslam_hil.eval.mrclam.ekf import START_SD
from cslam_hil.eval.mrclam.start import start_state
from cslam_hil.eval.types import EvalSettings, NoiseParameters, RobotRun
from cslam_hil.eval.unicycle import integrate_unicycle, segment_covariances

__all__ = [
    "HUBER_WIDTH",
    "NODE_INTERVAL_S",
    "OUTLIER_CHI2",
    "SmootherProblem",
    "build_problem",
    "run",
    "solve",
    "trajectories",
]

if TYPE_CHECKING:
    from cslam_hil.core.smoother import SmootherOptions

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Huber's classical width (95 % efficiency under Gaussian noise), in whitened units.
HUBER_WIDTH = 1.345
# Longest odometry segment between two poses: long unobserved stretches keep intermediate
# poses so the reported trajectory bends with the solution instead of being interpolated.
NODE_INTERVAL_S = 1.0
# Observations whose final r^T Omega r exceeds this (chi-square(2) 0.999) count as rejected.
OUTLIER_CHI2 = 13.8155
# Windowed initialization before the full solve (SmootherOptions.initialization_window_s):
# from dead reckoning alone LM stops in a worse minimum on MRCLAM (team ATE 0.21 against 0.17 m
# jointly, after 100 iterations); windows short enough that dead reckoning within one is
# good to a few centimetres and a few degrees.
INITIALIZATION_WINDOW_S = 10.0


def _solver_options() -> SmootherOptions:
    from cslam_hil.core.smoother import SmootherOptions

    # Stop at a relative cost decrease of 1e-6 (as bench_pgo compares solvers); the start is
    # close after the windows, so LM starts near Gauss-Newton (large trust region).
    return SmootherOptions(
        function_tolerance=1e-6,
        initial_trust_region_radius=1e12,
        initialization_window_s=INITIALIZATION_WINDOW_S,
        initialization_iterations=3,
    )


@dataclass
class RobotTrack:
    """One robot's part of the problem and what is needed to report its trajectory."""

    robot: int
    first_pose: int  # index of its first pose in the problem
    node_t_ns: IntArray  # times of its poses
    bounds_t_ns: IntArray  # dead-reckoning step times (odometry samples and pose times)
    dead_reckoning: FloatArray  # (len(bounds), 3) dead-reckoned poses at bounds_t_ns
    node_in_bounds: IntArray  # where each pose time is in bounds_t_ns
    report: npt.NDArray[np.bool_]  # the bounds reported: start, odometry times, end


@dataclass
class SmootherProblem:
    """The factors as arrays (the same problem any solver can be given: see
    bench/bench_smoother.py)."""

    tracks: list[RobotTrack]
    initial_poses: FloatArray  # (N, 3)
    pose_stamps_s: FloatArray  # (N,) pose times, seconds from the earliest start
    prior_pose: IntArray  # (P,)
    prior_mean: FloatArray  # (P, 3)
    prior_information: FloatArray  # (3, 3), the same for every prior
    odo_from: IntArray
    odo_to: IntArray
    odo_delta: FloatArray  # (K, 3)
    odo_information: FloatArray  # (K, 3, 3)
    landmark_subjects: IntArray  # (M,) subject of each landmark variable
    initial_landmarks: FloatArray  # (M, 2)
    obs_pose: IntArray
    obs_landmark: IntArray
    obs_z: FloatArray  # (L, 2) range, bearing
    obs_robot: IntArray  # observing robot of each landmark observation
    sight_observer: IntArray
    sight_target: IntArray
    sight_z: FloatArray  # (S, 2)
    measurement_information: FloatArray  # (2, 2), range-bearing, landmarks and sightings


def _robot_window(log: RobotLog, delay_ns: int) -> tuple[int, FloatArray, int]:
    t0_ns, pose0 = start_state(log)
    return t0_ns, pose0, int(log.odometry_t_ns[-1]) + delay_ns


def _track(
    log: RobotLog,
    t0_ns: int,
    pose0: FloatArray,
    end_ns: int,
    node_t_ns: IntArray,
    delay_ns: int,
    first_pose: int,
) -> RobotTrack:
    """Dead reckoning over the odometry samples and the pose times together (a pose time
    that is no sample repeats the command holding there, which leaves the motion as it is)."""
    t_odo = log.odometry_t_ns + delay_ns
    t_all = np.union1d(t_odo, node_t_ns)
    held = np.maximum(np.searchsorted(t_odo, t_all, side="right") - 1, 0)
    bounds, poses = integrate_unicycle(
        t0_ns,
        pose0,
        t_all,
        log.odometry_v_mps[held],
        log.odometry_omega_radps[held],
        end_ns,
    )
    node_in_bounds = np.searchsorted(bounds, node_t_ns)
    if not np.array_equal(bounds[node_in_bounds], node_t_ns):
        raise AssertionError("every pose time must be a dead-reckoning step")
    report = np.isin(bounds, t_odo) | (bounds == t0_ns) | (bounds == end_ns)
    return RobotTrack(
        log.robot, first_pose, node_t_ns, bounds, poses, node_in_bounds.astype(np.int64), report
    )


def _odometry_factors(track: RobotTrack, noise: NoiseParameters) -> tuple[FloatArray, FloatArray]:
    """Relative poses and information of the segments between consecutive poses."""
    from cslam_hil.core import se2

    s = track.node_in_bounds[:-1]
    e = track.node_in_bounds[1:]
    dr = track.dead_reckoning
    delta = se2.between(dr[s], dr[e])
    cov = segment_covariances(track.bounds_t_ns, dr, noise, s, e)
    # Map-frame covariance of the end pose -> the residual's frame (the end pose's body):
    # M P M^T with M = blockdiag(R(psi_e)^T, 1).
    c, sn = np.cos(dr[e, 2]), np.sin(dr[e, 2])
    m = np.zeros((e.shape[0], 3, 3))
    m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1] = c, sn, -sn, c
    m[:, 2, 2] = 1.0
    local = m @ cov @ m.transpose(0, 2, 1)
    return delta, np.asarray(np.linalg.inv(local), dtype=np.float64)


def build_problem(
    dataset: MrclamDataset,
    robots: Sequence[int],
    settings: EvalSettings,
    use_sightings: bool,
) -> SmootherProblem:
    """The problem of the listed robots together (one robot: that robot alone)."""
    noise = settings.noise
    delay_ns = round(settings.delay_s * 1e9)
    windows = {r: _robot_window(dataset.robots[r], delay_ns) for r in robots}
    interval_ns = round(NODE_INTERVAL_S * 1e9)

    sight: list[tuple[int, int, int, float, float]] = []
    if use_sightings:
        for t, a, b, rg, br in sightings(dataset, robots):
            lo = max(windows[a][0], windows[b][0])
            hi = min(windows[a][2], windows[b][2])
            if lo <= t <= hi:
                sight.append((t, a, b, rg, br))

    tracks: list[RobotTrack] = []
    lm_keep: dict[int, npt.NDArray[np.bool_]] = {}
    first = 0
    for r in robots:
        log = dataset.robots[r]
        t0, pose0, end = windows[r]
        lm = log.landmarks
        lm_keep[r] = (lm.t_ns >= t0) & (lm.t_ns <= end)
        own = [t for t, a, b, _, _ in sight if r in (a, b)]
        grid = np.arange(t0, end, interval_ns, dtype=np.int64)
        node_t = np.unique(
            np.concatenate(
                (grid, [t0, end], lm.t_ns[lm_keep[r]], np.asarray(own, dtype=np.int64))
            ).astype(np.int64)
        )
        track = _track(log, t0, pose0, end, node_t, delay_ns, first)
        tracks.append(track)
        first += node_t.shape[0]
    by_robot = {t.robot: t for t in tracks}

    initial = np.vstack([t.dead_reckoning[t.node_in_bounds] for t in tracks])
    odo_from, odo_to, odo_delta, odo_info = [], [], [], []
    for track in tracks:
        n = track.node_t_ns.shape[0]
        delta, info = _odometry_factors(track, noise)
        odo_from.append(track.first_pose + np.arange(n - 1))
        odo_to.append(track.first_pose + np.arange(1, n))
        odo_delta.append(delta)
        odo_info.append(info)

    def pose_index(robot: int, t_ns: IntArray) -> IntArray:
        track = by_robot[robot]
        return track.first_pose + np.searchsorted(track.node_t_ns, t_ns)

    # Landmark observations, the landmarks numbered in order of first sighting.
    obs_pose, obs_subject, obs_z, obs_robot, obs_t = [], [], [], [], []
    for r in robots:
        lm = dataset.robots[r].landmarks
        k = lm_keep[r]
        obs_pose.append(pose_index(r, lm.t_ns[k]))
        obs_subject.append(lm.subject[k])
        obs_z.append(np.column_stack((lm.range_m[k], lm.bearing_rad[k])))
        obs_robot.append(np.full(int(k.sum()), r, dtype=np.int64))
        obs_t.append(lm.t_ns[k])
    pose_of = np.concatenate(obs_pose).astype(np.int64)
    subject = np.concatenate(obs_subject).astype(np.int64)
    z = np.vstack(obs_z) if obs_z else np.zeros((0, 2))
    t_obs = np.concatenate(obs_t)
    order = np.argsort(t_obs, kind="stable")
    subjects, first_seen = np.unique(subject[order], return_index=True)
    by_first = np.argsort(first_seen)
    subjects = subjects[by_first]
    first_obs = order[first_seen[by_first]]
    xy = initial[pose_of[first_obs]]
    heading = xy[:, 2] + z[first_obs, 1]
    landmarks0 = xy[:, :2] + z[first_obs, 0:1] * np.column_stack((np.cos(heading), np.sin(heading)))
    landmark_index = {int(s): i for i, s in enumerate(subjects)}
    obs_landmark = np.array([landmark_index[int(s)] for s in subject], dtype=np.int64)

    sight_observer = np.array(
        [pose_index(a, np.array([t]))[0] for t, a, _, _, _ in sight], dtype=np.int64
    )
    sight_target = np.array(
        [pose_index(b, np.array([t]))[0] for t, _, b, _, _ in sight], dtype=np.int64
    )
    sight_z = np.array([[rg, br] for _, _, _, rg, br in sight]).reshape(-1, 2)

    starts = [windows[r][1] for r in robots]
    return SmootherProblem(
        tracks=tracks,
        initial_poses=initial,
        pose_stamps_s=(
            np.concatenate([t.node_t_ns for t in tracks]) - min(w[0] for w in windows.values())
        )
        * 1e-9,
        prior_pose=np.array([t.first_pose for t in tracks], dtype=np.int64),
        prior_mean=np.vstack(starts),
        prior_information=np.diag(1.0 / np.square(START_SD)),
        odo_from=np.concatenate(odo_from).astype(np.int64),
        odo_to=np.concatenate(odo_to).astype(np.int64),
        odo_delta=np.vstack(odo_delta),
        odo_information=np.concatenate(odo_info),
        landmark_subjects=subjects.astype(np.int64),
        initial_landmarks=landmarks0,
        obs_pose=pose_of,
        obs_landmark=obs_landmark,
        obs_z=z,
        obs_robot=np.concatenate(obs_robot).astype(np.int64),
        sight_observer=sight_observer,
        sight_target=sight_target,
        sight_z=sight_z,
        measurement_information=np.diag([1.0 / noise.range_sd_m**2, 1.0 / noise.bearing_sd_rad**2]),
    )


@dataclass
class Solution:
    poses: FloatArray
    landmarks: FloatArray
    observation_chi2: FloatArray  # landmark observations, then sightings
    final_cost: float
    iterations: int
    termination: str
    solve_seconds: float


def solve(problem: SmootherProblem) -> Solution:
    """Solve the problem with the core's smoother (single-threaded)."""
    from cslam_hil.core.pose_graph import RobustKernel
    from cslam_hil.core.smoother import BatchSmoother

    s = BatchSmoother()
    s.add_poses(problem.initial_poses, problem.pose_stamps_s)
    s.add_landmarks(problem.initial_landmarks)
    for pose, mean in zip(problem.prior_pose, problem.prior_mean, strict=True):
        s.add_pose_prior(int(pose), mean, problem.prior_information)
    s.add_odometry(problem.odo_from, problem.odo_to, problem.odo_delta, problem.odo_information)
    s.add_landmark_observations(
        problem.obs_pose,
        problem.obs_landmark,
        problem.obs_z,
        problem.measurement_information,
        RobustKernel.HUBER,
        HUBER_WIDTH,
    )
    if problem.sight_z.shape[0]:
        s.add_pose_observations(
            problem.sight_observer,
            problem.sight_target,
            problem.sight_z,
            problem.measurement_information,
            RobustKernel.HUBER,
            HUBER_WIDTH,
        )
    summary = s.optimize(_solver_options())
    if summary.termination == "failure":
        raise RuntimeError(f"smoother failed: {summary.message}")
    return Solution(
        poses=s.poses(),
        landmarks=s.landmarks(),
        observation_chi2=s.observation_chi2(),
        final_cost=summary.final_cost,
        iterations=summary.iterations,
        termination=summary.termination,
        solve_seconds=summary.solve_seconds,
    )


def trajectories(
    problem: SmootherProblem, poses: FloatArray
) -> dict[int, tuple[IntArray, FloatArray]]:
    """Each robot's reported ``(t_ns, poses)`` from the solved poses (module docstring)."""
    from cslam_hil.core import se2

    out: dict[int, tuple[IntArray, FloatArray]] = {}
    for track in problem.tracks:
        n = track.node_t_ns.shape[0]
        solved = poses[track.first_pose : track.first_pose + n]
        dr = track.dead_reckoning
        nb = track.node_in_bounds
        # Segment of every dead-reckoning step: the last pose at or before it.
        seg = np.clip(np.searchsorted(nb, np.arange(dr.shape[0]), side="right") - 1, 0, n - 2)
        s_b, e_b = nb[seg], nb[seg + 1]
        start = solved[seg]
        predicted_end = se2.compose(solved[:-1], se2.between(dr[nb[:-1]], dr[nb[1:]]))
        mismatch = se2.log(se2.between(predicted_end, solved[1:]))
        t = track.bounds_t_ns
        fraction = (t - t[s_b]).astype(np.float64) / (t[e_b] - t[s_b]).astype(np.float64)
        moved = se2.compose(start, se2.between(dr[s_b], dr))
        pose = se2.compose(moved, se2.exp(mismatch[seg] * fraction[:, None]))
        out[track.robot] = (t[track.report], pose[track.report])
    return out


def _runs(
    dataset: MrclamDataset, problem: SmootherProblem, solution: Solution, runtime_s: float
) -> dict[int, RobotRun]:
    paths = trajectories(problem, solution.poses)
    landmarks = {
        int(s): solution.landmarks[i].copy() for i, s in enumerate(problem.landmark_subjects)
    }
    n_obs = problem.obs_z.shape[0]
    outlier = solution.observation_chi2 > OUTLIER_CHI2
    sight_outliers = int(outlier[n_obs:].sum())
    out: dict[int, RobotRun] = {}
    for track in problem.tracks:
        mine = problem.obs_robot == track.robot
        rejected = int(outlier[:n_obs][mine].sum())
        t_ns, pose = paths[track.robot]
        out[track.robot] = RobotRun(
            t_ns=t_ns,
            pose=pose,
            pose_covariance=None,
            landmarks_xy=landmarks,
            updates_accepted=int(mine.sum()) - rejected,
            updates_rejected=rejected,
            runtime_s=runtime_s,
            extra={
                "poses": int(track.node_t_ns.shape[0]),
                "robot_sightings": problem.sight_z.shape[0] > 0,
                "sightings_used": int(problem.sight_z.shape[0]),
                "sightings_outliers": sight_outliers,
                "solve_seconds": solution.solve_seconds,
                "iterations": solution.iterations,
                "termination": solution.termination,
                "final_cost": solution.final_cost,
            },
        )
    return out


def run(
    dataset: MrclamDataset, robots: Sequence[int], settings: EvalSettings
) -> dict[int, RobotRun]:
    groups = [[r] for r in robots] if settings.each_alone else [list(robots)]
    out: dict[int, RobotRun] = {}
    for group in groups:
        started = time.perf_counter()
        problem = build_problem(
            dataset, group, settings, settings.robot_sightings and len(group) > 1
        )
        solution = solve(problem)
        out.update(_runs(dataset, problem, solution, time.perf_counter() - started))
    return out
