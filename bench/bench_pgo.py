"""Batch pose-graph solve times: ours (Ceres LM, CHOLMOD) vs GTSAM LM, GTSAM Gauss-Newton
and g2o LM (g2opy), side by side in one run, single thread, same data, same start, same
stopping rule (relative error decrease below 1e-6, at most 100 iterations).

    .venv/bin/python bench/bench_pgo.py [--repeat N] [--graphs NAME ...] [--skip-slow]
                                        [--profile NAME ...]

Graphs: every file of ../shared/data/pose_graphs_2d and pose_graphs_3d, plus GTSAM's own
sphere2500 (TORO 3D) and w10000 (Olson's city10000, GTSAM's 2D format) from the gtsam wheel.
Each round runs every solver once, interleaved (ours, LM, GN, g2o), and a cell is the median
of the rounds: the machine is shared, so a tool is never timed in a quiet moment that the
others missed. Times are wall ms and, in the ratio columns, CPU time (all threads) as well,
which load from other processes disturbs less. Ours includes building the Ceres problem and
the node ordering; GTSAM's and g2o's exclude building their graphs.
Errors are GTSAM's graph error (0.5 sum r^T Omega r, r = Log(Z^-1 Xi^-1 Xj)) of each result.
Targets (issue 19): ours <= 0.5 x GTSAM LM on every graph above 10 ms (at most 1 ms slower
below), and no slower than the fastest peer that reaches ours' error.
--profile prints where our time went (Ceres' Solver::Summary split) for the named graphs.
"""

from __future__ import annotations

import os

# Single thread for every tool: CHOLMOD's OpenMP and any BLAS threads too.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import math
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import gtsam
from pgo_reference import Run, g2o_available, run_g2o, run_gtsam, to_gtsam

from cslam_hil.core import (
    GraphFormat,
    InitMode,
    PoseGraph,
    PoseGraphOptions,
    PoseGraphSummary,
    build_info,
    read_pose_graph,
)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
GTSAM_DATA = Path(gtsam.__file__).parent / "Data"
REL_TOL = 1e-6
MAX_IT = 100

# Starts that differ from the file's: torus3D and input_INTEL from the spanning tree (see
# tests/core/test_pose_graph.py for why). Every graph is read with repair_information
# (cubicle's indefinite matrices); GTSAM's example graphs are told apart by their content.
SPANNING_TREE = {"torus3D.g2o", "input_INTEL_g2o.g2o"}
EXTRA = [GTSAM_DATA / "sphere2500.txt", GTSAM_DATA / "w10000.graph"]
SLOW = {"ais2klinik.g2o", "cubicle.g2o", "torus3D.g2o"}  # GTSAM LM takes minutes: one round


def graph_files() -> list[Path]:
    files = [
        p
        for folder in ("pose_graphs_2d", "pose_graphs_3d")
        for p in sorted((DATA / folder).iterdir())
        if p.name != "SOURCE.txt"
    ]
    return files + [p for p in EXTRA if p.is_file()]


@dataclass
class Timed:
    run: Run
    cpu: float


def timed(fn: Callable[[], Run]) -> Timed:
    c0 = time.process_time()
    run = fn()
    return Timed(run, time.process_time() - c0)


def median_run(samples: list[Timed]) -> tuple[Run, float]:
    ok = [s for s in samples if not s.run.note]
    if not ok:
        return samples[0].run, math.nan
    wall = statistics.median(s.run.seconds for s in ok)
    cpu = statistics.median(s.cpu for s in ok)
    last = ok[-1].run
    return Run(wall, last.iterations, last.error), cpu


def fmt_run(r: Run | None) -> str:
    if r is None:
        return f"{'n/a':>26}"
    if r.note:
        return f"{r.note[:26]:>26}"
    return f"{r.seconds * 1e3:9.1f} {r.iterations:4d} {r.error:12.7g}"


def solve_ours(graph: PoseGraph, start: object) -> tuple[Run, PoseGraphSummary]:
    graph.set_poses(start)  # type: ignore[arg-type]
    s = graph.optimize(PoseGraphOptions(function_tolerance=REL_TOL, max_iterations=MAX_IT))
    return Run(s.solve_seconds, s.iterations, s.final_error), s


def ours_run(graph: PoseGraph, start: object) -> Run:
    return solve_ours(graph, start)[0]


def gtsam_run(factors: object, values: object, method: str) -> Run:
    return run_gtsam(factors, values, method, REL_TOL, MAX_IT)[0]


def g2o_run(graph: PoseGraph) -> Run:
    return run_g2o(graph, REL_TOL, MAX_IT)[0]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=3, help="interleaved rounds")
    parser.add_argument("--graphs", nargs="*", help="substrings of graph names to run")
    parser.add_argument("--skip-slow", action="store_true", help="skip " + ", ".join(SLOW))
    parser.add_argument("--profile", nargs="*", default=[], help="graphs to profile")
    parser.add_argument(
        "--ours-only", action="store_true", help="time ours only (e.g. to compare BLAS builds)"
    )
    parser.add_argument(
        "--no-g2o", action="store_true", help="leave g2o out (it takes minutes on sphere2500)"
    )
    args = parser.parse_args()
    g2o_reason = "left out (--no-g2o)" if args.no_g2o else g2o_available()
    info = build_info()

    header = (
        f"{'graph':26s} {'nodes':>6s} {'edges':>6s} | {'ours ms':>9s} {'it':>4s} {'error':>12s} |"
        f" {'GTSAM LM':>9s} {'it':>4s} {'error':>12s} | {'GTSAM GN':>9s} {'it':>4s}"
        f" {'error':>12s} | {'g2o LM':>9s} {'it':>4s} {'error':>12s} | {'/LM':>5s}"
        f" {'/LMcpu':>6s} {'/best':>5s} {'dErr':>8s}"
    )
    print(
        f"stopping rule: relative decrease < {REL_TOL:g}, <= {MAX_IT} iterations; median of "
        f"{args.repeat} interleaved rounds; OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}; "
        f"BLAS {info.blas_vendor} ({info.blas_library})"
    )
    if g2o_reason:
        print(f"g2o column empty: {g2o_reason}")
    print(header)
    print("-" * len(header))
    misses = []
    profiles: list[tuple[str, PoseGraphSummary]] = []
    for path in graph_files():
        name = path.name
        if args.graphs and not any(s in str(path) for s in args.graphs):
            continue
        if args.skip_slow and name in SLOW:
            continue
        init = InitMode.SPANNING_TREE if name in SPANNING_TREE else InitMode.FILE
        graph = read_pose_graph(path, GraphFormat.AUTO, init, repair_information=True).graph
        start = graph.poses()
        factors, values = to_gtsam(graph)
        rounds = 1 if name in SLOW and not args.ours_only else args.repeat
        samples: dict[str, list[Timed]] = {"ours": [], "lm": [], "gn": [], "g2o": []}
        summary = None
        for _ in range(rounds):
            samples["ours"].append(timed(partial(ours_run, graph, start)))
            if args.ours_only:
                continue
            samples["lm"].append(timed(partial(gtsam_run, factors, values, "lm")))
            samples["gn"].append(timed(partial(gtsam_run, factors, values, "gn")))
            if not g2o_reason:
                samples["g2o"].append(timed(partial(g2o_run, graph)))
        if any(s in name for s in args.profile):
            _, summary = solve_ours(graph, start)
            profiles.append((name, summary))
        graph.set_poses(start)
        ours, ours_cpu = median_run(samples["ours"])
        if args.ours_only:
            print(
                f"{name[:26]:26s} {graph.num_nodes:6d} {graph.num_edges:6d} |"
                f" {fmt_run(ours)} | cpu {ours_cpu * 1e3:9.1f} ms",
                flush=True,
            )
            continue
        lm, lm_cpu = median_run(samples["lm"])
        gn, _ = median_run(samples["gn"])
        g2o = median_run(samples["g2o"])[0] if samples["g2o"] else None
        # A peer counts for "fastest" only at equal final error (within 0.1 % of ours, or
        # lower): a solver that stops early at a worse point is not faster at the job.
        peers = [
            r
            for r in (lm, gn, g2o)
            if r is not None
            and not r.note
            and math.isfinite(r.error)
            and r.error <= ours.error * (1 + 1e-3) + 1e-9
        ]
        fastest = min((r.seconds for r in peers), default=math.inf)
        ratio_lm = ours.seconds / lm.seconds if not lm.note else math.nan
        ratio_cpu = ours_cpu / lm_cpu if not lm.note and lm_cpu > 0 else math.nan
        ratio_best = ours.seconds / fastest
        d_err = (ours.error - lm.error) / lm.error if not lm.note and lm.error > 0 else math.nan
        print(
            f"{name[:26]:26s} {graph.num_nodes:6d} {graph.num_edges:6d} |"
            f" {fmt_run(ours)} | {fmt_run(lm)} | {fmt_run(gn)} | {fmt_run(g2o)} |"
            f" {ratio_lm:5.2f} {ratio_cpu:6.2f} {ratio_best:5.2f} {d_err:8.1e}",
            flush=True,
        )
        # Below 10 ms of GTSAM the target is absolute: at most 1 ms slower.
        small = not lm.note and lm.seconds < 0.010
        lm_ok = ours.seconds <= lm.seconds + 1e-3 if small else ratio_lm <= 0.5
        best_ok = ours.seconds <= fastest + 1e-3 if small else ratio_best <= 1.0
        if not (lm_ok and best_ok):
            misses.append((name, ratio_lm, ratio_best))
    print()
    print(
        "/LM = ours / GTSAM LM wall time (target <= 0.5 above 10 ms), /LMcpu the same in CPU"
        " time; /best = ours / fastest peer that reached ours' final error within 0.1 %;"
    )
    print("dErr = (ours - GTSAM LM) / GTSAM LM final error.")
    if misses:
        print(
            "targets missed on: "
            + ", ".join(f"{n} (/LM {a:.2f}, /best {b:.2f})" for n, a, b in misses)
        )
    else:
        print("targets met on every graph")
    if profiles:
        print_profiles(profiles)
    print_reading_speed(args.repeat)
    return 0


def print_profiles(profiles: list[tuple[str, PoseGraphSummary]]) -> None:
    """Where our time went, per graph (one solve, wall ms; from Ceres' Solver::Summary)."""
    print()
    print(
        f"{'profile':16s} {'total':>8s} {'build':>7s} {'order':>7s} {'prep':>6s}"
        f" {'resid':>7s} {'jacob':>7s} {'linear':>8s} {'1st lin':>7s} {'it':>4s}"
        f" {'lin/it':>7s} {'ordering':>9s} {'nnz(L)':>8s} {'GFlop/it':>8s}"
    )
    for name, s in profiles:
        p = s.profile
        ms = 1e3
        print(
            f"{name[:16]:16s} {s.solve_seconds * ms:8.1f} {p.build_seconds * ms:7.1f}"
            f" {p.ordering_seconds * ms:7.1f} {p.preprocess_seconds * ms:6.1f}"
            f" {p.residual_seconds * ms:7.1f} {p.jacobian_seconds * ms:7.1f}"
            f" {p.linear_solver_seconds * ms:8.1f} {p.first_linear_solve_seconds * ms:7.1f}"
            f" {s.iterations:4d} {p.linear_solver_seconds * ms / max(p.linear_solves, 1):7.1f}"
            f" {p.ordering:>9s} {p.factor_nonzeros:8.3g} {p.factor_flops / 1e9:8.3f}"
        )
    print(
        "build: the Ceres problem and our node ordering (order); prep: Ceres' preprocessor;"
        " resid/jacob: cost-only and cost+Jacobian evaluations; linear: J^T J, factorization"
        " and solves (1st lin: the first, with CHOLMOD's symbolic analysis); nnz(L), GFlop/it:"
        " predicted by the ordering for one factorization."
    )


def print_reading_speed(repeat: int) -> None:
    """File reading (parse + initialization) speed of the largest 2D and 3D files."""
    print()
    print(f"{'file reading':32s} {'MB':>6s} {'ms':>8s} {'MB/s':>7s}  (best of {repeat})")
    for name in ("pose_graphs_2d/ais2klinik.g2o", "pose_graphs_3d/kitti_00.g2o"):
        path = DATA / name
        best = math.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            read_pose_graph(path)
            best = min(best, time.perf_counter() - t0)
        mb = path.stat().st_size / 1e6
        print(f"{name.split('/')[-1]:32s} {mb:6.2f} {best * 1e3:8.1f} {mb / best:7.1f}")


if __name__ == "__main__":
    sys.exit(main())
