"""The batch smoother (``--mode smoother``) against GTSAM on MRCLAM Dataset 6 raw: the same
problem (poses, landmarks, factors, noise, Huber kernel, start) built from one
``SmootherProblem`` and solved by both in the same run, single thread.

    .venv/bin/python bench/bench_smoother.py [--data DIR] [--robots 1,2,3,4,5]
                                             [--configs alone,joint,sightings] [--repeat N]

Configurations: ``alone`` (one problem per robot, times summed), ``joint`` (all robots in
one problem, landmarks shared), ``sightings`` (joint with the robot-to-robot sightings).
Both solvers run Levenberg-Marquardt from dead reckoning and stop when the relative cost
decrease falls below 1e-6 (at most 100 iterations). Times are wall seconds, the median of
the rounds: ours includes handing the arrays to the core and building the Ceres problem;
GTSAM's excludes building its factor graph (printed apart). Cost is GTSAM's graph error of
each result (0.5 sum rho(|S r|^2)). Team ATE is scored exactly as ``eval mrclam`` scores.

Issue 16's reference (GTSAM, measured by the issue's author on Dataset 6 raw): alone
0.29 m, joint 0.17 m, with sightings 0.13 m in 15 s / 16 s / 18 s; the targets are within
5 % of those ATEs and at most 1.5 s / 1.6 s / 1.8 s.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import statistics
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import gtsam
import numpy as np
import numpy.typing as npt

from cslam_hil.datasets.mrclam import MrclamDataset, load_mrclam
from cslam_hil.eval.mrclam import score
from cslam_hil.eval.mrclam.smoother import (
    HUBER_WIDTH,
    SmootherProblem,
    build_problem,
    solve,
    trajectories,
)
from cslam_hil.eval.types import EvalSettings, RobotRun

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "mrclam" / "MRCLAM_Dataset6"
REL_TOL = 1e-6
MAX_IT = 100
REFERENCE = {"alone": (0.29, 15.0), "joint": (0.17, 16.0), "sightings": (0.13, 18.0)}

FloatArray = npt.NDArray[np.float64]


def _x(i: int) -> int:
    return int(gtsam.symbol("x", i))


def _l(j: int) -> int:
    return int(gtsam.symbol("l", j))


def to_gtsam(p: SmootherProblem) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The same factors as ``smoother.solve`` hands the core, as GTSAM factors: GTSAM orders
    bearing before range, and takes covariances where the core takes information."""
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for i, pose in enumerate(p.initial_poses):
        values.insert(_x(i), gtsam.Pose2(*pose))
    for j, point in enumerate(p.initial_landmarks):
        values.insert(_l(j), np.asarray(point, dtype=np.float64))
    prior = gtsam.noiseModel.Gaussian.Information(p.prior_information)
    for pose, mean in zip(p.prior_pose, p.prior_mean, strict=True):
        graph.add(gtsam.PriorFactorPose2(_x(int(pose)), gtsam.Pose2(*mean), prior))
    for a, b, d, info in zip(p.odo_from, p.odo_to, p.odo_delta, p.odo_information, strict=True):
        graph.add(
            gtsam.BetweenFactorPose2(
                _x(int(a)), _x(int(b)), gtsam.Pose2(*d), gtsam.noiseModel.Gaussian.Information(info)
            )
        )
    sd_range = 1.0 / np.sqrt(p.measurement_information[0, 0])
    sd_bearing = 1.0 / np.sqrt(p.measurement_information[1, 1])
    robust = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(HUBER_WIDTH),
        gtsam.noiseModel.Diagonal.Sigmas(np.array([sd_bearing, sd_range])),
    )
    for pose, lm, (rg, br) in zip(p.obs_pose, p.obs_landmark, p.obs_z, strict=True):
        graph.add(
            gtsam.BearingRangeFactor2D(_x(int(pose)), _l(int(lm)), gtsam.Rot2(br), rg, robust)
        )
    for a, b, (rg, br) in zip(p.sight_observer, p.sight_target, p.sight_z, strict=True):
        graph.add(gtsam.BearingRangeFactorPose2(_x(int(a)), _x(int(b)), gtsam.Rot2(br), rg, robust))
    return graph, values


@dataclass
class Result:
    seconds: float
    cost: float
    poses: FloatArray
    landmarks: FloatArray
    iterations: int


def run_ours(p: SmootherProblem, graph: gtsam.NonlinearFactorGraph) -> Result:
    t0 = time.perf_counter()
    s = solve(p)
    seconds = time.perf_counter() - t0
    return Result(
        seconds, _gtsam_error(graph, s.poses, s.landmarks), s.poses, s.landmarks, s.iterations
    )


def run_gtsam(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, p: SmootherProblem
) -> Result:
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(REL_TOL)
    params.setAbsoluteErrorTol(0.0)
    params.setMaxIterations(MAX_IT)
    t0 = time.perf_counter()
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = optimizer.optimize()
    seconds = time.perf_counter() - t0
    poses = np.array(
        [
            [q.x(), q.y(), q.theta()]
            for q in (result.atPose2(_x(i)) for i in range(p.initial_poses.shape[0]))
        ]
    )
    landmarks = np.array([result.atPoint2(_l(j)) for j in range(p.initial_landmarks.shape[0])])
    return Result(
        seconds, graph.error(result), poses, landmarks.reshape(-1, 2), optimizer.iterations()
    )


def _gtsam_error(
    graph: gtsam.NonlinearFactorGraph, poses: FloatArray, landmarks: FloatArray
) -> float:
    values = gtsam.Values()
    for i, pose in enumerate(poses):
        values.insert(_x(i), gtsam.Pose2(*pose))
    for j, point in enumerate(landmarks):
        values.insert(_l(j), np.asarray(point, dtype=np.float64))
    return float(graph.error(values))


def team_ate(
    dataset: MrclamDataset, problems: list[SmootherProblem], results: list[Result]
) -> tuple[float, dict[str, float]]:
    runs: dict[int, RobotRun] = {}
    for p, r in zip(problems, results, strict=True):
        lm = {int(s): r.landmarks[i] for i, s in enumerate(p.landmark_subjects)}
        for robot, (t, pose) in trajectories(p, r.poses).items():
            runs[robot] = RobotRun(t, pose, None, lm, 0, 0, r.seconds)
    figures, team, _ = score(dataset, runs)
    return team, {k: v["ate_rmse_m"] for k, v in figures.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--robots", default="1,2,3,4,5")
    parser.add_argument("--configs", default="alone,joint,sightings")
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    robots = [int(r) for r in args.robots.split(",")]
    dataset = load_mrclam(args.data, tuple(robots))
    settings = EvalSettings()
    print(f"{args.data}  robots {robots}  gtsam {metadata.version('gtsam')}  single thread")
    header = (
        f"{'config':>10} {'solver':>7} {'poses':>7} {'factors':>8} {'build s':>8} "
        f"{'solve s':>8} {'iters':>6} {'cost':>12} {'team ATE':>9}  per robot ATE [m]"
    )
    print(header)
    for config in args.configs.split(","):
        groups = [[r] for r in robots] if config == "alone" else [robots]
        problems = [build_problem(dataset, g, settings, config == "sightings") for g in groups]
        t0 = time.perf_counter()
        graphs = [to_gtsam(p) for p in problems]
        build_gtsam = time.perf_counter() - t0
        ours_rounds: list[list[Result]] = []
        gtsam_rounds: list[list[Result]] = []
        for _ in range(args.repeat):
            ours_rounds.append([run_ours(p, g) for p, (g, _) in zip(problems, graphs, strict=True)])
            gtsam_rounds.append(
                [run_gtsam(g, v, p) for p, (g, v) in zip(problems, graphs, strict=True)]
            )
        n_poses = sum(p.initial_poses.shape[0] for p in problems)
        n_factors = sum(g.size() for g, _ in graphs)
        rows = {}
        for name, rounds in (("ours", ours_rounds), ("gtsam", gtsam_rounds)):
            seconds = statistics.median(sum(r.seconds for r in rs) for rs in rounds)
            last = rounds[-1]
            team, per = team_ate(dataset, problems, last)
            cost = sum(r.cost for r in last)
            iters = sum(r.iterations for r in last)
            rows[name] = (seconds, cost, team)
            build = build_gtsam if name == "gtsam" else float("nan")
            print(
                f"{config:>10} {name:>7} {n_poses:>7} {n_factors:>8} {build:>8.2f} "
                f"{seconds:>8.3f} {iters:>6} {cost:>12.2f} {team:>9.3f}  "
                + " ".join(f"{k}:{v:.3f}" for k, v in per.items())
            )
        ref_ate, ref_s = REFERENCE.get(config, (float("nan"), float("nan")))
        ours_s, ours_cost, ours_ate = rows["ours"]
        g_s, g_cost, g_ate = rows["gtsam"]
        print(
            f"{config:>10}  ratio gtsam/ours time {g_s / ours_s:.1f}x, cost ours/gtsam "
            f"{ours_cost / g_cost:.6f}, ATE ours {ours_ate:.3f} vs gtsam {g_ate:.3f} m; "
            f"issue reference {ref_ate} m in {ref_s} s: "
            f"ATE {100 * (ours_ate / ref_ate - 1):+.1f} %, "
            f"{ref_s / ours_s:.0f}x faster"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
